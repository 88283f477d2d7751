"""Seed-001 reproduction: eq. (31) actuator faults on the nonlinear satellite, fuzzy
descriptor PMID (q = 1, 2) vs corrected PD, and fault detection (docs/method.md §5, §5.9).

``main(out_dir, quick=False)`` (called by ``fdi-monitor reproduce seed001 --out DIR``) writes

* ``seed001_summary.json`` — every table below plus the claims checked;
* ``seed001_rmse.json`` — fault RMSE per axis (N·m) for PMID q = 1, q = 2 and PD, over
  ``t ≥ 10 s`` and the same excluding 3 s after each jump (40/60/80 s), noise-free and with
  gyro noise σ = 10⁻⁴ rad/s (docs/method.md §5.9 table), plus (full runs) the design variants ρ_d = 0,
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
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from fdi_monitor.observers.descriptor import DescriptorRankError, check_rank_conditions, literal_pd_check
from satellite_fdi.configs import write_configs
from satellite_fdi.faults import eq31_jumps
from satellite_fdi.model import CHANNELS, build_ts_model
from satellite_fdi.params import SatelliteParameters
from satellite_fdi.study import (FAULT_ONSETS, LABELS, OBSERVERS, RMSE_LIMIT, T_EXCLUDE, T_SKIP,
                                 design_all, detection_study, discretisation_study, fault_rmse,
                                 plain, run_observer, simulate, ts_exactness)

__all__ = ["main", "OBSERVERS", "LABELS", "design_all", "fault_rmse", "run_observer",
           "detection_study", "FAULT_ONSETS"]

_simulate = simulate      # the name bench/_records.py imports


def _note_clipping(ax, series, t) -> None:
    """Say on the axes when the y-limits cut off part of the curves: which part (the
    start-up transient of x̂(0) = 0, or later transients too) and how far it goes."""
    lo, hi = ax.get_ylim()
    data = np.stack([np.asarray(v, float) for v in series])
    out_hi = np.nan_to_num(data, nan=lo) > hi
    out_lo = np.nan_to_num(data, nan=hi) < lo
    outside = np.flatnonzero((out_hi | out_lo).any(axis=0))
    if outside.size == 0:
        return
    t_last = float(t[outside[-1]])
    what = (f"the start-up transient (x̂(0) = 0, t ≤ {t_last:.1g} s)" if t_last < 0.05 * float(t[-1])
            else "transients (start-up, fault onsets)")
    reach = []
    if out_hi.any():
        reach.append(f"up to {data[out_hi].max():.3g}")
    if out_lo.any():
        reach.append(f"down to {data[out_lo].min():.3g}")
    ax.text(0.99, 0.02, f"y-axis clipped: {what} goes {' and '.join(reach)} N·m",
            transform=ax.transAxes, ha="right", va="bottom", fontsize=7, color="0.3")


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
            _note_clipping(ax, [est[nm][:, j] for nm in names], t)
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
                _note_clipping(ax, [(est[nm] - f)[:, j] for nm in names], t)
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
            axs[j].set_ylabel(f"{ch}-axis |f̂| (N·m)")
            axs[j].legend(loc="lower right", fontsize=7)
        axs[-1].set_xlabel("time (s)")
        axs[0].set_title("Fig. 13: detection on the actuator channels (PMID q=1, gyro noise)")
        save(fig, "fig13_detection.png")
    return files


def _design_all_explained(model, log, **kw) -> dict:
    """:func:`design_all`, with cvxpy's "Solution may be inaccurate" turned into what it means
    for the result: the solver stopped short of its tolerances, and the certificate —
    every vertex LMI recomputed with numpy from the returned gains — decides whether the
    design holds."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        designs = design_all(model, **kw)
    inaccurate = [w for w in caught if "inaccurate" in str(w.message)]
    for w in caught:
        if w not in inaccurate:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if inaccurate or any("inaccurate" in str(c.status) for _, c in designs.values()):
        verdicts = ", ".join(
            f"{name} {cert.status} → certificate {'holds' if cert.feasible else 'FAILS'} "
            f"(margin {cert.margin:.3g})" for name, (_, cert) in designs.items())
        log(f"cvxpy said \"Solution may be inaccurate\" ({len(inaccurate)}×): the solver stopped "
            f"short of its tolerances; what counts is the certificate, every vertex LMI "
            f"recomputed with numpy from the returned gains: {verdicts}")
    return designs


