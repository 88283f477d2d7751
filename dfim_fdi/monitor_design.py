"""DFIM fault monitor design: simulate fault-free runs, calibrate the residual evaluation,
write ``config/dfim_monitor.yaml`` (docs/method.md §4.7, §4.8, §4.10).

Protocol (docs/method.md §4.9, kept so the numbers compare with the reference figures of §4.9 and §4.10):

* excitation class ``monitoring``: APRBS Ω_ref ∈ U[0, 200] rpm, holds U[0.1, 0.5] s, PRBS9
  load 0/2 N·m, sensor noise σ = (0.5 rpm, 0.05 A, 0.1 A);
* thresholds from 6 × 120 s fault-free runs (seeds :data:`CALIB_SEEDS`; docs/method.md §4.9 used 3 × 120 s —
  with activity-adaptive envelopes and cross-validated safety factors 3 records proved too
  few: the extreme fault-free transients of a 10-minute held-out set were not covered);
* false alarms counted on 5 other fault-free 120 s runs (10 simulated minutes, seeds
  :data:`HELDOUT_SEEDS`);
* faults on further realisations (seeds :data:`FAULT_SEEDS`);
* the reported fault estimate's low pass (monitor section ``estimate``) is chosen on docs/method.md §4.8
  single-fault *design* runs with yet other seeds (:data:`DESIGN_FAULT_SEEDS`), never on the
  fault runs that are reported (:func:`choose_estimate_tau`).

Evaluation *variants* (``VARIANTS``) are evaluation-section templates without thresholds;
:func:`calibrate_variant` fills the thresholds from fault-free fault signals.

Command line: ``python -m dfim_fdi.monitor_design --from DIR [--out config/dfim_monitor.yaml]``
writes the monitor chosen by ``fdi-monitor reproduce seed000 --out DIR``; the reproduction
(:mod:`dfim_fdi.reproduce`, which sits above this module) runs the study with these functions.
"""
from __future__ import annotations

import argparse
import copy
import math
import multiprocessing as mp
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from fdi_monitor import metrics
from fdi_monitor.evaluation import (ActivityThreshold, FaultEstimateFilter, ResidualEvaluator,
                                    calibrate_activity, calibrate_kmax)

__all__ = ["CHANNELS", "CALIB_SEEDS", "HELDOUT_SEEDS", "FAULT_SEEDS", "B10_AMPLITUDES", "B10_FREQUENCIES",
           "ONSET", "VARIANTS", "DESIGN_FAULT_SEEDS", "ESTIMATE_TAU_GRID", "choose_estimate_tau",
           "design_fault_jobs", "sinusoid_faults", "experimental_faults", "simulate", "simulate_many",
           "observe", "calibrate_variant", "evaluate", "monitor_document", "write_monitor",
           "default_observer_config", "export_monitor", "LOAD_RULE", "main"]

CHANNELS = ("speed", "i_rd", "i_rq")
UNITS = ("rpm", "A", "A")
CALIB_SEEDS = (100, 101, 102, 103, 104, 105)
HELDOUT_SEEDS = (200, 201, 202, 203, 204)
FAULT_SEEDS = (300, 301, 302)
DESIGN_FAULT_SEEDS = (400, 401, 402)   # docs/method.md §4.8 single faults for choosing the estimate filter only
# reported fault estimate: low-pass time constants tried per channel (s; 0 = raw M f̂)
ESTIMATE_TAU_GRID = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.7, 1.0)
ESTIMATE_SETTLE = 1.0   # s after onset excluded from the fault-estimate NRMSE (observer transient)
RUN_DURATION = 120.0
B10_AMPLITUDES = (20.0, 5.0, 10.0)    # rpm, A, A (docs/method.md §4.8 defaults, in sensor units)
B10_FREQUENCIES = (0.05, 0.04, 0.03)  # Hz
ONSET = 5.0
SCENARIO = "monitoring"

