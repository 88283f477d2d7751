"""Multi-model identification of the DFIM drive from simulated data ([DFIM], section 3).

The generic pipeline (:mod:`fdi_monitor.identification`) applied to the simulator of
:mod:`dfim_fdi.plant`: 120 s identification run (APRBS Ω_ref ∈ U[0, 200] rpm, PRBS9 load,
sensor noise σ = (0.5 rpm, 0.05 A, 0.1 A)), held-out validation run of the same class with
another seed, NRMSE (docs/method.md §3.5) one-step-ahead and free run for the multi-model and for a
single global model of the same structure (Figure 5), and the Figures 2–5 plots.

    from dfim_fdi.identify import DfimIdentificationConfig, identify_dfim
    out = identify_dfim(DfimIdentificationConfig())
    out.model.save("dfim_multimodel.yaml"); out.report["nrmse"]
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from fdi_monitor.identification import (IdentificationOptions, OutputStructure, identify_global,
                                        identify_multimodel, nrmse_report)
from fdi_monitor.multimodel import DecoupledMultiModel

from .plant import CHANNELS, UNITS, DfimRun, DfimSimulator

__all__ = ["DFIM_DEFAULTS", "DfimIdentificationConfig", "DfimIdentificationOutput", "identify_dfim", "TABLE2",
           "REFERENCE_NRMSE", "make_plots"]

# Table 2 of [DFIM] (NRMSE of the modelling errors), speed, i_rd, i_rq.
TABLE2 = {"speed": 0.0243, "i_rd": 0.0947, "i_rq": 0.0214}
# NRMSE of an independent first implementation (N = 6, 0-200 rpm; docs/method.md §3.5).
REFERENCE_NRMSE = {
    "multimodel_first_order_wls": {"free_run": [0.125, 1.02, 0.086], "free_run_measured_validity": [0.124, 1.04, 0.086],
                                   "one_step": [0.015, 0.127, 0.024]},
    "global_first_order": {"free_run": [0.486, 1.24, 0.086], "one_step": [0.013, 0.127, 0.016]},
    "multimodel_arx22": {"free_run": [0.200, 0.88, 0.087], "free_run_measured_validity": [0.191, 0.90, 0.087],
                         "one_step": [0.017, 0.072, 0.023]},
    "noise_floor": [0.004, 0.014, 0.007],
}


# Pipeline settings used for the DFIM (docs/dfim_identification.md explains the choice):
# r_a = 0.15 (N = 6, docs/method.md §3), order test RDI/AIC per cluster and output, cross-output terms
# by AIC forward selection, estimation weights = memberships for radius 2 r_a, batch WLS.
DFIM_DEFAULTS = dict(radius=0.15, coupling="aic", weight_radius=2.0, lam=1.0, rho_max=0.999)


@dataclass
class DfimIdentificationConfig:
    """Data settings of the DFIM identification (defaults docs/method.md §4.9 / §3).

    duration : identification and validation run length, s (120).
    seed : identification realisation (0).  validation_seed : held-out realisation (1).
    scenario / validation_scenario : operating-scenario presets of :mod:`dfim_fdi.plant`.
    noise_std : sensor noise σ (rpm, A, A), default the scenario's (0.5, 0.05, 0.1).
    eval_skip : samples excluded at the start of the validation NRMSE (1000 = 1 s).
    global_orders : structure of the global model: ``"multimodel_max"`` (per output, the
        largest order used by the multi-model) or a list of orders.
    options : :class:`~fdi_monitor.identification.IdentificationOptions` (default
        :data:`DFIM_DEFAULTS`).
    """

    duration: float = 120.0
    seed: int = 0
    validation_seed: int = 1
    scenario: str = "identification"
    validation_scenario: str = "validation"
    noise_std: tuple | None = None
    eval_skip: int = 1000
    global_orders: object = "multimodel_max"
    options: IdentificationOptions = field(default_factory=lambda: IdentificationOptions(**DFIM_DEFAULTS))

    def __post_init__(self):
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise ValueError(f"`duration` = {self.duration}: must be a positive number of seconds")
        if self.seed == self.validation_seed:
            raise ValueError(f"`validation_seed` = {self.validation_seed} equals `seed`: validation data "
                             "must be another realisation")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["options"] = self.options.to_dict()
        return d


@dataclass
class DfimIdentificationOutput:
    model: DecoupledMultiModel
    global_model: DecoupledMultiModel
    report: dict
    identification_run: DfimRun
    validation_run: DfimRun
    evaluation: dict
    global_evaluation: dict


def _simulate(cfg: DfimIdentificationConfig, seed: int, scenario: str) -> tuple[DfimRun, DfimSimulator]:
    sim = DfimSimulator(seed=seed, scenario=scenario, noise_std=cfg.noise_std)
    return sim.run(cfg.duration), sim


def _r(v: dict) -> dict:
    """Rounded NRMSE values; a diverged free run (inf) is reported as ``null``."""
    return {k: (float(f"{x:.5g}") if math.isfinite(x) else None) for k, x in v.items()}


def identify_dfim(cfg: DfimIdentificationConfig | None = None,
                  progress: Callable[[str], None] | None = None) -> DfimIdentificationOutput:
    """Run the whole pipeline: simulate, identify, evaluate on held-out data, report."""
    cfg = DfimIdentificationConfig() if cfg is None else cfg
    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    say("simulating identification data")
    ident, sim_i = _simulate(cfg, cfg.seed, cfg.scenario)
    say("simulating validation data")
    val, sim_v = _simulate(cfg, cfg.validation_seed, cfg.validation_scenario)
    t_sim = time.perf_counter() - t_start
    prov = {"data": {"identification": {**sim_i.describe(), "duration": cfg.duration},
                     "validation": {**sim_v.describe(), "duration": cfg.duration}},
            "config": {k: v for k, v in cfg.to_dict().items() if k != "options"}}
    t0 = time.perf_counter()
    res = identify_multimodel(ident.u, ident.y, ident.meta["params"]["sample_time"], cfg.options,
                              output_names=CHANNELS, output_units=UNITS, input_names=("f_r",),
                              provenance=prov, progress=say)
    if cfg.global_orders == "multimodel_max":
        g_orders = [max(row[j].order for row in res.structures) for j in range(len(CHANNELS))]
    else:
        g_orders = [int(o) for o in cfg.global_orders]
    coupled = [sorted({c for row in res.structures for c in row[j].coupled}) for j in range(len(CHANNELS))]
    g_struct = [OutputStructure(o, tuple(c)) for o, c in zip(g_orders, coupled)]
    say(f"global model, orders {g_orders}")
    glob = identify_global(ident.u, ident.y, ident.meta["params"]["sample_time"], g_struct, cfg.options,
                           output_names=CHANNELS, output_units=UNITS, input_names=("f_r",),
                           provenance={"data": prov["data"]})
    t_id = time.perf_counter() - t0
    say("evaluating on validation data")
    t0 = time.perf_counter()
    ev = nrmse_report(res.model, val.u, val.y, cfg.eval_skip)
    gev = nrmse_report(glob.model, val.u, val.y, cfg.eval_skip, free_run_sources=("own",))
    ev_id = nrmse_report(res.model, ident.u, ident.y, cfg.eval_skip, free_run_sources=("own",))
    t_ev = time.perf_counter() - t0
    sk = cfg.eval_skip
    floor = np.sqrt((val.noise[sk:] ** 2).sum(0) / (val.y[sk:] ** 2).sum(0))
    mm1, g1 = ev["one_step"], gev["one_step"]
    mmf, gf = ev["free_run"], gev["free_run"]
    report = {
        "nrmse": {"one_step": {"multimodel": _r(mm1), "global": _r(g1)},
                  "free_run": {"multimodel": _r(mmf), "global": _r(gf)}},
        "nrmse_free_run_measured_validity": {"multimodel": _r(ev["free_run_measured_validity"])},
        "nrmse_identification_data": {"one_step": _r(ev_id["one_step"]), "free_run": _r(ev_id["free_run"])},
        "noise_floor": dict(zip(CHANNELS, [float(f"{v:.3g}") for v in floor])),
        "table2": TABLE2,
        "checks": {
            "one_step_multimodel_le_table2": {c: bool(mm1[c] <= TABLE2[c]) for c in CHANNELS},
            "free_run_multimodel_le_global": {c: bool(mmf[c] <= gf[c]) for c in CHANNELS},
            "free_run_speed_multimodel_better": bool(mmf["speed"] < gf["speed"]),
        },
        "reference_nrmse": REFERENCE_NRMSE,
        "model": {"n_models": res.model.n_models, "state_dims": res.model.state_dims,
                  "structures": [[s.to_dict() for s in row] for row in res.structures],
                  "spectral_radius": [float(f"{lm.spectral_radius():.6g}") for lm in res.model.models],
                  "radius": res.model.validity.radius,
                  "centres_raw": np.round(res.clustering.centres_raw, 4).tolist(),
                  "centre_signals": ["f_r (Hz)", "speed (rpm)", "i_rd (A)", "i_rq (A)"],
                  "rejected": res.rejected,
                  "local_steady_gain": _local_gains(res.model)},
        "global_model": {"requested_structures": [s.to_dict() for s in g_struct],
                         "structures": [s.to_dict() for s in glob.structures[0]],
                         "spectral_radius": float(glob.model.models[0].spectral_radius()),
                         "rejected": glob.rejected},
        "order_tests": res.order_tests,
        "data": {"duration": cfg.duration, "sample_time": ident.meta["params"]["sample_time"],
                 "seed": cfg.seed, "validation_seed": cfg.validation_seed,
                 "scenario": sim_i.scenario.to_dict(), "eval_skip_samples": sk,
                 "validation_ranges": {c: [float(val.y[:, j].min()), float(val.y[:, j].max())]
                                       for j, c in enumerate(CHANNELS)}},
        "options": cfg.options.to_dict(),
        "validity_for_one_step": "V(k-1) from measured [u, y] (strictly causal)",
        "validity_for_free_run": "V(k) from [u(k), model's own output]",
        "timing_s": {"simulation": round(t_sim, 3), "identification": round(t_id, 3),
                     "evaluation": round(t_ev, 3)},
    }
    return DfimIdentificationOutput(res.model, glob.model, report, ident, val, ev, gev)


def _local_gains(model: DecoupledMultiModel) -> list[list[float]]:
    """Static gain dy/du of every local model (per output), for comparison with physics."""
    out = []
    for lm in model.models:
        g = lm.C @ np.linalg.solve(np.eye(lm.n) - lm.A, lm.B)
        out.append([float(f"{v:.4g}") for v in g[:, 0]])
    return out


def make_plots(out: DfimIdentificationOutput, directory: str | Path, window: tuple[float, float] = (10.0, 30.0)) -> list[Path]:
    """Figures 2–5 style PNGs: real vs multi-model output and modelling error per output
    (free run and one-step), global vs multi-model, validities.  Returns the written paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    val = out.validation_run
    t = val.t
    pred = out.evaluation["predictions"]
    gpred = out.global_evaluation["predictions"]
    paths = []
    names = {"speed": ("fig2_speed.png", "speed (rpm)"), "i_rd": ("fig3_i_rd.png", "i_rd (A)"),
             "i_rq": ("fig4_i_rq.png", "i_rq (A)")}
    w = (t >= window[0]) & (t < window[1])
    for j, c in enumerate(CHANNELS):
        fname, label = names[c]
        fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=False)
        ax[0].plot(t, pred["free_run"][:, j], lw=0.6, color="C1", label="multi-model, free run")
        ax[0].plot(t, val.y[:, j], lw=0.4, color="k", label="real (measured)")
        ax[0].set_ylabel(label)
        ax[0].legend(loc="upper right", fontsize=8)
        ax[0].set_title(f"{c}: validation data (seed {out.report['data']['validation_seed']}), "
                        f"NRMSE free run {out.report['nrmse']['free_run']['multimodel'][c]:.3g}, "
                        f"one-step {out.report['nrmse']['one_step']['multimodel'][c]:.3g}")
        ax[1].plot(t[w], pred["free_run"][w, j], lw=0.9, color="C1", label="multi-model free run")
        ax[1].plot(t[w], pred["one_step"][w, j], lw=0.8, ls="--", color="C2", label="multi-model one-step")
        ax[1].plot(t[w], val.y[w, j], lw=0.6, color="k", label="real")
        ax[1].set_ylabel(label)
        ax[1].legend(loc="upper right", fontsize=8)
        ax[2].plot(t, val.y[:, j] - pred["free_run"][:, j], lw=0.5, label="error, free run")
        ax[2].plot(t, val.y[:, j] - pred["one_step"][:, j], lw=0.5, label="error, one-step")
        ax[2].set_ylabel("modelling error")
        ax[2].set_xlabel("t (s)")
        ax[2].legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        p = d / fname
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for j, c in enumerate(CHANNELS):
        ax[j].plot(t[w], val.y[w, j], lw=0.8, color="k", label="real")
        ax[j].plot(t[w], pred["free_run"][w, j], lw=0.8, label=f"multi-model ({out.report['nrmse']['free_run']['multimodel'][c]:.3g})")
        ax[j].plot(t[w], gpred["free_run"][w, j], lw=0.8, label=f"global model ({out.report['nrmse']['free_run']['global'][c]:.3g})")
        ax[j].set_ylabel(names[c][1])
        ax[j].legend(loc="upper right", fontsize=8)
    ax[0].set_title("Figure 5 analogue: free run, multi-model vs single global model (NRMSE in legend)")
    ax[-1].set_xlabel("t (s)")
    fig.tight_layout()
    p = d / "fig5_global_vs_multimodel.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    fig, ax = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    V = pred["free_run_measured_validity_V"]
    for i in range(V.shape[1]):
        ax[0].plot(t[w], V[w, i], lw=0.8, label=f"V_{i + 1}")
    ax[0].set_ylabel("validity")
    ax[0].legend(loc="upper right", fontsize=7, ncol=V.shape[1])
    ax[1].plot(t[w], val.omega_ref[w], lw=0.8, label="Ω_ref")
    ax[1].plot(t[w], val.y[w, 0], lw=0.6, label="Ω measured")
    ax[1].set_ylabel("rpm")
    ax[1].set_xlabel("t (s)")
    ax[1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    p = d / "validities.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def write_report(report: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(report, indent=2, default=_json_default) + "\n")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
