"""Field robustness of the DFIM monitor: conditions its calibration never saw.

The shipped monitor (``config/dfim_monitor.yaml``) is calibrated on the ``monitoring``
excitation class (Ω_ref ∈ U[0, 200] rpm, PRBS9 load 0/2 N·m, sensor noise σ = 0.5 rpm,
0.05 A, 0.1 A; docs/seed000.md).  This module runs it on a *matrix of conditions* outside
that protocol, on seeds used nowhere else (:data:`SCORING_SEEDS`), and scores each condition:

* fault-free: the calibrated class, load beyond the identification range (mean +50 %, and
  0/3 N·m), speed beyond it (Ω_ref up to 260 rpm), sensor noise ×2;
* persistent steps of 1×, 2× and 5× the minimal detectable fault of each sensor
  (:data:`MDF`), 0.5 s pulses, slow drifts, simultaneous faults on all three sensors, and
  the reproduction's speed sinusoid during a concurrent current fault.

Per condition (:func:`score_run`): sensor-fault ERROR episodes per 10 min outside faults,
WARN time, detection delay, ERROR episodes per fault (on the faulted channel), cross flags
(ERROR episodes on the other channels during a fault), fault-estimate NRMSE of the reported
estimate, and the raw flag's episodes (what the latch merged).

The same scoring, on *design* seeds (:data:`DESIGN_SEEDS`), chooses the decision latch's
defaults (:func:`choose_release_after`); fault-free design records choose the load rule
(:func:`design_load_rule`, :data:`DESIGN_SEEDS`) and its transient part for the speed channel
(:func:`design_load_transient`, :data:`TRANSIENT_DESIGN_SEEDS`); design and scoring seeds never
meet.

Command lines: ``python bench/bench_robustness.py [--quick] [--monitor FILE] [--out DIR]`` (the
matrix); ``python -m dfim_fdi.robustness [--monitor FILE] [--mdf speed]`` (a monitor file on the
reproduction's protocol: held-out false alarms, delays on the fault scenarios of docs/method.md §4.8, minimal detectable faults).
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fdi_monitor import metrics

from . import monitor_design as md

__all__ = ["MDF", "DESIGN_SEEDS", "SCORING_SEEDS", "ONSET", "conditions", "simulate", "monitor_run",
           "score_run", "run_matrix", "summarise", "format_table", "choose_release_after", "choose_estimate_edge",
           "design_load_rule", "design_load_transient", "TRANSIENT_DESIGN_SEEDS",
           "reproduction_figures", "main"]

CHANNELS = md.CHANNELS
# minimal detectable sensor faults of the shipped monitor before this benchmark (rpm, A, A;
# docs/seed000.md): the unit of the fault sizes below
MDF = (0.48, 0.22, 0.11)
DESIGN_SEEDS = (610, 611)          # choosing decision / estimate defaults only
# choosing the load rule's transient part and its onset (with DESIGN_SEEDS; scored on 2130-2139)
TRANSIENT_DESIGN_SEEDS = (610, 611) + tuple(range(2030, 2040))
SCORING_SEEDS = (710, 711)         # this benchmark only
ONSET = 4.0                        # s: fault onset (after the 1 s warm start and settling)
FAULT_END = 14.0                   # s: end of persistent faults
DURATION = 20.0                    # s per condition
SKIP = 1.0                         # s ignored at the start (observer warm start)
GRACE = 2.0                        # s after a fault's end not counted as outside the fault
PULSE_WIDTH = 0.5                  # s
PULSE_PERIOD = 2.0                 # s

_LOAD_PLUS50 = {"kind": "prbs9", "offset": 0.5, "amplitude": 2.0, "clock": 0.2}   # 0.5/2.5 N·m
_LOAD_WIDE = {"kind": "prbs9", "offset": 0.0, "amplitude": 3.0, "clock": 0.2}     # 0/3 N·m
_SPEED_WIDE = {"kind": "aprbs", "low": 0.0, "high": 260.0, "hold_min": 0.1, "hold_max": 0.5}
_NOISE = (0.5, 0.05, 0.1)


def _step(j: int, size: float, start: float = ONSET, end: float = FAULT_END) -> dict:
    return {CHANNELS[j]: {"type": "step", "amplitude": float(size), "start": start, "end": end}}


def conditions(quick: bool = False) -> list[dict]:
    """The condition matrix: dicts ``{name, kind, faults, noise_std, speed_ref, load,
    duration, persistent}`` (``kind``: fault_free, step, pulses, drift, simultaneous,
    sinusoid).  ``quick`` keeps one size per fault shape and shortens the runs."""
    dur = 14.0 if quick else DURATION
    end = 10.0 if quick else FAULT_END
    conds: list[dict] = []

    def add(name, kind, faults=None, noise=_NOISE, speed=None, load=None, persistent=True, duration=dur):
        conds.append({"name": name, "kind": kind, "faults": faults or {}, "noise_std": list(noise),
                      "speed_ref": speed, "load": load, "duration": duration, "persistent": persistent,
                      "fault_end": end})

    ff_dur = 30.0 if quick else 60.0
    add("fault-free", "fault_free", duration=ff_dur)
    add("fault-free noise x2", "fault_free", noise=tuple(2 * v for v in _NOISE), duration=ff_dur)
    add("fault-free speed to 260 rpm", "fault_free", speed=_SPEED_WIDE, duration=ff_dur)
    add("fault-free load +50 %", "fault_free", load=_LOAD_PLUS50, duration=ff_dur)
    if not quick:
        add("fault-free load 0/3 N·m", "fault_free", load=_LOAD_WIDE, duration=ff_dur)
    sizes = (2.0, 5.0) if quick else (1.0, 2.0, 5.0)
    for j, ch in enumerate(CHANNELS):
        for k in sizes:
            add(f"step {ch} {k:g}x", "step", _step(j, k * MDF[j], end=end))
    for j, ch in enumerate(CHANNELS):
        add(f"pulses {ch} 5x", "pulses",
            {ch: {"type": "intermittent", "amplitude": 5.0 * MDF[j], "period": PULSE_PERIOD,
                  "duty": PULSE_WIDTH / PULSE_PERIOD, "start": ONSET, "end": end}}, persistent=False)
    if not quick:
        for j, ch in enumerate(CHANNELS):
            # grows to 5× MDF over the fault window and stays there
            rate = 5.0 * MDF[j] / (end - ONSET)
            add(f"drift {ch} to 5x", "drift",
                {ch: {"type": "drift", "rate": rate, "start": ONSET, "end": end, "reset_at_end": True}})
    add("steps all 5x", "simultaneous",
        {ch: {"type": "step", "amplitude": 5.0 * MDF[j], "start": ONSET, "end": end} for j, ch in enumerate(CHANNELS)})
    add("step i_rq 5x, noise x2", "step", _step(2, 5.0 * MDF[2], end=end), noise=tuple(2 * v for v in _NOISE))
    # the reproduction's speed sinusoid (amplitude and frequency of docs/method.md §4.8) during a current step
    add("speed sinusoid + i_rd step", "sinusoid",
        {"speed": {"type": "sinusoid", "amplitude": md.B10_AMPLITUDES[0], "frequency_hz": md.B10_FREQUENCIES[0],
                   "start": ONSET, "end": end},
         "i_rd": {"type": "step", "amplitude": 5.0 * MDF[1], "start": ONSET, "end": end}})
    return conds


def simulate(job: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """One closed-loop run of a condition (``{seed, duration, faults, noise_std, speed_ref,
    load}``) on the ``monitoring`` class (top-level: a process pool calls it)."""
    from dfim_fdi.plant import DfimSimulator

    sim = DfimSimulator(faults=job.get("faults") or None, seed=int(job["seed"]), scenario=md.SCENARIO,
                        noise_std=job.get("noise_std"), speed_ref=job.get("speed_ref"), load=job.get("load"))
    run = sim.run(float(job["duration"]))
    return {"t": run.t, "u": run.u.reshape(-1, 1), "y": run.y, "faults": run.faults, "seed": int(job["seed"])}


def simulate_many(jobs: Sequence[Mapping[str, Any]], processes: int | None = None) -> list[dict]:
    """:func:`simulate` over ``jobs`` in a process pool (default: at most 2 processes)."""
    import multiprocessing as mp
    import os

    jobs = list(jobs)
    processes = min(2, os.cpu_count() or 1) if processes is None else processes
    if processes <= 1 or len(jobs) <= 1:
        return [simulate(j) for j in jobs]
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    with ctx.Pool(processes) as pool:
        return pool.map(simulate, jobs, chunksize=1)


def monitor_run(monitor, run: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The monitor's batch path on a record, from a warm start: :meth:`FaultMonitor.run_batch`
    (levels after the monitor's validity rules, the reported estimate) and the evaluator's
    decision details (:meth:`ResidualEvaluator.batch`: ``raw``, ``episodes``, ``duty``).
    ``detected`` is the sensor-fault ERROR (level 2) that a node publishes; ``latched`` the
    evaluator's detection before the validity rules."""
    t = run.get("t")
    t = np.arange(len(run["y"]), dtype=float) * monitor.sample_time if t is None else t
    monitor.reset(run["u"][0], run["y"][0])
    mb = monitor.run_batch(t, run["u"], run["y"])
    monitor.reset(run["u"][0], run["y"][0])
    obs = monitor.observer.run_batch(run["u"], run["y"])
    sig = np.asarray(getattr(obs, monitor.source))
    ev = monitor.evaluator.batch(sig, run["u"])
    level = np.asarray(mb.level)
    return {"detected": level == 2, "latched": ev.detected, "raw": ev.raw, "level": level,
            "episodes": ev.episodes, "duty": ev.duty, "estimate": np.asarray(mb.fault_estimate),
            "fault_signal": np.asarray(mb.fault_signal)}


