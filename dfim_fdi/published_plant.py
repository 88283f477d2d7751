"""The published six-model DFIM plant ([DFIM] eqs. 8–11, 36; docs/method.md §3.6, §4.5, §4) and the
fault-estimation study of docs/method.md §4: published gains (36) vs LMI (17) feasibility gains vs the
H2 design, on the decoupled multi-model itself used as the plant.

Everything here is deterministic (explicit seeds).  :func:`published_plant_study` returns
plain data (JSON-serialisable) for the seed-000 reproduction.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel

__all__ = ["PUBLISHED_A", "PUBLISHED_B", "PUBLISHED_D", "PUBLISHED_KP", "PUBLISHED_KI",
           "published_models", "published_gains", "d1_input", "d1_faults", "simulate_plant",
           "plant_validities", "deadbeat_gains", "study_designs", "published_plant_study", "format_study", "lmi_study"]

# docs/method.md §3.6 (rows: models 1..6; columns: Ω, i_rd, i_rq)
PUBLISHED_A = np.array([[0.982, 0.970, 0.941],
                        [0.990, 0.946, 0.960],
                        [0.977, 0.945, 0.982],
                        [0.989, 0.957, 0.968],
                        [0.976, 0.986, 0.959],
                        [0.999, 0.990, 0.966]])
PUBLISHED_B = np.array([[0.025, 0.011, 0.070],
                        [0.081, 0.029, 0.095],
                        [0.057, -0.019, 0.135],
                        [0.012, -0.004, 0.056],
                        [0.057, 0.016, 0.079],
                        [0.034, 0.001, 0.067]])
PUBLISHED_D = np.array([[0.048, 0.911, 1.678],
                        [1.085, 4.690, 2.331],
                        [0.751, 3.738, -0.856],
                        [0.550, 5.323, 3.188],
                        [4.319, 2.263, -3.662],
                        [0.0, 0.025, 0.064]])
# docs/method.md §4.5, eq. (36)
PUBLISHED_KP = np.array([[0.121, 0.057, 0.114],
                         [0.123, 0.115, 0.118],
                         [0.120, 0.115, 0.122],
                         [0.123, 0.118, 0.120],
                         [0.120, 0.124, 0.118],
                         [0.273, 0.277, 0.274]])
PUBLISHED_KI = np.array([0.134, 0.127, 0.131])
M_SENSOR = 0.2            # eq. (34): M = 0.2 I_3

CHANNELS = ("speed", "i_rd", "i_rq")
UNITS = ("rpm", "A", "A")


def published_models(validity: bool = True, u_range: tuple[float, float] = (16.5, 43.5),
                     radius: float = 0.5, scale: float = 1.0) -> DecoupledMultiModel:
    """The six published local models (docs/method.md §3.6) with ``C_i = I``, ``M = 0.2 I``, ``E_i = 0``.

    Parameters
    ----------
    validity : bool
        Attach the synthetic plant validities of docs/method.md §4 (Gaussian memberships in ``u``,
        radius ``radius``, six centres uniformly spread over the normalised ``u_range``;
        the published centres are unknown).
    u_range : (float, float)
        Range of ``u`` (Hz) used to normalise; default the range of :func:`d1_input`.
    scale : float
        Multiply every ``B_i`` and ``D_i`` by this (``1.01`` = the "1 % plant mismatch" of docs/method.md §4).
    """
    models = [LocalModel(A=np.diag(PUBLISHED_A[i]), B=scale * PUBLISHED_B[i].reshape(3, 1),
                         C=np.eye(3), D=scale * PUBLISHED_D[i], E=np.zeros((3, 3)))
              for i in range(6)]
    val = None
    if validity:
        val = GaussianValidity(centres=np.linspace(0.0, 1.0, 6).reshape(6, 1), radius=radius,
                               z_min=np.array([u_range[0]]), z_max=np.array([u_range[1]]),
                               signals=("u0",))
    return DecoupledMultiModel(models=models, M=M_SENSOR * np.eye(3), sample_time=1e-3, validity=val,
                               output_names=CHANNELS, output_units=UNITS, input_names=("f_r",),
                               provenance={"source": "[DFIM] eqs. (8)-(11), docs/method.md §3.6",
                                           "validity": "synthetic (docs/method.md §4): Gaussian memberships in u, "
                                                       f"r_a={radius}, six uniform centres" if validity else None})


def published_gains():
    """Gains (36) as :class:`~fdi_monitor.observers.pi_multiobserver.PIGains`."""
    from fdi_monitor.gains import PIGains

    return PIGains.diagonal(PUBLISHED_KP, PUBLISHED_KI, method="published",
                            provenance={"source": "[DFIM] eq. (36), docs/method.md §4.5"})


def _prbs9(n_clock: int, seed: int = 0x1FF) -> np.ndarray:
    """±1 sequence from the 9-bit LFSR x⁹ + x⁵ + 1 (docs/method.md §2.2), one value per clock."""
    state = seed & 0x1FF or 1
    out = np.empty(n_clock)
    for k in range(n_clock):
        bit = ((state >> 8) ^ (state >> 4)) & 1
        state = ((state << 1) | bit) & 0x1FF
        out[k] = 1.0 if bit else -1.0
    return out


def d1_input(duration: float = 120.0, ts: float = 1e-3, clock: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """docs/method.md §4 input ``u = 30 + 12 sin(2πt/60) + 1.5·PRBS`` Hz; returns ``(t, u (K, 1))``."""
    K = int(round(duration / ts))
    t = np.arange(K) * ts
    per = int(round(clock / ts))
    prbs = np.repeat(_prbs9(K // per + 1), per)[:K]
    u = 30.0 + 12.0 * np.sin(2 * np.pi * t / 60.0) + 1.5 * prbs
    return t, u.reshape(-1, 1)


def d1_faults(t: np.ndarray, kind: str = "sinusoid", amplitudes=(20.0, 5.0, 10.0),
              freqs=(0.05, 0.04, 0.03), t0: float = 5.0) -> np.ndarray:
    """Fault ``f`` (K, 3) in fault units (``y`` receives ``M f``): ``"step"`` or ``"sinusoid"``
    (docs/method.md §4.8 defaults), starting at ``t0``."""
    amp = np.asarray(amplitudes, dtype=float)
    on = (t >= t0)[:, None]
    if kind == "step":
        return on * amp[None, :]
    if kind == "sinusoid":
        return on * amp[None, :] * np.sin(2 * np.pi * np.asarray(freqs)[None, :] * (t[:, None] - t0))
    raise ValueError(f"`kind` = {kind!r}: expected 'step' or 'sinusoid'")


def _zero_gains(model: DecoupledMultiModel):
    from fdi_monitor.gains import PIGains

    return PIGains(K_P=[np.zeros((lm.n, model.n_outputs)) for lm in model.models],
                   K_I=np.zeros((model.n_faults, model.n_outputs)))


def simulate_plant(model: DecoupledMultiModel, u: np.ndarray, V: np.ndarray, f: np.ndarray,
                   noise_std=None, seed: int = 0) -> np.ndarray:
    """Measured output ``y = Σ V_i C_i x_i + M f (+ noise)`` of the multi-model used as plant,
    local states started at their equilibria for ``u[0]``.

    With ``E_i = 0`` (sensor faults) the local states do not see ``f``, so the plant is run
    with the compiled observer kernel and zero gains (x̂ then follows the plant exactly);
    otherwise :meth:`DecoupledMultiModel.simulate` is used.
    """
    from fdi_monitor.observers.pi_multiobserver import PIMultiObserver

    u = np.asarray(u, dtype=float).reshape(len(u), -1)
    f = np.asarray(f, dtype=float)
    if all(not np.any(lm.E) for lm in model.models):
        obs = PIMultiObserver(model, _zero_gains(model), validity="given", backend="general")
        obs.reset(u[0])
        y = obs.run_batch(u, np.zeros((len(u), model.n_outputs)), V).y_hat + f @ model.M.T
    else:
        y, _ = model.simulate(u, V, f=f)
    if noise_std is not None:
        rng = np.random.default_rng(seed)
        y = y + rng.standard_normal(y.shape) * np.asarray(noise_std, dtype=float)[None, :]
    return y


def plant_validities(model: DecoupledMultiModel, u: np.ndarray, switching: bool = False) -> np.ndarray:
    """Plant validities of docs/method.md §4: memberships in u, or their argmax one-hot ("switching")."""
    V = model.validity.validities(u, np.zeros((len(u), model.n_outputs)))
    if switching:
        V = np.eye(model.n_models)[np.argmax(V, axis=1)]
    return V


def deadbeat_gains(model: DecoupledMultiModel):
    """``K_P = 0``, ``K_I = M⁻¹`` (the degenerate H∞ optimum of docs/method.md §4.2)."""
    from fdi_monitor.gains import PIGains

    g = _zero_gains(model)
    return PIGains(K_P=g.K_P, K_I=np.linalg.inv(model.M), method="deadbeat")


def study_designs(model: DecoupledMultiModel | None = None) -> dict:
    """The four gain sets of docs/method.md §4: published (36), LMI (17) feasibility at α = 5·10⁻⁴,
    H2 with w_v = 10, deadbeat."""
    from fdi_monitor.synthesis.pi_lmi import design_decay, design_h2

    model = model or published_models(validity=False)
    decay, _ = design_decay(model, alpha=5e-4)
    h2, _ = design_h2(model, w_v=10.0)
    return {"published": published_gains(), "lmi_alpha_5e-4": decay, "h2_wv10": h2,
            "deadbeat": deadbeat_gains(model)}


def _fault_errors(f_hat: np.ndarray, f: np.ndarray, t: np.ndarray, t_eval: float) -> dict:
    sel = t >= t_eval
    err = f_hat[sel] - f[sel]
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    rms = np.sqrt(np.mean(f[sel] ** 2, axis=0))
    return {"rmse": rmse.tolist(), "relative_rmse": (rmse / np.where(rms > 0, rms, np.nan)).tolist(),
            "final_abs_error": np.abs(f_hat[-1] - f[-1]).tolist()}


def published_plant_study(duration: float = 120.0, t_eval: float = 40.0, seed: int = 0,
                          designs: dict | None = None, adaptive: bool = True) -> dict[str, Any]:
    """docs/method.md §4 on the published six-model plant: fault-estimation errors of the classic
    observer (validities known) for published / LMI-feasibility / H2 / deadbeat gains, and the
    adaptive-validity comparison on a switching plant.

    Plant: the published multi-model itself (docs/method.md §3.6), input :func:`d1_input`, plant validities
    Gaussian memberships in u (r_a = 0.5, six uniform centres; synthetic), faults from 5 s,
    errors over ``t ≥ t_eval``.  Scenarios: steps [20, 5, 10]; sinusoids 0.05/0.04/0.03 Hz
    with amplitudes [20, 5, 10] (f units; y receives M f); the same ×10 faster; slow sinusoids
    with sensor noise σ = (0.5, 0.05, 0.1); slow sinusoids with a 1 % plant mismatch (plant
    B_i, D_i × 1.01; the observer keeps the published model).

    Returns plain data: ``{"setup", "designs", "classic": {scenario: {design: errors}},
    "adaptive": [rows]}`` where errors hold ``rmse``, ``relative_rmse`` (RMSE / RMS f) and
    ``final_abs_error`` per channel (speed, i_rd, i_rq).
    """
    from fdi_monitor.observers.pi_multiobserver import AdaptiveValidityOptions, PIMultiObserver

    obs_model = published_models(validity=False)
    plant = published_models(validity=True)
    designs = designs or study_designs(obs_model)
    t, u = d1_input(duration)
    V = plant_validities(plant, u)
    noise = (0.5, 0.05, 0.1)
    scen = {
        "step": dict(f=d1_faults(t, "step")),
        "sinusoid": dict(f=d1_faults(t, "sinusoid")),
        "sinusoid_x10": dict(f=d1_faults(t, "sinusoid", freqs=(0.5, 0.4, 0.3))),
        "sinusoid_noise": dict(f=d1_faults(t, "sinusoid"), noise=noise),
        "sinusoid_mismatch_1pct": dict(f=d1_faults(t, "sinusoid"), scale=1.01),
    }
    classic: dict[str, dict] = {}
    for name, sc in scen.items():
        pl = published_models(validity=False, scale=sc.get("scale", 1.0))
        y = simulate_plant(pl, u, V, sc["f"], noise_std=sc.get("noise"), seed=seed)
        classic[name] = {}
        for dname, g in designs.items():
            obs = PIMultiObserver(obs_model, g, validity="given")
            obs.reset(u[0], y[0])
            b = obs.run_batch(u, y, V)
            classic[name][dname] = _fault_errors(b.f_hat, sc["f"], t, t_eval)
    out = {"setup": {"duration_s": duration, "t_eval_s": t_eval, "seed": seed, "sample_time_s": 1e-3,
                     "input": "u = 30 + 12 sin(2πt/60) + 1.5·PRBS9 (0.2 s clock) Hz",
                     "plant_validities": "Gaussian memberships in u, r_a = 0.5, 6 uniform centres",
                     "noise_std": list(noise), "mismatch": "plant B_i, D_i scaled by 1.01",
                     "faults": "from 5 s; steps [20, 5, 10]; sinusoids [20, 5, 10] at 0.05/0.04/0.03 Hz"},
           "designs": {k: {"K_P_diag": [np.diag(kp).tolist() for kp in g.K_P], "K_I_diag": np.diag(g.K_I).tolist()}
                       for k, g in designs.items()},
           "classic": classic}
    if not adaptive:
        return out
    Vs = plant_validities(plant, u, switching=True)
    rows = []
    base_sigma = np.array([20.0, 5.0, 10.0])
    for faults in ("small", "big"):
        amp = (20.0, 5.0, 10.0) if faults == "small" else (500.0, 100.0, 200.0)
        f = d1_faults(t, "sinusoid", amplitudes=amp)
        y = simulate_plant(obs_model, u, Vs, f)
        for sig_name, sigma in (("[20, 5, 10]", base_sigma), ("30·[20, 5, 10]", 30 * base_sigma)):
            row = {"sigma": sig_name, "faults": faults}
            for col, g, mode, comp in (("oracle_h2", designs["h2_wv10"], "given", True),
                                       ("measured_residual_h2", designs["h2_wv10"], "adaptive", False),
                                       ("adaptive31_h2", designs["h2_wv10"], "adaptive", True),
                                       ("adaptive31_published", designs["published"], "adaptive", True)):
                opts = AdaptiveValidityOptions(sigma=sigma, compensate_fault=comp)
                obs = PIMultiObserver(obs_model, g, validity=mode, adaptive=opts)
                obs.reset(u[0], y[0])
                b = obs.run_batch(u, y, Vs if mode == "given" else None)
                e = _fault_errors(b.f_hat, f, t, t_eval)
                e["mean_abs_validity_error"] = float(np.mean(np.abs(b.validities - Vs)[t >= t_eval]))
                e["n_held"] = obs.n_held
                row[col] = e
            rows.append(row)
    # blended plant (docs/method.md §4.6 safeguard 4): memberships with r_a = 0.15 are not one-hot
    blended = published_models(validity=True, radius=0.15)
    Vb = plant_validities(blended, u)
    f = d1_faults(t, "sinusoid")
    y = simulate_plant(obs_model, u, Vb, f)
    row = {"sigma": "30·[20, 5, 10]", "faults": "small, blended plant (r_a = 0.15)"}
    for col, mode in (("oracle_h2", "given"), ("adaptive31_h2", "adaptive")):
        obs = PIMultiObserver(obs_model, designs["h2_wv10"], validity=mode,
                              adaptive=AdaptiveValidityOptions(sigma=30 * base_sigma))
        obs.reset(u[0], y[0])
        b = obs.run_batch(u, y, Vb if mode == "given" else None)
        row[col] = _fault_errors(b.f_hat, f, t, t_eval)
    rows.append(row)
    out["adaptive"] = rows
    return out


def format_study(study: dict) -> str:
    """Markdown tables of :func:`published_plant_study` (relative RMSE per channel)."""
    lines = []
    designs = list(study["designs"])
    lines.append("| scenario | " + " | ".join(designs) + " |")
    lines.append("|---" * (len(designs) + 1) + "|")
    for name, row in study["classic"].items():
        cells = []
        for d in designs:
            key = "final_abs_error" if name == "step" else "relative_rmse"
            cells.append(", ".join(f"{v:.3g}" for v in row[d][key]))
        lines.append(f"| {name}{' (final abs error)' if name == 'step' else ''} | " + " | ".join(cells) + " |")
    if "adaptive" in study:
        cols = ["oracle_h2", "measured_residual_h2", "adaptive31_h2", "adaptive31_published"]
        lines.append("")
        lines.append("| σ | faults | " + " | ".join(cols) + " |")
        lines.append("|---" * (len(cols) + 2) + "|")
        for r in study["adaptive"]:
            cells = [", ".join(f"{v:.3g}" for v in r[c]["relative_rmse"]) if c in r else "–" for c in cols]
            lines.append(f"| {r['sigma']} | {r['faults']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def lmi_study(rtol: float = 1e-4) -> dict[str, Any]:
    """docs/method.md §4 LMI figures on the published models: necessary bound, per-channel bisection of
    the largest α of LMI (17), the H2 design (w_v = 10), the feasibility design at α = 5·10⁻⁴
    and the check of the published gains (36).  Plain data."""
    from fdi_monitor.synthesis.pi_lmi import (check_gains, design_decay, design_h2, max_decay_rate,
                                              necessary_alpha_bound)

    model = published_models(validity=False)
    bound, rho, j = necessary_alpha_bound(model)
    ch_bounds = [(1 - max(lm.A[c, c] for lm in model.models) ** 2) / 2 for c in range(3)]
    h2, h2c = design_h2(model, w_v=10.0)
    dec, decc = design_decay(model, alpha=5e-4)
    chk = check_gains(model, published_gains())
    diag = lambda g: {"K_P_diag": [np.diag(k).tolist() for k in g.K_P], "K_I_diag": np.diag(g.K_I).tolist()}
    return {
        "necessary_alpha_bound": bound, "max_spectral_radius": rho, "argmax_model": j,
        "channel_bounds": dict(zip(CHANNELS, ch_bounds)),
        "channel_max_alpha": dict(zip(CHANNELS, max_decay_rate(model, rtol=rtol))),
        "h2_wv10": {**diag(h2), "feasible": h2c.feasible, "status": h2c.status, "h2_bound": h2c.gamma,
                    "certified_alpha": h2c.alpha, "max_vertex_eig": max(h2c.vertex_max_eig)},
        "decay_alpha_5e-4": {**diag(dec), "feasible": decc.feasible, "status": decc.status,
                             "max_vertex_eig": max(decc.vertex_max_eig)},
        "published_check": {"feasible": chk.feasible, "alpha": chk.alpha,
                            "channel_alpha": dict(zip(CHANNELS, chk.extra["channel_alpha"])),
                            "spectral_radius_alpha_limit": dict(zip(CHANNELS, chk.extra["spectral_radius_alpha_limit"])),
                            "slowest_vertex_eigenvalue": dict(zip(CHANNELS, chk.extra["slowest_vertex_eigenvalue"]))},
    }


def main(argv=None) -> int:
    """``python -m dfim_fdi.published_plant [--json OUT.json] [--duration S]``: print the docs/method.md §4 tables."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description="docs/method.md §4 study on the published six-model DFIM plant")
    ap.add_argument("--json", default=None, help="write the full study as JSON here")
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds (default 120)")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    args = ap.parse_args(argv)
    lmi = lmi_study()
    print(json.dumps(lmi, indent=1))
    study = published_plant_study(duration=args.duration, seed=args.seed)
    study["lmi"] = lmi
    print(format_study(study))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(study, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