def main(out_dir, quick: bool = False, figures: bool = True) -> dict:
    """Run the seed-001 reproduction and write tables (JSON), figures (PNG) and design files
    into ``out_dir``; returns the summary dictionary."""
    t_start = time.perf_counter()

    def log(msg: str) -> None:   # progress on stderr: the whole run takes tens of seconds
        print(f"[seed001 {time.perf_counter() - t_start:5.1f} s] {msg}", file=sys.stderr, flush=True)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    duration = 90.0 if quick else 120.0
    fault_free = 60.0 if quick else 600.0
    fine = 45.0 if quick else 120.0
    params = SatelliteParameters()
    model = build_ts_model(params)
    jumps = tuple(tj for tj in eq31_jumps() if tj < duration)

    # -- model facts, literal PD -------------------------------------------------------
    model_info: dict[str, Any] = {"ts_exactness": ts_exactness(model, params),
                                  "rank_conditions": check_rank_conditions(model)}
    try:
        literal_pd_check(model)
        model_info["literal_pd"] = {"buildable": True}
    except DescriptorRankError as exc:
        model_info["literal_pd"] = {"buildable": False, "explanation": str(exc), **exc.details}

    # -- designs -----------------------------------------------------------------------
    log("LMI designs (PD, PMID q=1, q=2)")
    designs = _design_all_explained(model, log)
    design_info = {name: {**cert.to_dict(), "gains_design": g.design} for name, (g, cert) in designs.items()}

    # -- eq. (31) runs -----------------------------------------------------------------
    rmse: dict[str, Any] = {"window": f"t >= {T_SKIP} s", "excluded_after_jumps_s": T_EXCLUDE,
                            "jumps_s": list(jumps), "duration_s": duration, "units": "N·m",
                            "axes": list(CHANNELS), "cases": {}}
    est_nominal = None
    rec_nominal = None
    for case, noise in (("nominal", 0.0), ("gyro_noise_1e-4", 1e-4)):
        log(f"eq. (31) run, {case}: {duration:g} s simulated, three observers")
        rec = simulate(duration, noise, 1)
        est = {name: run_observer(model, g, rec, params.sample_time).f_hat for name, (g, _) in designs.items()}
        rmse["cases"][case] = {
            "gyro_noise_std": noise, "max_abs_omega": float(np.abs(rec.omega).max()),
            "rmse": {name: fault_rmse(rec.t, e, rec.fault) for name, e in est.items()},
            "rmse_excluding_jumps": {name: fault_rmse(rec.t, e, rec.fault, jumps=jumps)
                                     for name, e in est.items()}}
        if case == "nominal":
            est_nominal, rec_nominal = est, rec
    # design variants of docs/method.md §5.9 (noise-free run): pure PMI (ρ_d = 0), smaller disk, z = fault
    # error only.  Full runs only (each needs three more LMI solves).
    if not quick:
        variants = {"rho_d_0": {"rho_d": 0.0}, "radius_5": {"radius": 5.0},
                    "performance_fault": {"performance": "fault"}}
        rmse["variants"] = {}
        for vname, kw in variants.items():
            log(f"design variant {vname}")
            vd = _design_all_explained(model, log, **kw)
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
    log(f"discretisation study ({fine:g} s)")
    disc = discretisation_study(model, designs, fine)
    log(f"detection study ({fault_free:g} s fault-free, {10 if quick else 40} start-ups, one faulty run)")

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
        log("figures")
        files = _figures(out, rec_nominal.t, rec_nominal.fault, est_nominal, det_runs)
    files += write_configs(out, designs=designs, evaluation=ev_cfg, model=model)

    summary = {"seed": "001", "quick": bool(quick), "claims": claims, "rmse": rmse,
               "design": design_info, "model": model_info, "discretisation": disc,
               "detection": detection, "files": files,
               "runtime_s": time.perf_counter() - t_start}
    for name, obj in (("seed001_rmse.json", rmse), ("seed001_design.json", design_info),
                      ("seed001_model.json", model_info), ("seed001_discretisation.json", disc),
                      ("seed001_detection.json", detection), ("seed001_summary.json", summary)):
        (out / name).write_text(json.dumps(plain(summary if name == "seed001_summary.json" else obj),
                                           indent=2, allow_nan=True))
    return summary


if __name__ == "__main__":  # pragma: no cover
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    s = main(a.out, quick=a.quick)
    print(json.dumps(s["claims"], indent=2))