# Decision defaults written into every monitor file (evaluation keys, docs/detection.md §1): a
# latch that clears by itself after 3.0 s at or below 0.8 × the threshold.  Chosen by
# bench/design_latch.py on design seeds 610-613: the shortest release time for which every
# persistent design fault of at least 2x the minimal detectable size gave one ERROR episode and
# no latch was still set at a run's end (release lag <= 3.2 s); the latch only merges episodes,
# so the false alarms of the calibration and the first-detection delays are unchanged.
DECISION = {"hysteresis": 0.8, "latch": True, "release_after_s": 3.0}   # docs/detection.md §1
# plausibility of every sample and the envelope of the identification data (docs/validity.md;
# margin and hold time chosen on design seeds 700-702 by `python -m dfim_fdi.validity_study design`)
VALIDITY = {"envelope": "from_model", "margin": 0.3, "hold_s": 1.0}
# the unmeasured load torque as a disturbance of known direction in the fault signals (docs/validity.md,
# "The load"); chosen by dfim_fdi.robustness.design_load_rule on its design seeds DESIGN_SEEDS (610, 611):
# `python bench/design_load_rule.py`
LOAD_RULE = {"name": "load (unmeasured)", "direction": [0.0, -0.974, -0.2267], "tau": 0.05,
             "noise_perp": 0.0967, "consistency": 1.5, "cone": 0.15, "bound": 2.35, "hold_s": 3.0, "level": 0.8,
             "onset_level": 1.0, "transient": {"sign": [-1.0, 0.0, 0.0], "min_step": 0.335, "bound": 1.33, "hold_s": 0.0}}
VALIDITY["disturbance"] = LOAD_RULE

_FACTORS = [1.2, 1.3, 1.5, 2.0]   # safety factors tried per channel, smallest first (leave-one-out)

# Evaluation templates (thresholds are calibrated).  "calibration" says how:
#   kmax: factor × fault-free max (docs/method.md §4.9);  activity: LP envelope base + gain·a(k), × factor.
VARIANTS: dict[str, dict[str, Any]] = {
    # docs/method.md §4.9 baseline exactly: 1 s low pass on M f̂, 1.5 × fault-free max.
    "b11_lowpass_1s": {"evaluation": {"signal": "lowpass", "tau": 1.0},
                       "calibration": {"method": "kmax", "factor": 1.5}},
    # Faster filter, fixed threshold; safety factor chosen by leave-one-record-out.
    "lowpass_0.2s": {"evaluation": {"signal": "lowpass", "tau": 0.2},
                     "calibration": {"method": "kmax", "factor": _FACTORS}},
    # Faster filters with an input-activity-adaptive threshold (docs/method.md §4.10's idea):
    # τ(k) = base + gain · a(k), a = peak-held |d/dt of the smoothed f_r| decaying with decay_tau.
    "lowpass_0.2s_activity": {"evaluation": {"signal": "lowpass", "tau": 0.2,
                                             "adaptive": {"inputs": [0], "smooth_tau": 0.005, "decay_tau": 0.5}},
                              "calibration": {"method": "activity", "factor": _FACTORS, "floor_quantile": 0.5}},
    "lowpass_0.2s_activity_d0.2": {"evaluation": {"signal": "lowpass", "tau": 0.2,
                                                  "adaptive": {"inputs": [0], "smooth_tau": 0.005, "decay_tau": 0.2}},
                                   "calibration": {"method": "activity", "factor": _FACTORS, "floor_quantile": 0.5}},
    "lowpass_0.1s_activity": {"evaluation": {"signal": "lowpass", "tau": 0.1,
                                             "adaptive": {"inputs": [0], "smooth_tau": 0.005, "decay_tau": 0.5}},
                              "calibration": {"method": "activity", "factor": _FACTORS, "floor_quantile": 0.5}},
    # Same, with each channel's envelope decay chosen on the fault-free records (tightest
    # mean threshold over the grid).
    "lowpass_0.2s_activity_auto": {"evaluation": {"signal": "lowpass", "tau": 0.2,
                                                  "adaptive": {"inputs": [0], "smooth_tau": 0.005, "decay_tau": 0.5}},
                                   "calibration": {"method": "activity", "factor": _FACTORS, "floor_quantile": 0.5,
                                                   "decay_grid": [0.1, 0.2, 0.35, 0.5, 0.8]}},
    "lowpass_0.1s_activity_auto": {"evaluation": {"signal": "lowpass", "tau": 0.1,
                                                  "adaptive": {"inputs": [0], "smooth_tau": 0.005, "decay_tau": 0.5}},
                                   "calibration": {"method": "activity", "factor": _FACTORS, "floor_quantile": 0.5,
                                                   "decay_grid": [0.1, 0.2, 0.35, 0.5, 0.8]}},
    "lowpass_0.05s_activity_auto": {"evaluation": {"signal": "lowpass", "tau": 0.05,
                                                   "adaptive": {"inputs": [0], "smooth_tau": 0.005, "decay_tau": 0.5}},
                                    "calibration": {"method": "activity", "factor": _FACTORS, "floor_quantile": 0.5,
                                                    "decay_grid": [0.1, 0.2, 0.35, 0.5, 0.8]}},
    # CUSUM on a lightly pre-filtered fault signal, normalised by its fault-free spread.
    "cusum": {"evaluation": {"signal": "cusum", "prefilter_tau": 0.05, "drift": 1.0},
              "calibration": {"method": "kmax", "factor": _FACTORS, "normalise": True}},
}


