"""Seed-001 reproduction: eq. (31) actuator faults on the nonlinear satellite, fuzzy
descriptor PMID (q = 1, 2) vs corrected PD, and fault detection (SPEC C, D.2).

``main(out_dir, quick=False)`` (called by ``fdi-monitor reproduce seed001 --out DIR``) writes

* ``seed001_summary.json`` — every table below plus the claims checked;
* ``seed001_rmse.json`` — fault RMSE per axis (N·m) for PMID q = 1, q = 2 and PD, over
  ``t ≥ 10 s`` and the same excluding 3 s after each jump (40/60/80 s), noise-free and with
  gyro noise σ = 10⁻⁴ rad/s (SPEC D.2 table), plus (full runs) the design variants ρ_d = 0,
  r = 5 and z = fault error;
* ``seed001_design.json`` — LMI certificates (γ, recomputed vertex-LMI eigenvalues, poles,
  gain norms, synthesis time);
* ``seed001_model.json`` — T-S exactness inside the box, max |ω|, rank conditions, the
  literal-PD check and its explanation;
* ``seed001_discretisation.json`` — the 2 ms streaming observer against a fine-step
  (0.1 ms) reference and against more RK4 substeps;
* ``seed001_detection.json`` — thresholds from a fault-free 10-min run, false alarms on an
  independent fault-free 10-min run (gyro noise + disturbance), detection delays and
  isolation on the eq. (31) run;
* ``fig01…fig12_*.png`` like the paper's Figures 1-12 (estimates vs faults, estimation
  errors), ``fig13_detection.png``;
* ``satellite_model.yaml``, ``satellite_pmid_q1.yaml``, ``satellite_pmid_q2.yaml``,
  ``satellite_pd.yaml``, ``satellite_monitor.yaml`` — the designed files (same content as
  ``config/``, see :mod:`satellite_fdi.configs`).

``quick=True`` shortens every run (90 s faulty run, 60 s fault-free runs, 45 s fine-step
check) for tests; the claims are still checked on it.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from fdi_monitor.observers.descriptor import (DescriptorObserver, DescriptorRankError,
                                              check_rank_conditions, literal_pd_check)
from fdi_monitor.synthesis.descriptor_lmi import design_descriptor_observer
from satellite_fdi.faults import eq31_jumps, eq31_scenario
from satellite_fdi.model import CHANNELS, build_ts_model
from satellite_fdi.params import SatelliteParameters
from satellite_fdi.plant import SatellitePlant

__all__ = ["main", "OBSERVERS", "design_all", "fault_rmse", "run_observer", "detection_study",
           "FAULT_ONSETS"]

#: name -> (structure, q) of the three observers compared (SPEC D.2)
OBSERVERS = {"pmid_q1": ("pmid", 1), "pmid_q2": ("pmid", 2), "pd": ("pd", 1)}
LABELS = {"pmid_q1": "PMID q=1", "pmid_q2": "PMID q=2", "pd": "PD (corrected)"}
#: first time each eq. (31) component is non-zero (s)
FAULT_ONSETS = {"x": 60.0, "y": 30.0, "z": 40.0}

T_SKIP = 10.0          # the first 10 s hold the x̂(0) = 0 transient (SPEC D.2)
T_EXCLUDE = 3.0        # seconds excluded after each jump
RMSE_LIMIT = 0.02      # N·m, issue 5 requirement for PMID q = 1 (excluding jumps)


def design_all(model, radius: float = 20.0, rho_d: float = 1.0, performance: str = "state") -> dict:
    """Design the three observers of :data:`OBSERVERS`; returns ``{name: (gains, cert)}``."""
    return {name: design_descriptor_observer(model, s, q, rho_d=rho_d, radius=radius,
                                             performance=performance)
            for name, (s, q) in OBSERVERS.items()}


def fault_rmse(t: np.ndarray, f_hat: np.ndarray, f: np.ndarray, t_min: float = T_SKIP,
               jumps: tuple = (), exclude: float = T_EXCLUDE) -> list[float]:
    """Per-axis RMSE of ``f_hat − f`` over ``t ≥ t_min`` without ``[t_j, t_j + exclude]``."""
    mask = t >= t_min
    for tj in jumps:
        mask &= ~((t >= tj) & (t <= tj + exclude))
    e = np.asarray(f_hat)[mask] - np.asarray(f)[mask]
    return np.sqrt(np.mean(e ** 2, axis=0)).tolist()


def run_observer(model, gains, rec, sample_time: float, substeps: int = 1):
    """Run a fresh observer (``x̂(0) = 0``, SPEC C.9) over a plant record (batch path)."""
    obs = DescriptorObserver(model, gains, sample_time, substeps=substeps)
    return obs.run_batch(rec.u, rec.y)


def _simulate(duration: float, noise: float, seed: int, faults=True, dt: float = 0.002,
              sample_time: float = 0.002):
    params = SatelliteParameters(gyro_noise_std=noise, seed=seed, dt=dt, sample_time=sample_time)
    plant = SatellitePlant(params, eq31_scenario() if faults else None)
    return plant.run(duration)


def _ts_exactness(model, params: SatelliteParameters, n: int = 20000, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    J = params.inertia()
    hw = np.asarray(params.h_w)
    W = rng.uniform(-0.2, 0.2, size=(n, 3))
    A = np.asarray(model.A)
    wts = model.weights(W)
    fts = np.einsum("ki,iab,kb->ka", wts, A, W)
    fnl = -np.linalg.solve(J, np.cross(W, W @ J.T + hw).T).T
    out = W * 2.0    # outside the box the weights saturate: approximate
    wo = model.weights(out)
    fo_ts = np.einsum("ki,iab,kb->ka", wo, A, out)
    fo_nl = -np.linalg.solve(J, np.cross(out, out @ J.T + hw).T).T
    return {"samples": n, "max_abs_error_inside": float(np.abs(fts - fnl).max()),
            "max_abs_f_inside": float(np.abs(fnl).max()),
            "max_abs_error_outside_2x": float(np.abs(fo_ts - fo_nl).max())}


def discretisation_study(model, designs: dict, duration: float, fine_dt: float = 1e-4,
                         coarse_ts: float = 0.002) -> dict:
    """2 ms streaming observer vs a 0.1 ms reference on the same (fine-step) plant run.

    The plant is simulated with RK4 at ``fine_dt`` and sampled every ``fine_dt``; the
    reference observer runs on every sample, the streaming one on every ``coarse_ts`` sample.
    Also compares 1 vs 10 RK4 substeps on the coarse data (integration error alone).
    """
    rec = _simulate(duration, 0.0, 1, True, dt=fine_dt, sample_time=fine_dt)
    dec = int(round(coarse_ts / fine_dt))
    out = {"fine_dt_s": fine_dt, "coarse_sample_time_s": coarse_ts, "duration_s": duration}
    idx = np.arange(0, len(rec), dec)
    t = rec.t[idx]
    for name, (gains, _) in designs.items():
        ref = run_observer(model, gains, rec, fine_dt).f_hat[idx]
        cu, cy = rec.u[idx], rec.y[idx]
        obs1 = DescriptorObserver(model, gains, coarse_ts, substeps=1).run_batch(cu, cy).f_hat
        obs10 = DescriptorObserver(model, gains, coarse_ts, substeps=10).run_batch(cu, cy).f_hat
        m = t >= T_SKIP
        out[name] = {
            "max_abs_diff_vs_fine_Nm": np.abs(obs1 - ref)[m].max(axis=0).tolist(),
            "rms_diff_vs_fine_Nm": np.sqrt(np.mean((obs1 - ref)[m] ** 2, axis=0)).tolist(),
            "max_abs_diff_1_vs_10_substeps_Nm": np.abs(obs1 - obs10)[m].max(axis=0).tolist(),
            "rmse_vs_truth_coarse_Nm": fault_rmse(t, obs1, rec.fault[idx]),
            "rmse_vs_truth_fine_Nm": fault_rmse(t, ref, rec.fault[idx]),
        }
    return out


def detection_study(model, gains, fault_free_s: float, faulty_s: float, noise: float = 1e-4,
                    tau: float = 1.0, factor: float = 2.5, persistence=(3, 5),
                    calibration_seeds=(101, 102, 103), validation_seeds=(201, 202, 203),
                    faulty_seed: int = 13, startup_runs: int = 40) -> tuple[dict, dict, Any]:
    """Thresholds from fault-free data, false alarms on independent fault-free data, and
    detection/isolation on the eq. (31) run (PMID observer, ``fault_signal = f̂_a``).

    The monitor is the generic :class:`fdi_monitor.monitor.FaultMonitor`: low-pass
    evaluation ``|LP_τ(f̂_a)|`` of the fault estimate, thresholds ``factor ×`` the maximum
    over the fault-free calibration runs (:func:`~fdi_monitor.evaluation.calibrate_kmax`),
    k-of-n persistence, diagonal signature; observer warm start from the first sample.
    Every fault-free run lasts ``fault_free_s`` with gyro noise ``noise`` and the orbital
    disturbance (which the fault estimate contains: ``D = F``); calibration and validation
    use disjoint noise seeds.  ``factor`` = 2.5 (not SPEC B.11's 1.5): the observer's start
    transient after a warm start from one noisy gyro sample has a heavy tail on the z axis,
    whose fault-free level is only ~1e-3 N·m; ``startup_runs`` independent 5-s starts
    (seeds 1000…) check it.

    Returns ``(result, evaluation_config, (faulty_record, faulty_monitor_batch))``.
    """
    from fdi_monitor.evaluation import (DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator,
                                        SignatureIsolator, calibrate_kmax)
    from fdi_monitor.monitor import FaultMonitor

    Ts = 0.002
    k_req, n_win = persistence

    def monitor(thresholds):
        ev = ResidualEvaluator(LowPass(3, Ts, tau), FixedThreshold(thresholds),
                               DecisionLogic(3, k=k_req, n=n_win), CHANNELS)
        return FaultMonitor(DescriptorObserver(model, gains, Ts), ev,
                            SignatureIsolator.diagonal(3, fault_names=CHANNELS))

    def run(mon, rec):
        mon.reset(rec.u[0], rec.y[0])
        return mon.run_batch(rec.t, rec.u, rec.y)

    probe = monitor(np.ones(3))
    stats = [run(probe, _simulate(fault_free_s, noise, sd, faults=False)).evaluation
             for sd in calibration_seeds]
    thr = calibrate_kmax(stats, factor)
    mon = monitor(thr)
    validation = []
    for sd in validation_seeds:
        bv = run(mon, _simulate(fault_free_s, noise, sd, faults=False))
        validation.append({"seed": sd, "duration_s": fault_free_s,
                           "false_alarm_samples": bv.detected.sum(axis=0).astype(int).tolist(),
                           "max_statistic_over_threshold": (bv.evaluation.max(axis=0) / thr).tolist()})
    start_max = []
    for sd in range(1000, 1000 + int(startup_runs)):
        bs = run(mon, _simulate(5.0, noise, sd, faults=False))
        start_max.append(bs.evaluation.max(axis=0) / thr)
    start_max = np.array(start_max).reshape(-1, 3)
    rec = _simulate(faulty_s, noise, faulty_seed, faults=True)
    bf = run(mon, rec)
    det = {}
    for j, ch in enumerate(CHANNELS):
        onset = FAULT_ONSETS[ch]
        if onset >= faulty_s:
            continue
        before = (rec.t < onset) & bf.detected[:, j]
        after = np.flatnonzero((rec.t >= onset) & bf.detected[:, j])
        first = float(rec.t[after[0]]) if after.size else None
        det[ch] = {"onset_s": onset, "first_detection_s": first,
                   "delay_s": None if first is None else first - onset,
                   "false_alarm_samples_before_onset": int(before.sum()),
                   # fraction of the samples where the true fault exceeds the threshold
                   # (f_y returns to 0 after 80 s, so "after onset" would be misleading)
                   "detected_fraction_while_fault_above_threshold":
                       float(bf.detected[np.abs(rec.fault[:, j]) > thr[j], j].mean())}
    # isolation: fraction of samples (t ≥ 10 s) whose isolated set equals the set of channels
    # whose true fault magnitude exceeds the threshold
    active = np.abs(rec.fault) > thr[None, :]
    iso_ok = float(np.mean(np.all(bf.isolated == active, axis=1)[rec.t >= T_SKIP]))
    result = {"observer": "pmid_q1", "gyro_noise_std": noise, "signal": "lowpass", "tau_s": tau,
              "calibration": {"rule": f"{factor} x max over fault-free runs",
                              "duration_s_each": fault_free_s, "seeds": list(calibration_seeds)},
              "thresholds_Nm": thr.tolist(),
              "fault_free_max_statistic_Nm": np.max([s.max(axis=0) for s in stats], axis=0).tolist(),
              "persistence": {"k": k_req, "n": n_win},
              "validation": validation,
              "startup_check": {"runs": int(startup_runs), "duration_s_each": 5.0,
                                "seeds": f"1000..{999 + int(startup_runs)}",
                                "max_statistic_over_threshold": start_max.max(axis=0).tolist()
                                if start_max.size else None,
                                "runs_with_alarm": int(np.sum(np.any(start_max >= 1.0, axis=1)))},
              "validation_false_alarm_samples_total": int(sum(sum(v["false_alarm_samples"])
                                                              for v in validation)),
              "faulty_run": {"duration_s": faulty_s, "seed": faulty_seed, "channels": det,
                             "isolation_agreement_fraction_t_ge_10s": iso_ok}}
    ev_cfg = {"source": "fault_signal", "signal": "lowpass", "tau": tau, "thresholds": thr.tolist(),
              "persistence": {"k": k_req, "n": n_win}}
    return result, ev_cfg, (rec, bf)


def _figures(out: Path, t, f, est: dict, detect=None) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    sl = slice(None, None, 5)
    axes = list(enumerate(CHANNELS))

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        files.append(name)

    n = 1
    for group, names in (("PMID", ("pmid_q1", "pmid_q2")), ("PD", ("pd",))):
        for j, ch in axes:
            fig, ax = plt.subplots(figsize=(7, 3.2))
            ax.plot(t[sl], f[sl, j], "k", lw=1.5, label="actual fault")
            for nm in names:
                ax.plot(t[sl], est[nm][sl, j], lw=1, label=LABELS[nm])
            lo, hi = float(f[:, j].min()), float(f[:, j].max())
            pad = 0.25 * max(hi - lo, 0.1)
            ax.set_ylim(lo - pad, hi + pad)       # the x̂(0) = 0 transient would dwarf the faults
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"f_a{ch} (N·m)")
            ax.set_title(f"Fig. {n}: actuator fault estimation, {ch}-axis, {group}")
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)
            save(fig, f"fig{n:02d}_{group.lower()}_estimate_{ch}.png")
            n += 1
    for group, names in (("PD", ("pd",)), ("PMID", ("pmid_q1", "pmid_q2"))):
        for j, ch in axes:
            fig, ax = plt.subplots(figsize=(7, 3.2))
            for nm in names:
                ax.plot(t[sl], (est[nm] - f)[sl, j], lw=1, label=LABELS[nm])
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"error {ch} (N·m)")
            ax.set_title(f"Fig. {n}: fault estimation error, {ch}-axis, {group}")
            if group == "PMID":
                ax.set_ylim(-0.1, 0.1)
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)
            save(fig, f"fig{n:02d}_{group.lower()}_error_{ch}.png")
            n += 1
    if detect is not None:
        rec, bf = detect
        fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        for j, ch in axes:
            axs[j].semilogy(rec.t[sl], np.maximum(bf.evaluation[sl, j], 1e-6), lw=1, label="|lowpass f̂|")
            axs[j].semilogy(rec.t[sl], bf.threshold[sl, j], "r--", lw=1, label="threshold")
            d = np.flatnonzero(bf.detected[:, j])
            if d.size:
                axs[j].axvline(rec.t[d[0]], color="g", lw=0.8, label=f"first alarm {rec.t[d[0]]:.2f} s")
            axs[j].set_ylabel(ch)
            axs[j].legend(loc="lower right", fontsize=7)
        axs[-1].set_xlabel("time (s)")
        axs[0].set_title("Fig. 13: detection on the actuator channels (PMID q=1, gyro noise)")
        save(fig, "fig13_detection.png")
    return files


def main(out_dir, quick: bool = False, figures: bool = True) -> dict:
    """Run the seed-001 reproduction and write tables (JSON), figures (PNG) and design files
    into ``out_dir``; returns the summary dictionary."""
    from satellite_fdi.configs import write_configs

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duration = 90.0 if quick else 120.0
    fault_free = 60.0 if quick else 600.0
    fine = 45.0 if quick else 120.0
    params = SatelliteParameters()
    model = build_ts_model(params)
    jumps = tuple(tj for tj in eq31_jumps() if tj < duration)

    # -- model facts, literal PD -------------------------------------------------------
    model_info: dict[str, Any] = {"ts_exactness": _ts_exactness(model, params),
                                  "rank_conditions": check_rank_conditions(model)}
    try:
        literal_pd_check(model)
        model_info["literal_pd"] = {"buildable": True}
    except DescriptorRankError as exc:
        model_info["literal_pd"] = {"buildable": False, "explanation": str(exc), **exc.details}

    # -- designs -----------------------------------------------------------------------
    designs = design_all(model)
    design_info = {name: {**cert.to_dict(), "gains_design": g.design} for name, (g, cert) in designs.items()}

    # -- eq. (31) runs -----------------------------------------------------------------
    rmse: dict[str, Any] = {"window": f"t >= {T_SKIP} s", "excluded_after_jumps_s": T_EXCLUDE,
                            "jumps_s": list(jumps), "duration_s": duration, "units": "N·m",
                            "axes": list(CHANNELS), "cases": {}}
    est_nominal = None
    rec_nominal = None
    for case, noise in (("nominal", 0.0), ("gyro_noise_1e-4", 1e-4)):
        rec = _simulate(duration, noise, 1)
        est = {name: run_observer(model, g, rec, params.sample_time).f_hat for name, (g, _) in designs.items()}
        rmse["cases"][case] = {
            "gyro_noise_std": noise, "max_abs_omega": float(np.abs(rec.omega).max()),
            "rmse": {name: fault_rmse(rec.t, e, rec.fault) for name, e in est.items()},
            "rmse_excluding_jumps": {name: fault_rmse(rec.t, e, rec.fault, jumps=jumps)
                                     for name, e in est.items()}}
        if case == "nominal":
            est_nominal, rec_nominal = est, rec
    # design variants of SPEC D.2 (noise-free run): pure PMI (ρ_d = 0), smaller disk, z = fault
    # error only.  Full runs only (each needs three more LMI solves).
    if not quick:
        variants = {"rho_d_0": {"rho_d": 0.0}, "radius_5": {"radius": 5.0},
                    "performance_fault": {"performance": "fault"}}
        rmse["variants"] = {}
        for vname, kw in variants.items():
            vd = design_all(model, **kw)
            est = {name: run_observer(model, g, rec_nominal, params.sample_time).f_hat
                   for name, (g, _) in vd.items()}
            rmse["variants"][vname] = {
                "design": kw, "gamma": {name: c.gamma for name, (_, c) in vd.items()},
                "status": {name: c.status for name, (_, c) in vd.items()},
                "certificate_margin": {name: c.margin for name, (_, c) in vd.items()},
                "rmse": {name: fault_rmse(rec_nominal.t, e, rec_nominal.fault) for name, e in est.items()},
                "rmse_excluding_jumps": {name: fault_rmse(rec_nominal.t, e, rec_nominal.fault, jumps=jumps)
                                         for name, e in est.items()}}
    model_info["max_abs_omega_closed_loop"] = rmse["cases"]["nominal"]["max_abs_omega"]
    model_info["inside_box"] = bool(rmse["cases"]["nominal"]["max_abs_omega"] <= 0.2)

    # -- discretisation accuracy --------------------------------------------------------
    disc = discretisation_study(model, designs, fine)

    # -- detection -----------------------------------------------------------------------
    detection, ev_cfg, det_runs = detection_study(model, designs["pmid_q1"][0], fault_free, duration,
                                                  startup_runs=10 if quick else 40)

    # -- claims --------------------------------------------------------------------------
    claims = {}
    for case, c in rmse["cases"].items():
        r = c["rmse"]
        claims[f"pmid_beats_pd_every_axis[{case}]"] = bool(
            all(r["pmid_q1"][j] < r["pd"][j] and r["pmid_q2"][j] < r["pd"][j] for j in range(3)))
        claims[f"pmid_q1_rmse_excl_jumps_le_{RMSE_LIMIT}[{case}]"] = bool(
            max(c["rmse_excluding_jumps"]["pmid_q1"]) <= RMSE_LIMIT)
    claims["zero_false_alarms_fault_free"] = bool(detection["validation_false_alarm_samples_total"] == 0)
    claims["zero_false_alarms_startups"] = bool(detection["startup_check"]["runs_with_alarm"] == 0)
    claims["zero_false_alarms_before_onset"] = bool(
        all(v["false_alarm_samples_before_onset"] == 0 for v in detection["faulty_run"]["channels"].values()))
    claims["all_actuator_faults_detected"] = bool(
        all(v["first_detection_s"] is not None for v in detection["faulty_run"]["channels"].values()))
    claims["synthesis_q2_le_5s"] = bool(design_info["pmid_q2"]["extra"]["time_total_s"] <= 5.0)

    files = []
    if figures:
        files = _figures(out, rec_nominal.t, rec_nominal.fault, est_nominal, det_runs)
    files += write_configs(out, designs=designs, evaluation=ev_cfg, model=model)

    summary = {"seed": "001", "quick": bool(quick), "claims": claims, "rmse": rmse,
               "design": design_info, "model": model_info, "discretisation": disc,
               "detection": detection, "files": files,
               "runtime_s": time.perf_counter() - t_start}
    for name, obj in (("seed001_rmse.json", rmse), ("seed001_design.json", design_info),
                      ("seed001_model.json", model_info), ("seed001_discretisation.json", disc),
                      ("seed001_detection.json", detection), ("seed001_summary.json", summary)):
        (out / name).write_text(json.dumps(_plain(summary if name == "seed001_summary.json" else obj),
                                           indent=2, allow_nan=True))
    return summary


def _plain(obj):
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


if __name__ == "__main__":  # pragma: no cover
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    s = main(a.out, quick=a.quick)
    print(json.dumps(s["claims"], indent=2))