def _rises(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=bool)
    prev = np.zeros_like(x)
    prev[1:] = x[:-1]
    return x & ~prev


def score_run(cond: Mapping[str, Any], run: Mapping[str, np.ndarray], out: Mapping[str, np.ndarray],
              hold_s: float = 0.0, channels: Sequence[str] = CHANNELS, skip: float = SKIP,
              settle: float = md.ESTIMATE_SETTLE) -> dict[str, Any]:
    """Scores of one record (plant-agnostic; see the module docstring).

    ``run`` holds ``t``, ``faults`` (K, p) and ``seed``; ``out`` the :func:`monitor_run`
    arrays.  ``hold_s`` (the latch's release time) is added to the grace after a fault's end;
    the first ``skip`` seconds are ignored; the estimate NRMSE of a persistent fault starts
    ``settle`` seconds after its onset (a pulse train's covers the whole train, off times
    included)."""
    t = run["t"]
    valid = t >= skip
    active = run["faults"] != 0
    faulted = active.any(axis=0)
    # fault windows of each channel, first onset .. last end (pulses: the whole train)
    span = np.zeros_like(active)
    for j in range(active.shape[1]):
        win = metrics.fault_windows(active[:, j], t)
        if win:
            span[:, j] = (t >= win[0][0]) & (t <= win[-1][1])
    grace = GRACE + hold_s
    ends = [metrics.fault_windows(span[:, j], t) for j in range(span.shape[1])]
    around = np.zeros_like(span)   # fault window + grace, per channel
    for j, w in enumerate(ends):
        for a, b in w:
            around[:, j] |= (t >= a) & (t <= b + grace)
    any_around = around.any(axis=1)
    D, R, L = out["detected"], out["raw"], out["level"]
    # an ERROR already on when scoring starts (latched during the warm start) counts as an
    # episode at the first scored sample: a latch that never lets go is not "no episode"
    rises = _rises(D & valid[:, None])
    outside = valid & ~any_around
    minutes_out = float(outside.sum()) * (t[1] - t[0]) / 60.0
    fa_episodes = int(rises[outside].sum())
    res: dict[str, Any] = {
        "name": cond["name"], "kind": cond["kind"], "seed": int(run["seed"]),
        "minutes_outside": minutes_out,
        "error_episodes_outside": fa_episodes,
        "error_episodes_per_10min": (10.0 * fa_episodes / minutes_out) if minutes_out > 0 else None,
        "warn_s_per_10min": (10.0 * float(((L == 1).any(axis=1) & outside).sum()) * (t[1] - t[0]) / minutes_out
                             if minutes_out > 0 else None),
    }
    if not faulted.any():
        return res
    delays, per_fault, raw_per_fault, nrmse, duty = [], [], [], [], []
    for j in np.flatnonzero(faulted):
        (onset, end), = ends[j]
        delays.append(metrics.detection_delay(t, D[:, j], onset, end, grace=0.0))
        m = around[:, j]
        per_fault.append(int(_rises(D[:, j])[m].sum()))
        raw_per_fault.append(int(_rises(R[:, j])[m].sum()))
        k_end = int(np.flatnonzero(m)[-1])
        duty.append(float(out["duty"][k_end, j]))
        if cond["kind"] == "pulses":
            mask = (t >= onset) & (t <= end)          # on and off times of the train
        else:
            mask = active[:, j] & (t >= onset + settle)
        nrmse.append(float(metrics.fault_estimate_nrmse(run["faults"][mask, j], out["estimate"][mask, j])[0]))
    cross_mask = (valid & any_around)[:, None] & ~around
    cross = int((rises & cross_mask).sum())
    res.update({"channels": [channels[j] for j in np.flatnonzero(faulted)], "delay_s": delays,
                "error_episodes_per_fault": per_fault, "raw_episodes_per_fault": raw_per_fault,
                "duty": duty, "cross_flags": cross, "estimate_nrmse": nrmse})
    return res