# ------------------------------------------------------------------------------------------
# fault scenarios
# ------------------------------------------------------------------------------------------
def sinusoid_faults(amplitudes: Sequence[float] = B10_AMPLITUDES, on: Sequence[bool] = (True, True, True),
                    onset: float = ONSET, frequencies: Sequence[float] = B10_FREQUENCIES,
                    end: float = math.inf) -> dict:
    """docs/method.md §4.8, §4.9 sensor faults ``A_j sin(2π f_j (t − onset))`` for ``t ≥ onset`` on the
    channels with ``on[j]`` (amplitudes in sensor units: rpm, A, A)."""
    return {c: {"type": "sinusoid", "amplitude": float(a), "frequency_hz": float(f), "start": float(onset),
                "end": end}
            for c, a, f, o in zip(CHANNELS, amplitudes, frequencies, on) if o}


def experimental_faults(speed_amplitude: float = 3.0, current_amplitude: float = 1.0,
                        current_channel: str = "i_rq", frequency: float = 0.2) -> dict:
    """docs/method.md §4.8 experimental-style scenario: speed-sensor fault for 109 ≤ t ≤ 130 s and a
    current-sensor fault for 14 ≤ t ≤ 21 s; the waveform is unreadable in the paper, so an
    oscillating bias ``A sin(2π·0.2 Hz·(t − start))`` of ±3 rpm / ±1 A is used [D]."""
    if current_channel not in ("i_rd", "i_rq"):
        raise ValueError(f"`current_channel` = {current_channel!r}: expected 'i_rd' or 'i_rq'")
    return {"speed": {"type": "sinusoid", "amplitude": speed_amplitude, "frequency_hz": frequency,
                      "start": 109.0, "end": 130.0, "closed": "left"},
            current_channel: {"type": "sinusoid", "amplitude": current_amplitude, "frequency_hz": frequency,
                              "start": 14.0, "end": 21.0, "closed": "left"}}


# ------------------------------------------------------------------------------------------
# simulation (parallel) and observation
# ------------------------------------------------------------------------------------------
def simulate(job: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """One closed-loop run: ``{seed, duration, faults (spec or None), scenario, load (optional
    constant load torque, N·m, instead of the scenario's)}`` → arrays ``t, u (K, 1), y, y_true,
    faults, omega_ref, load_torque`` (top-level so that a process pool can call it)."""
    from dfim_fdi.plant import DfimSimulator

    load = None if job.get("load") is None else {"kind": "constant", "value": float(job["load"])}
    sim = DfimSimulator(faults=job.get("faults"), seed=int(job["seed"]), scenario=job.get("scenario", SCENARIO),
                        load=load)
    run = sim.run(float(job["duration"]))
    return {"t": run.t, "u": run.u.reshape(-1, 1), "y": run.y, "y_true": run.y_true, "faults": run.faults,
            "omega_ref": run.omega_ref, "load_torque": run.load_torque, "seed": int(job["seed"])}


def simulate_many(jobs: Sequence[Mapping[str, Any]], processes: int | None = None) -> list[dict]:
    """Run ``jobs`` with :func:`simulate`, in ``processes`` worker processes (default: the
    number of CPUs, at most 2 — the target machine; 1 = in this process)."""
    jobs = list(jobs)
    if processes is None:
        processes = min(2, os.cpu_count() or 1)
    if processes <= 1 or len(jobs) <= 1:
        return [simulate(j) for j in jobs]
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    with ctx.Pool(processes) as pool:
        return pool.map(simulate, jobs, chunksize=1)


def default_observer_config(model: str = "dfim_multimodel.yaml", gains: Any = None,
                            validity: str = "membership", adaptive: Mapping | None = None) -> dict:
    """Observer section; ``gains=None`` → docs/method.md §4.9's simple design K_P = 0, K_I = 0.1."""
    cfg: dict[str, Any] = {"kind": "pi_multiobserver", "model": model, "validity": validity}
    if gains is None:
        cfg["gains"] = {"method": "b11_simple", "K_P": None, "K_I": np.diag([0.1, 0.1, 0.1]).tolist()}
    else:
        cfg["gains"] = gains
    if adaptive is not None:
        cfg["adaptive"] = dict(adaptive)
    return cfg


def build_observer(cfg: Mapping[str, Any], base_dir: Path):
    """Create the observer; ``gains.K_P: null`` expands to zero K_Pi of the model's sizes."""
    from fdi_monitor import observers
    from fdi_monitor.multimodel import DecoupledMultiModel

    cfg = copy.deepcopy(dict(cfg))
    g = cfg.get("gains")
    if isinstance(g, Mapping) and g.get("K_P") is None:
        mpath = Path(cfg["model"])
        mpath = mpath if mpath.is_absolute() else Path(base_dir) / mpath
        mm = DecoupledMultiModel.load(mpath)
        g = dict(g)
        g["K_P"] = [np.zeros((lm.n, mm.n_outputs)).tolist() for lm in mm.models]
        cfg["gains"] = g
    return observers.create(cfg, base_dir)


def observe(observer, run: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Warm-started batch run of ``observer`` on a simulated record."""
    observer.reset(run["u"][0], run["y"][0])
    b = observer.run_batch(run["u"], run["y"])
    return {"fault_signal": b.fault_signal, "f_hat": b.f_hat, "y_hat": b.y_hat, "residual": b.residual,
            "validities": b.validities}


# ------------------------------------------------------------------------------------------
# the reported fault estimate
# ------------------------------------------------------------------------------------------
def design_fault_jobs(seeds: Sequence[int] = DESIGN_FAULT_SEEDS, duration: float = 40.0) -> list[dict]:
    """docs/method.md §4.8 sinusoid on one sensor at a time (named ``b10_<channel>``) for each design seed."""
    jobs = []
    for seed in seeds:
        for j, ch in enumerate(CHANNELS):
            on = tuple(k == j for k in range(3))
            jobs.append({"name": f"b10_{ch}", "seed": int(seed), "duration": float(duration),
                         "faults": sinusoid_faults(on=on)})
    return jobs


def estimate_nrmse(fault: np.ndarray, estimate: np.ndarray, t: np.ndarray, channel: int,
                   settle: float = ESTIMATE_SETTLE) -> float | None:
    """NRMSE (docs/method.md §4's relative RMSE) of ``estimate[:, channel]`` against the true sensor
    fault, over the fault window from ``settle`` seconds after its onset (None: no window)."""
    active = fault[:, channel] != 0
    win = metrics.fault_windows(active, t)
    if not win:
        return None
    m = active & (t >= win[0][0] + settle)
    if not m.any():
        return None
    return float(metrics.fault_estimate_nrmse(fault[m, channel], estimate[m, channel])[0])


def choose_estimate_tau(runs: Sequence[Mapping[str, Any]], fault_signals: Sequence[np.ndarray],
                        sample_time: float, grid: Sequence[float] = ESTIMATE_TAU_GRID,
                        info: dict | None = None) -> list[float]:
    """Per channel, the low-pass time constant of the reported fault estimate
    (``estimate.lowpass_tau``) minimising the mean fault-estimate NRMSE over the *design*
    single-fault runs (``runs[i]["name"] == "b10_<channel>"``, fault signals ``fault_signals[i]``).

    The filter trades lag (the error grows with τ on the sinusoid) against the fault-free
    spread of ``M f̂`` (model-mismatch transients and the load, docs/method.md §4.9), so the best τ
    differs per channel.  ``info`` receives the mean NRMSE per τ and channel.
    """
    grid = [float(g) for g in grid]
    table = np.full((len(grid), 3), np.nan)
    for gi, tau in enumerate(grid):
        per_channel: list[list[float]] = [[], [], []]
        for run, fs in zip(runs, fault_signals):
            name = str(run.get("name", ""))
            if not name.startswith("b10_") or name[4:] not in CHANNELS:
                continue
            j = CHANNELS.index(name[4:])
            est = FaultEstimateFilter(3, sample_time, tau).batch(fs)
            v = estimate_nrmse(run["faults"], est, run["t"], j)
            if v is not None:
                per_channel[j].append(v)
        for j in range(3):
            if per_channel[j]:
                table[gi, j] = float(np.mean(per_channel[j]))
    if np.isnan(table).all(axis=0).any():
        missing = [CHANNELS[j] for j in range(3) if np.isnan(table[:, j]).all()]
        raise ValueError(f"choose_estimate_tau: no design single-fault run for channel(s) {missing}")
    best = [grid[int(i)] for i in np.nanargmin(table, axis=0)]
    if info is not None:
        info.update({"lowpass_tau": best, "grid": grid,
                     "design_nrmse_mean": {str(g): table[gi].tolist() for gi, g in enumerate(grid)},
                     "design_runs": len(runs)})
    return best


# ------------------------------------------------------------------------------------------
# calibration and evaluation
# ------------------------------------------------------------------------------------------
def _evaluator(ev_cfg: Mapping[str, Any], sample_time: float) -> ResidualEvaluator:
    return ResidualEvaluator.from_config(ev_cfg, len(CHANNELS), sample_time, CHANNELS)


def _fill_thresholds(ev: dict, cal: Mapping[str, Any], stats: list, acts: list, factor: float) -> dict:
    ev = copy.deepcopy(ev)
    method = cal.get("method", "kmax")
    if method == "kmax":
        ev["thresholds"] = calibrate_kmax(stats, factor).tolist()
        ev.pop("adaptive", None)
    elif method == "activity":
        base, gain = calibrate_activity(stats, acts, factor=factor, floor_quantile=cal.get("floor_quantile"))
        ev["thresholds"] = base.tolist()
        ev["adaptive"] = dict(ev["adaptive"], gain=gain.tolist())
    else:
        raise ValueError(f"variant calibration `method` = {method!r}: expected 'kmax' or 'activity'")
    return ev


def calibrate_variant(variant: Mapping[str, Any], signals: Sequence[np.ndarray], inputs: Sequence[np.ndarray],
                      sample_time: float, skip: float = 1.0, info: dict | None = None) -> dict:
    """Fill the thresholds of a variant from fault-free fault signals (K, 3) and inputs (K, 1).

    ``calibration.factor`` is the safety factor on the calibrated envelope (docs/method.md §4.9: 1.5);
    a *list* of factors selects, by leave-one-record-out cross-validation on the calibration
    records only, the smallest factor for which every left-out record stays alarm-free (the
    held-out records are never used to choose).  The first ``skip`` seconds of each record
    (warm-start transient) are ignored, as they are when counting false alarms.  ``info``
    (optional dict) receives the chosen factor and the cross-validation counts.
    """
    ev = copy.deepcopy(dict(variant["evaluation"]))
    cal = dict(variant.get("calibration") or {"method": "kmax", "factor": 1.5})
    n0 = int(round(skip / sample_time))
    if cal.get("normalise") and ev.get("signal") == "cusum":
        # bias/scale of CUSUM: fault-free mean and std of the pre-filtered signal
        filt = np.concatenate([_signed_prefilter(x, sample_time, ev.get("prefilter_tau", 0.0))[n0:] for x in signals])
        ev["bias"] = filt.mean(axis=0).tolist()
        ev["scale"] = np.maximum(filt.std(axis=0), 1e-9).tolist()
    if cal.get("decay_grid") and "adaptive" in ev:
        # per channel, the envelope decay giving the lowest mean calibrated threshold
        # (tightest envelope) on the fault-free records
        grid = [float(d) for d in cal["decay_grid"]]
        objective = np.full((len(grid), 3), np.inf)
        for gi, d in enumerate(grid):
            stats_d, acts_d = _stats_and_activity(dict(ev, adaptive=dict(ev["adaptive"], decay_tau=d)),
                                                  signals, inputs, sample_time, n0)
            base, gain = calibrate_activity(stats_d, acts_d, factor=1.0, floor_quantile=cal.get("floor_quantile"))
            a_mean = np.concatenate(acts_d).mean(axis=0)
            objective[gi] = base + gain * a_mean
        best = [grid[int(i)] for i in np.argmin(objective, axis=0)]
        ev["adaptive"] = dict(ev["adaptive"], decay_tau=best)
        if info is not None:
            info["decay_tau"] = best
            info["decay_objective"] = {str(d): objective[gi].tolist() for gi, d in enumerate(grid)}
    stats, acts = _stats_and_activity(ev, signals, inputs, sample_time, n0)
    factors = cal.get("factor", 1.5)
    factors = sorted(float(f) for f in factors) if isinstance(factors, (list, tuple)) else [float(factors)]
    chosen = np.full(3, factors[-1])
    cv: dict[float, list[int]] = {}
    if len(factors) > 1:
        if len(stats) < 2:
            raise ValueError("cross-validated `calibration.factor` needs at least 2 calibration records")
        undecided = np.ones(3, dtype=bool)
        for f in factors:
            alarms = np.zeros(3, dtype=int)
            for i in range(len(stats)):
                rest = [s for k, s in enumerate(stats) if k != i]
                rest_a = [a for k, a in enumerate(acts) if k != i]
                ev_i = _fill_thresholds(ev, cal, rest, rest_a, f)
                thr = np.asarray(ev_i["thresholds"])[None, :]
                if "adaptive" in ev_i:
                    thr = thr + np.asarray(ev_i["adaptive"]["gain"])[None, :] * acts[i]
                alarms += np.any(stats[i] > thr, axis=0)
            cv[f] = alarms.tolist()
            ok = undecided & (alarms == 0)
            chosen[ok] = f
            undecided &= ~ok
            if not undecided.any():
                break
    if info is not None:
        info.update({"factor": chosen.tolist(), "cross_validation_alarmed_records": cv})
    return _fill_thresholds(ev, cal, stats, acts, chosen)


def _stats_and_activity(ev: Mapping[str, Any], signals, inputs, sample_time: float, n0: int):
    """Fault-free statistics and (if adaptive) activity envelopes, after ``n0`` samples."""
    ev_tmp = dict(ev, thresholds=[1.0, 1.0, 1.0])
    if "adaptive" in ev_tmp:
        ev_tmp["adaptive"] = dict(ev_tmp["adaptive"], gain=[0.0, 0.0, 0.0])
    stats, acts = [], []
    for x, u in zip(signals, inputs):
        e = _evaluator(ev_tmp, sample_time)
        stats.append(e.signal.batch(x)[n0:])
        if isinstance(e.threshold, ActivityThreshold):
            acts.append(e.threshold.activity(u)[n0:])
    return stats, acts


def _signed_prefilter(x: np.ndarray, ts: float, tau: float) -> np.ndarray:
    from scipy.signal import lfilter

    if tau <= 0:
        return np.asarray(x, dtype=float)
    a = math.exp(-ts / tau)
    return lfilter([1 - a], [1, -a], np.asarray(x, dtype=float), axis=0)


def evaluate(ev_cfg: Mapping[str, Any], signal: np.ndarray, u: np.ndarray, sample_time: float,
             isolation_mode: str = "strong") -> dict[str, np.ndarray]:
    """Run evaluation + diagonal-signature isolation (Table 3) on one record."""
    from fdi_monitor.evaluation import SignatureIsolator

    e = _evaluator(ev_cfg, sample_time)
    r = e.batch(signal, u)
    iso = SignatureIsolator.diagonal(3, isolation_mode).batch(r.detected)
    return {"statistic": r.evaluation, "threshold": r.threshold, "detected": r.detected,
            "isolated": iso["isolated"]}


def monitor_document(observer_cfg: Mapping[str, Any], ev_cfg: Mapping[str, Any], provenance: Mapping,
                     estimate_tau: Sequence[float] | float | None = None) -> dict:
    """A complete ``fdi_monitor/monitor`` v1 mapping (CONTRACTS.md); ``estimate_tau`` (s, per
    channel) adds the reported fault estimate's section ``estimate: {lowpass_tau: ...}``."""
    from fdi_monitor.plaindata import to_plain as _plain

    doc = {"format": "fdi_monitor/monitor", "format_version": 1, "channels": list(CHANNELS),
           "observer": _plain(dict(observer_cfg)),
           "evaluation": _plain({"source": "fault_signal", **DECISION, **dict(ev_cfg)}),
           "isolation": {"signature": np.eye(3, dtype=int).tolist(), "mode": "strong"},
           "validity": dict(VALIDITY)}
    if estimate_tau is not None:
        doc["estimate"] = {"lowpass_tau": _plain(np.broadcast_to(np.asarray(estimate_tau, float), (3,)).tolist())}
    doc["provenance"] = _plain(dict(provenance))
    return doc


def write_monitor(path: str | Path, doc: Mapping[str, Any], header: str = "") -> Path:
    from fdi_monitor.plaindata import write_yaml

    path = Path(path)
    write_yaml(path, dict(doc), header)
    return path


def export_monitor(source: str | Path, target: str | Path) -> Path:
    """Copy the monitor chosen by a reproduction (``DIR/dfim_monitor.yaml``) to ``target``:
    a model that lives next to ``target`` is referenced by its file name, any other model is
    written inline so that the monitor file is self-contained."""
    from fdi_monitor.multimodel import DecoupledMultiModel

    source, target = Path(source), Path(target)
    doc = yaml.safe_load(source.read_text())
    obs = doc.get("observer") or {}
    model = obs.get("model")
    if isinstance(model, str):
        import hashlib

        mpath = Path(model) if Path(model).is_absolute() else source.parent / model
        # the thresholds are only valid for this exact model: record its digest
        doc.setdefault("provenance", {})["model_sha256"] = hashlib.sha256(mpath.read_bytes()).hexdigest()
        if mpath.resolve().parent == target.resolve().parent:
            obs["model"] = mpath.name
        else:
            obs["model"] = DecoupledMultiModel.load(mpath).to_dict()
    doc["observer"] = obs
    doc.setdefault("provenance", {})["exported_with"] = "python -m dfim_fdi.monitor_design --from DIR"
    return write_monitor(target, doc, header="DFIM fault monitor, chosen by `fdi-monitor reproduce seed000 --out DIR`; "
                                             "write it here with `python -m dfim_fdi.monitor_design --from DIR`")


# the opt-in speed channel's design lives in dfim_fdi/speed_channel.py (docs/speed_channel.md)


def main(argv: Sequence[str] | None = None) -> int:
    """Write the monitor chosen by an earlier ``fdi-monitor reproduce seed000 --out DIR``
    (``--from DIR``) to the shipped monitor file, with its paths made relative to it.

    The study itself is :func:`dfim_fdi.reproduce.design_monitor` (it sits above this module)."""
    parser = argparse.ArgumentParser(prog="python -m dfim_fdi.monitor_design",
                                     description="Write the DFIM fault monitor chosen by "
                                                 "`fdi-monitor reproduce seed000 --out DIR`.")
    parser.add_argument("--out", default=None, help="monitor file to write (default: config/dfim_monitor.yaml)")
    parser.add_argument("--from", dest="source", required=True, metavar="DIR",
                        help="the DIR of `fdi-monitor reproduce seed000 --out DIR` (its dfim_monitor.yaml)")
    args = parser.parse_args(argv)
    from fdi_monitor.resources import config_path

    target = Path(args.out) if args.out else config_path("dfim_multimodel.yaml").parent / "dfim_monitor.yaml"
    path = export_monitor(Path(args.source) / "dfim_monitor.yaml", target)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