def run_matrix(monitor_path: str | Path, seeds: Sequence[int] = SCORING_SEEDS, quick: bool = False,
               processes: int | None = None, log=print, conds: Sequence[Mapping] | None = None,
               runs: Sequence[Mapping] | None = None) -> list[dict]:
    """Score the monitor file on every condition and seed; returns one row per (condition,
    seed).  ``runs`` (the simulated records of ``conds`` × ``seeds``, in that order) skips the
    simulation."""
    from fdi_monitor.monitor import load_monitor

    conds = list(conditions(quick) if conds is None else conds)
    jobs = [dict(c, seed=int(s)) for c in conds for s in seeds]
    if runs is None:
        t0 = time.time()
        runs = simulate_many(jobs, processes)
        log(f"  simulated {len(jobs)} runs ({sum(j['duration'] for j in jobs):.0f} s) in {time.time() - t0:.0f} s")
    mon = load_monitor(monitor_path)
    hold = mon.evaluator.decision.release_after_s or 0.0
    return [score_run(job, run, monitor_run(mon, run), hold) for job, run in zip(jobs, runs)]


def _agg(vals: list, how) -> float | None:
    v = [x for x in vals if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return how(v) if v else None


def summarise(rows: Sequence[Mapping[str, Any]]) -> list[dict]:
    """One row per condition over seeds: sums of episodes, max delay, max episodes per fault,
    mean NRMSE, missed detections (delay NaN)."""
    by: dict[str, list] = {}
    for r in rows:
        by.setdefault(r["name"], []).append(r)
    out = []
    for name, rs in by.items():
        minutes = sum(r["minutes_outside"] for r in rs)
        fa = sum(r["error_episodes_outside"] for r in rs)
        warn = [r["warn_s_per_10min"] for r in rs]
        row = {"name": name, "kind": rs[0]["kind"], "seeds": [r["seed"] for r in rs],
               "minutes_outside": minutes,
               "error_episodes_per_10min": 10.0 * fa / minutes if minutes > 0 else None,
               "warn_s_per_10min": _agg(warn, lambda v: float(np.mean(v)))}
        if "delay_s" in rs[0]:
            delays = [d for r in rs for d in r["delay_s"]]
            row.update({
                "channels": rs[0]["channels"],
                "missed": int(sum(1 for d in delays if d is None or math.isnan(d))),
                "delay_max_s": _agg(delays, max),
                "error_episodes_per_fault_max": max(max(r["error_episodes_per_fault"]) for r in rs),
                "raw_episodes_per_fault_max": max(max(r["raw_episodes_per_fault"]) for r in rs),
                "duty_min": min(min(r["duty"]) for r in rs),
                "cross_flags": int(sum(r["cross_flags"] for r in rs)),
                "estimate_nrmse_mean": _agg([v for r in rs for v in r["estimate_nrmse"]], lambda v: float(np.mean(v)))})
        out.append(row)
    return out


def _f(v, nd=2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def format_table(summary: Sequence[Mapping[str, Any]]) -> str:
    """A plain-text table of :func:`summarise`."""
    head = (f"{'condition':32s} {'ERR/10min out':>13s} {'WARN s/10min':>12s} {'delay s':>8s} {'missed':>6s} "
            f"{'ERR/fault':>9s} {'raw/fault':>9s} {'duty':>5s} {'cross':>5s} {'NRMSE':>6s}")
    lines = [head, "-" * len(head)]
    for r in summary:
        lines.append(f"{r['name']:32s} {_f(r['error_episodes_per_10min']):>13s} {_f(r['warn_s_per_10min'], 1):>12s} "
                     f"{_f(r.get('delay_max_s')):>8s} {_f(r.get('missed')):>6s} "
                     f"{_f(r.get('error_episodes_per_fault_max')):>9s} {_f(r.get('raw_episodes_per_fault_max')):>9s} "
                     f"{_f(r.get('duty_min')):>5s} {_f(r.get('cross_flags')):>5s} "
                     f"{_f(r.get('estimate_nrmse_mean'), 3):>6s}")
    return "\n".join(lines)


def choose_release_after(monitor_path: str | Path, runs: Sequence[Mapping], conds: Sequence[Mapping],
                         seeds: Sequence[int], grid: Sequence[float] = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0),
                         hysteresis: float = 0.5, log=print, **score_kwargs) -> dict[str, Any]:
    """The latch's ``release_after_s`` on *design* records: the smallest value of ``grid`` for
    which every persistent fault (steps, drifts, simultaneous) that the monitor detects gives
    exactly one ERROR episode on its channel, with release ratio ``hysteresis``.

    ``runs`` are the records of ``conds`` × ``seeds`` (design seeds only).  Returns
    ``{release_after_s, hysteresis, table}`` where ``table`` lists, per grid value, the
    largest number of episodes per persistent fault and the ERROR episodes outside faults.
    ``score_kwargs`` go to :func:`score_run` (another plant's channels, skip, settle).
    """
    import yaml

    from fdi_monitor.monitor import monitor_from_config

    path = Path(monitor_path)
    doc = yaml.safe_load(path.read_text())
    jobs = [dict(c, seed=int(s)) for c in conds for s in seeds]
    table = []
    chosen = None
    for hold in grid:
        ev = dict(doc["evaluation"], latch=True, release_after_s=float(hold), hysteresis=float(hysteresis))
        mon = monitor_from_config(dict(doc, evaluation=ev), path.parent)
        worst, outside = 0, 0
        for job, run in zip(jobs, runs):
            sc = score_run(job, run, monitor_run(mon, run), hold, **score_kwargs)
            outside += sc["error_episodes_outside"]
            if job["persistent"] and "error_episodes_per_fault" in sc:
                worst = max(worst, max(sc["error_episodes_per_fault"]))
        table.append({"release_after_s": hold, "max_episodes_per_persistent_fault": worst,
                      "error_episodes_outside": outside})
        log(f"  release_after_s = {hold:4.2f}: ≤ {worst} episodes per persistent fault, {outside} outside faults")
        if chosen is None and worst <= 1:
            chosen = hold
    return {"release_after_s": chosen if chosen is not None else float(grid[-1]), "hysteresis": hysteresis,
            "design_seeds": list(seeds), "table": table}


ESTIMATE_GRID = {"lowpass_tau": (0.5, 1.0, 2.0, 5.0), "fast_tau": (0.005, 0.01, 0.02, 0.05),
                 "threshold_mdf": (1.0, 2.0, 3.0, 5.0)}


def choose_estimate_edge(monitor_path: str | Path, runs: Sequence[Mapping], conds: Sequence[Mapping],
                         seeds: Sequence[int], grid: Mapping[str, Sequence[float]] = ESTIMATE_GRID,
                         sizes: Sequence[float] = MDF, settle: float = md.ESTIMATE_SETTLE,
                         log=print) -> dict[str, Any]:
    """Per channel, the reported estimate's edge filter (``estimate: {lowpass_tau, edge:
    {fast_tau, threshold}}``) minimising the mean NRMSE over the *design* records of faults at
    5× the minimal detectable size (steps, pulses, drifts; ``runs`` = ``conds`` × ``seeds``).
    The edge threshold is searched in multiples of the channel's minimal detectable size
    ``sizes``.  Returns the section and a per-channel table of the best NRMSE, with the best
    plain low pass (``ESTIMATE_TAU_GRID`` of the monitor design) for comparison."""
    from fdi_monitor.evaluation import FaultEstimateFilter
    from fdi_monitor.monitor import load_monitor

    mon = load_monitor(monitor_path)
    ts = mon.sample_time
    jobs = [dict(c, seed=int(s)) for c in conds for s in seeds]
    cases: list[list[tuple]] = [[] for _ in CHANNELS]   # per channel: (fault_signal column, fault, mask)
    for job, run in zip(jobs, runs):
        if "5x" not in job["name"] or job["kind"] not in ("step", "pulses", "drift"):
            continue
        out = monitor_run(mon, run)
        t = run["t"]
        for j in np.flatnonzero((run["faults"] != 0).any(axis=0)):
            active = run["faults"][:, j] != 0
            (onset, end), *_ = metrics.fault_windows(active, t)
            end = metrics.fault_windows(active, t)[-1][1]
            mask = ((t >= onset) & (t <= end)) if job["kind"] == "pulses" else (active & (t >= onset + settle))
            cases[j].append((np.ascontiguousarray(out["fault_signal"][:, j:j + 1]), run["faults"][:, j], mask))

    def score(j, make):
        vals = []
        for x, f, m in cases[j]:
            e = make().batch(x)[:, 0]
            vals.append(float(metrics.fault_estimate_nrmse(f[m], e[m])[0]))
        return float(np.mean(vals))

    best = []
    table = []
    for j, ch in enumerate(CHANNELS):
        if not cases[j]:
            raise ValueError(f"choose_estimate_edge: no design fault record for channel {ch}")
        cand = []
        for lp in grid["lowpass_tau"]:
            for ft in grid["fast_tau"]:
                for hm in grid["threshold_mdf"]:
                    h = hm * sizes[j]
                    cand.append((score(j, lambda: FaultEstimateFilter(1, ts, lp, {"fast_tau": ft, "threshold": h})),
                                 lp, ft, h))
        cand.sort()
        plain = min((score(j, lambda: FaultEstimateFilter(1, ts, tau)), tau) for tau in md.ESTIMATE_TAU_GRID)
        best.append(cand[0])
        table.append({"channel": ch, "edge_nrmse": cand[0][0], "lowpass_tau": cand[0][1], "fast_tau": cand[0][2],
                      "threshold": cand[0][3], "plain_nrmse": plain[0], "plain_tau": plain[1],
                      "design_records": len(cases[j])})
        log(f"  {ch}: edge NRMSE {cand[0][0]:.3f} (τ {cand[0][1]}, τ_f {cand[0][2]}, h {cand[0][3]:.3g}); "
            f"best plain {plain[0]:.3f} (τ {plain[1]})")
    section = {"lowpass_tau": [b[1] for b in best],
               "edge": {"fast_tau": [b[2] for b in best], "threshold": [float(b[3]) for b in best]}}
    return {"estimate": section, "table": table, "design_seeds": list(seeds)}


def reproduction_figures(monitor_path: str | Path, mdf_channels: Sequence[int] = (0,), processes: int | None = None,
                         bisection_steps: int = 7, log=print) -> dict[str, Any]:
    """A monitor file on the reproduction's protocol (docs/seed000.md): ERROR episodes on the
    held-out fault-free records (:data:`monitor_design.HELDOUT_SEEDS`, 10 min), §4.8-scenario delays and
    false/cross-flag episodes on the fault seeds (:data:`monitor_design.FAULT_SEEDS`), and the
    minimal detectable §4.8-scenario amplitude of ``mdf_channels`` (bisection in log amplitude, detected
    in every realisation within one period, as ``reproduce.minimal_detectable``)."""
    import yaml

    from fdi_monitor.monitor import load_monitor

    path = Path(monitor_path)
    obs = load_monitor(path).observer
    ev = {k: v for k, v in yaml.safe_load(path.read_text())["evaluation"].items() if k != "source"}
    ts = obs.sample_time

    def detections(run):
        return md.evaluate(ev, md.observe(obs, run)["fault_signal"], run["u"], ts)["detected"]

    out: dict[str, Any] = {"monitor": str(path)}
    held = md.simulate_many([{"seed": s, "duration": md.RUN_DURATION} for s in md.HELDOUT_SEEDS], processes)
    fa = sum(metrics.alarm_episodes(detections(r)[r["t"] >= SKIP]) for r in held)
    out["heldout_error_episodes"] = np.asarray(fa).tolist()
    log(f"  held-out fault-free (seeds {list(md.HELDOUT_SEEDS)}, 10 min): ERROR episodes {out['heldout_error_episodes']}")
    out["b10"] = {}
    for name, on in (("b10_speed", (1, 0, 0)), ("b10_i_rd", (0, 1, 0)), ("b10_i_rq", (0, 0, 1)), ("b10_all", (1, 1, 1))):
        runs = md.simulate_many([{"seed": s, "duration": 40.0, "faults": md.sinusoid_faults(on=tuple(bool(x) for x in on))}
                                 for s in md.FAULT_SEEDS], processes)
        delays, other = [], 0
        for r in runs:
            D = detections(r)
            delays.append([metrics.detection_delay(r["t"], D[:, j], md.ONSET) if on[j] else math.nan for j in range(3)])
            v = r["t"] >= SKIP
            other += int(metrics.false_alarms(r["t"][v], D[v], (r["faults"] != 0)[v], grace=GRACE)["episodes"].sum())
        d = np.array(delays)
        worst = [None if np.isnan(d[:, j]).all() else float(np.nanmax(d[:, j])) for j in range(3)]
        out["b10"][name] = {"delay_max_s": worst, "false_or_cross_episodes": other}
        log(f"  {name}: delay max {[None if w is None else round(w, 3) for w in worst]} s, "
            f"false/cross-flag episodes {other}")
    out["minimal_detectable"] = {}
    for j in mdf_channels:
        lo, hi = math.log(0.01 * md.B10_AMPLITUDES[j]), math.log(2.0 * md.B10_AMPLITUDES[j])
        dur = md.ONSET + 1.0 / md.B10_FREQUENCIES[j]

        def detected_all(amp: float) -> bool:
            amps, on = [0.0] * 3, [False] * 3
            amps[j], on[j] = amp, True
            runs = md.simulate_many([{"seed": s, "duration": dur, "faults": md.sinusoid_faults(amps, on)}
                                     for s in md.FAULT_SEEDS], processes)
            return all(not math.isnan(metrics.detection_delay(r["t"], detections(r)[:, j], md.ONSET)) for r in runs)

        for _ in range(bisection_steps):
            mid = 0.5 * (lo + hi)
            if detected_all(math.exp(mid)):
                hi = mid
            else:
                lo = mid
        out["minimal_detectable"][CHANNELS[j]] = math.exp(hi)
        log(f"  minimal detectable {CHANNELS[j]}: {math.exp(hi):.4g} {md.UNITS[j]}")
    return out


def design_conditions() -> list[dict]:
    """The conditions the design records use: the matrix without the out-of-range and
    noise-×2 conditions (those are scoring-only)."""
    return [c for c in conditions(False)
            if (c["kind"] != "fault_free" or c["name"] == "fault-free") and "noise x2" not in c["name"]]


def design_load_rule(monitor_path: str | Path, seeds: Sequence[int], channel_corr: float = 0.3,
                     consistency_grid: Sequence[float] = (1.0, 1.5, 2.0, 3.0, 4.0),
                     cone_grid: Sequence[float] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3), bound_margin: float = 1.25,
                     consistency_margin: float = 1.5,
                     duration: float = 60.0, tau: float | None = None, log=print) -> dict[str, Any]:
    """The ``validity.disturbance`` section for the unmeasured load (:class:`fdi_monitor.envelope.
    DisturbanceRule`), from fault-free *design* records only.

    Records: per seed in ``seeds``, ``duration`` s of the ``monitoring`` class at its load (PRBS
    0/2 N·m), at +50 % mean load (0.5/2.5 N·m) and at 0/3 N·m (the admissible load range the rule
    must tolerate).  With ``v`` the fault signal low-passed with the evaluation's ``tau``:

    * channels of the rule: those whose ``v`` correlates with the simulated load by at least
      ``channel_corr`` on the nominal records;
    * ``direction``: the principal axis of ``v`` over those channels on the nominal records (the
      load dominates them), signed to grow with the load;
    * ``noise_perp``: the standard deviation of the part of ``v`` orthogonal to it (nominal);
    * ``bound``: ``bound_margin`` × the largest projection at an exceedance on the load records;
    * ``hold_s``, ``level``: the latch's ``release_after_s`` and ``hysteresis``;
    * ``consistency`` and ``cone``: of the pairs of ``consistency_grid`` × ``cone_grid`` for
      which no record raises a sensor-fault ERROR, the one that explains the smallest faults
      on the channel the rule separates best (the smallest ``consistency · noise_perp / c_j``,
      :class:`~fdi_monitor.envelope.DisturbanceRule`); the shipped ``consistency`` is that
      value × ``consistency_margin`` (the design records' edge is no guarantee elsewhere).
      The grid's rules start an ERROR only above the threshold (``onset_level`` 1, as shipped);
      the speed channel's ``transient`` part is :func:`design_load_transient`'s.

    Returns ``{"disturbance": section, "table": [...], "seeds": [...]}``."""
    import yaml
    from scipy.signal import lfilter

    from fdi_monitor.envelope import DisturbanceRule
    from fdi_monitor.monitor import monitor_from_config

    from .plant import DfimSimulator

    path = Path(monitor_path)
    doc = yaml.safe_load(path.read_text())
    validity = {k: v for k, v in (doc.get("validity") or {}).items() if k != "disturbance"}
    base = monitor_from_config(dict(doc, validity=validity or None), path.parent)
    ts = base.sample_time
    tau = float(doc["evaluation"].get("tau", 0.05)) if tau is None else float(tau)
    alpha = ts / (tau + ts)
    # the rule's ERROR hold and exceedance level follow the latch's release time and hysteresis
    hold_s = float(doc["evaluation"].get("release_after_s", 1.5))
    level = float(doc["evaluation"].get("hysteresis", 1.0))
    recs = []
    for seed in seeds:
        for name, load in (("nominal", None), ("load +50 %", _LOAD_PLUS50), ("load 0/3 N·m", _LOAD_WIDE)):
            run = DfimSimulator(seed=int(seed), scenario=md.SCENARIO, noise_std=list(_NOISE), load=load).run(duration)
            base.reset(run.u.reshape(-1, 1)[0], run.y[0])
            mb = base.run_batch(run.t, run.u.reshape(-1, 1), run.y)
            v = lfilter([alpha], [1.0, alpha - 1.0], np.asarray(mb.fault_signal), axis=0)
            recs.append({"name": name, "seed": int(seed), "t": run.t, "load": run.load_torque, "mb": mb, "v": v})
    nominal = [r for r in recs if r["name"] == "nominal"]
    V = np.concatenate([r["v"][r["t"] >= 1.0] for r in nominal])
    TL = np.concatenate([r["load"][r["t"] >= 1.0] for r in nominal])
    corr = np.array([abs(np.corrcoef(V[:, j], TL)[0, 1]) for j in range(V.shape[1])])
    chans = np.flatnonzero(corr >= channel_corr)
    if chans.size == 0:
        raise ValueError(f"design_load_rule: no fault signal correlates with the load (|r| = {corr.round(3).tolist()})")
    w, E = np.linalg.eigh(np.cov(V[:, chans].T).reshape(chans.size, chans.size))
    d = np.zeros(V.shape[1])
    d[chans] = E[:, -1]
    if np.corrcoef(V @ d, TL)[0, 1] < 0:
        d = -d
    perp = V[:, chans] - np.outer(V @ d, d[chans])
    noise_perp = float(np.sqrt(np.mean(np.sum(perp ** 2, axis=1))))
    loaded = [r for r in recs if r["name"] != "nominal"]
    exceed_proj = np.concatenate([(r["v"] @ d)[(np.asarray(r["mb"].evaluation) > np.asarray(r["mb"].threshold))[:, chans].any(axis=1)
                                                & (r["t"] >= 1.0)] for r in loaded])
    bound = bound_margin * float(exceed_proj.max()) if exceed_proj.size else bound_margin * float(np.max(V @ d))
    log(f"  load correlation per channel {corr.round(3).tolist()}: rule on {[CHANNELS[j] for j in chans]}, "
        f"direction {d.round(4).tolist()}, noise_perp {noise_perp:.4f}, bound {bound:.3f}")
    table, chosen = [], None
    for kappa, cone in ((k, c) for k in consistency_grid for c in cone_grid):
        sep = np.sqrt(1.0 - d[chans] ** 2) - cone * np.abs(d[chans])
        limit = float(np.min(np.where(sep > 0, kappa * noise_perp / np.maximum(sep, 1e-12), np.inf)))
        rule = DisturbanceRule(d, ts, tau, noise_perp, float(kappa), bound, cone=float(cone), hold_s=hold_s,
                               level=level)
        errors = {}
        for r in recs:
            rule.reset()
            mb = r["mb"]
            L, _, _ = rule.batch(mb.fault_signal, mb.evaluation, mb.threshold, mb.detected, mb.level)
            E2 = (L == 2) & (r["t"] >= 1.0)[:, None]
            rises = E2 & ~np.vstack([np.zeros((1, E2.shape[1]), bool), E2[:-1]])
            errors[r["name"]] = errors.get(r["name"], 0) + int(rises.sum())
        table.append({"consistency": float(kappa), "cone": float(cone), "error_episodes": errors,
                      "smallest_unexplained_fault": limit})
        log(f"  consistency {kappa:g}, cone {cone:g}: sensor-fault ERROR episodes {errors}; "
            f"faults explained up to {limit:.3f} on the best-separated channel")
        if sum(errors.values()) == 0 and (chosen is None or limit < chosen[2]):
            chosen = (float(kappa), float(cone), limit)
    if chosen is None:
        chosen = (float(consistency_grid[-1]), float(cone_grid[-1]), math.inf)
    section = {"name": "load (unmeasured)", "direction": [round(float(x), 4) for x in d], "tau": tau,
               "noise_perp": round(noise_perp, 4), "consistency": consistency_margin * chosen[0], "cone": chosen[1],
               "bound": round(bound, 2), "hold_s": hold_s, "level": level}
    return {"disturbance": section, "table": table, "seeds": [int(s) for s in seeds]}


def design_load_transient(monitor_path: str | Path, seeds: Sequence[int] = TRANSIENT_DESIGN_SEEDS,
                          step_margin: float = 1.5, bound_margin: float = 1.25, duration: float = 60.0,
                          processes: int | None = None, log=print) -> dict[str, Any]:
    """The ``transient`` part of the load rule (:class:`fdi_monitor.envelope.DisturbanceRule`):
    the channels the load does not move in steady state but does at its steps (the DFIM's speed),
    from fault-free *design* records only.

    Records: per seed in ``seeds``, ``duration`` s of the ``monitoring`` class at its load, at
    +50 % mean load, at 0/3 N·m and with the speed reference to 260 rpm; the monitor file's
    ``validity.disturbance`` section without ``transient`` on the monitor without it.  With ``v`` the fault signal
    low-passed with the rule's ``tau`` and ``step = dᵀ(fault signal) − dᵀv`` (the load's
    projection ahead of its own low pass), at every sample where a channel ``j`` with
    ``d_j = 0`` exceeds ``onset_level`` × its threshold (on these records each is a false
    alarm):

    * ``sign_j``: the sign of ``v_j · step`` if it is the same at all of them (else 0: the
      channel is not gated);
    * ``min_step`` = min ``|step|`` there / ``step_margin``;
    * ``bound`` = ``bound_margin`` × the largest statistic / threshold there;
    * ``hold_s`` = 0: every such exceedance meets the step condition at its own sample.

    Returns ``{"transient": section, "table": [...], "seeds": [...]}``; the table has the
    sensor-fault ERROR episodes per condition with the rule's ``onset_level`` at its ``level``
    (the previous rule), without the transient section, and with it."""
    import yaml
    from scipy.signal import lfilter

    from fdi_monitor.envelope import DisturbanceRule
    from fdi_monitor.monitor import monitor_from_config

    path = Path(monitor_path)
    doc = yaml.safe_load(path.read_text())
    section = dict((doc.get("validity") or {}).get("disturbance") or {})
    if not section:
        raise ValueError(f"design_load_transient: {path} has no `validity.disturbance` section")
    section.pop("transient", None)
    validity = {k: v for k, v in doc["validity"].items() if k != "disturbance"}
    base = monitor_from_config(dict(doc, validity=validity or None), path.parent)   # levels before the rule
    ts = base.sample_time
    rule0 = DisturbanceRule.from_config(section, ts)
    d = rule0.direction
    named = (("nominal", None, None), ("load +50 %", _LOAD_PLUS50, None), ("load 0/3 N·m", _LOAD_WIDE, None),
             ("speed to 260 rpm", None, _SPEED_WIDE))
    jobs = [{"seed": int(s), "duration": duration, "noise_std": list(_NOISE), "load": load, "speed_ref": speed,
             "name": name} for s in seeds for name, load, speed in named]
    runs = simulate_many(jobs, processes)
    recs = []
    for job, run in zip(jobs, runs):
        base.reset(run["u"][0], run["y"][0])
        mb = base.run_batch(run["t"], run["u"], run["y"])
        fs = np.asarray(mb.fault_signal)
        v = lfilter([rule0.alpha], [1.0, rule0.alpha - 1.0], fs, axis=0)
        recs.append({"name": job["name"], "seed": job["seed"], "t": run["t"], "mb": mb, "v": v,
                     "step": fs @ d - v @ d})
    p = d.size
    sign, steps, ratios = np.zeros(p), [], []
    for j in np.flatnonzero(d == 0):
        prod, st, rt = [], [], []
        for r in recs:
            S, T = np.asarray(r["mb"].evaluation)[:, j], np.asarray(r["mb"].threshold)[:, j]
            m = (S > rule0.onset_level * T) & (r["t"] >= 1.0)
            prod += list(r["v"][m, j] * r["step"][m])
            st += list(np.abs(r["step"][m]))
            rt += list(S[m] / T[m])
        if prod and (np.all(np.asarray(prod) > 0) or np.all(np.asarray(prod) < 0)):
            sign[j] = 1.0 if prod[0] > 0 else -1.0
            steps += st
            ratios += rt
        log(f"  channel {CHANNELS[j]}: {len(prod)} false exceedance samples"
            + (f", v·step sign {'+' if prod and prod[0] > 0 else '-'} at "
               f"{np.mean(np.sign(prod) == np.sign(prod[0])):.0%}, |step| >= {min(st):.3f}, "
               f"statistic <= {max(rt):.3f} x threshold" if prod else ""))
    if not np.any(sign):
        return {"transient": None, "table": [], "seeds": [int(s) for s in seeds]}
    transient = {"sign": [float(x) for x in sign], "min_step": round(float(min(steps)) / step_margin, 3),
                 "bound": round(bound_margin * float(max(ratios)), 2), "hold_s": 0.0}
    table = []
    for label, sec in (("previous rule: onset at the release level", dict(section, onset_level=section.get("level", 1.0))),
                       ("shipped without transient", section), ("with transient", dict(section, transient=transient))):
        rule = DisturbanceRule.from_config(sec, ts)
        errors: dict[str, int] = {}
        for r in recs:
            rule.reset()
            mb = r["mb"]
            L, _, _ = rule.batch(mb.fault_signal, mb.evaluation, mb.threshold, mb.detected, mb.level)
            E2 = (L == 2) & (r["t"] >= 1.0)[:, None]
            rises = E2 & ~np.vstack([np.zeros((1, p), bool), E2[:-1]])
            errors[r["name"]] = errors.get(r["name"], 0) + int(rises.sum())
        table.append({"rule": label, "error_episodes": errors})
        log(f"  {label}: sensor-fault ERROR episodes {errors}")
    return {"transient": transient, "table": table, "seeds": [int(s) for s in seeds]}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dfim_fdi.robustness [--monitor FILE] [--mdf speed,i_rd,i_rq] [--design]``:
    the reproduction-protocol figures of a monitor file (:func:`reproduction_figures`); with
    ``--design``, instead, the latch's release time and the edge estimate chosen on the design
    records (:func:`choose_release_after`, :func:`choose_estimate_edge`, seeds
    :data:`DESIGN_SEEDS`)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m dfim_fdi.robustness", description=main.__doc__.split("\n")[0])
    parser.add_argument("--monitor", default=None, help="monitor file (default: config/dfim_monitor.yaml)")
    parser.add_argument("--mdf", default="speed", help="channels whose minimal detectable fault to bisect")
    parser.add_argument("--design", action="store_true", help="choose the latch and estimate defaults on design seeds")
    args = parser.parse_args(argv)
    from fdi_monitor.resources import config_path

    path = Path(args.monitor) if args.monitor else config_path("dfim_monitor.yaml")
    if args.design:
        conds = design_conditions()
        runs = simulate_many([dict(c, seed=int(s)) for c in conds for s in DESIGN_SEEDS])
        res = choose_release_after(path, runs, conds, DESIGN_SEEDS)
        print(f"release_after_s = {res['release_after_s']} (hysteresis {res['hysteresis']})")
        est = choose_estimate_edge(path, runs, conds, DESIGN_SEEDS)
        print(f"edge estimate: {est['estimate']}")
        return 0
    chans = [CHANNELS.index(c) for c in args.mdf.split(",") if c]
    reproduction_figures(path, chans)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
