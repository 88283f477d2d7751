"""Field robustness of the satellite monitor: conditions its calibration never saw.

The shipped monitor (``config/satellite_monitor.yaml``: PMID q = 1 fault estimate, 1 s low
pass, thresholds from fault-free 10-min runs with gyro noise 1e-4 rad/s; docs/seed001.md) is
run on a matrix of conditions on seeds used nowhere else (:data:`SCORING_SEEDS`):

* fault-free with the calibrated gyro noise, and with ×5 that noise;
* actuator steps of 1×, 2× and 5× the minimal detectable size :func:`mdf` (per axis: the step
  whose steady fault estimate equals the threshold, since the PMID estimate of a constant
  actuator fault has unit DC gain), sine faults, pulses, a step under ×5 gyro noise, faults on
  all three axes at once;
* a *lost actuator*: from ``ONSET`` on, one axis's actuator delivers no torque while the
  monitor keeps seeing the command ``u = −K_c y``; the true actuator fault is then ``−u_j``.

Scoring is :func:`dfim_fdi.robustness.score_run` (plant-agnostic).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from dfim_fdi.robustness import monitor_run, score_run
from satellite_fdi.model import CHANNELS
from satellite_fdi.params import SatelliteParameters
from satellite_fdi.plant import SatellitePlant

__all__ = ["DESIGN_SEEDS", "SCORING_SEEDS", "NOISE", "mdf", "conditions", "simulate", "run_matrix", "main"]

NOISE = 1e-4              # rad/s: the calibrated gyro noise
DESIGN_SEEDS = (620, 621)  # choosing decision defaults only
SCORING_SEEDS = (720, 721)
ONSET = 10.0              # s (after the observer's start transient)
FAULT_END = 30.0
DURATION = 40.0
SKIP = 5.0                # s ignored at the start (warm start from one noisy sample)
SETTLE = 3.0              # s after onset excluded from the estimate NRMSE (1 s low pass, observer)


def mdf(monitor_path: str | Path) -> np.ndarray:
    """Minimal detectable constant actuator fault per axis (N·m): the monitor's thresholds."""
    from fdi_monitor.monitor import load_monitor

    thr = load_monitor(monitor_path).evaluator.threshold
    return np.asarray(thr.base if hasattr(thr, "base") else thr.values, dtype=float).copy()


def conditions(sizes: Sequence[float], quick: bool = False) -> list[dict]:
    """The condition matrix for minimal detectable sizes ``sizes`` (N·m per axis)."""
    dur = 25.0 if quick else DURATION
    end = 20.0 if quick else FAULT_END
    conds: list[dict] = []

    def add(name, kind, faults=None, noise=NOISE, lost=None, persistent=True):
        conds.append({"name": name, "kind": kind, "faults": faults or {}, "noise": noise, "lost": lost,
                      "duration": dur, "persistent": persistent, "fault_end": end})

    add("fault-free", "fault_free")
    add("fault-free gyro noise x5", "fault_free", noise=5 * NOISE)
    mult = (2.0, 5.0) if quick else (1.0, 2.0, 5.0)
    for j, ch in enumerate(CHANNELS):
        for k in mult:
            add(f"step {ch} {k:g}x", "step",
                {ch: {"type": "step", "amplitude": k * sizes[j], "start": ONSET, "end": end}})
    for j, ch in enumerate(CHANNELS):
        add(f"sine {ch} 5x 0.1 Hz", "sinusoid",
            {ch: {"type": "sinusoid", "amplitude": 5 * sizes[j], "frequency_hz": 0.1, "start": ONSET, "end": end}},
            persistent=False)
    if not quick:
        for j, ch in enumerate(CHANNELS):
            add(f"pulses {ch} 5x (2 s of 6 s)", "pulses",
                {ch: {"type": "intermittent", "amplitude": 5 * sizes[j], "period": 6.0, "duty": 1 / 3,
                      "start": ONSET, "end": end}}, persistent=False)
    add("step y 5x, gyro noise x5", "step",
        {"y": {"type": "step", "amplitude": 5 * sizes[1], "start": ONSET, "end": end}}, noise=5 * NOISE)
    add("steps all 5x", "simultaneous",
        {ch: {"type": "step", "amplitude": 5 * sizes[j], "start": ONSET, "end": end} for j, ch in enumerate(CHANNELS)})
    for ch in (("x",) if quick else CHANNELS):
        add(f"lost actuator {ch}", "lost", lost=ch)
    return conds


def simulate(job: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """One record of a condition ``{seed, duration, faults, noise, lost}``: ``t, u, y, faults``.

    A lost actuator is simulated by removing its row of the rate-damping gain from ``ONSET``
    on; ``u`` is the command the controller computed (what the monitor sees) and the true
    actuator fault is the applied minus the commanded torque."""
    from fdi_monitor.faults import scenario_from_spec

    params = SatelliteParameters(gyro_noise_std=float(job["noise"]), seed=int(job["seed"]))
    faults = scenario_from_spec(job["faults"], CHANNELS) if job.get("faults") else None
    plant = SatellitePlant(params, faults)
    dur = float(job["duration"])
    if not job.get("lost"):
        r = plant.run(dur)
        return {"t": r.t, "u": r.u, "y": r.y, "faults": r.fault, "seed": int(job["seed"])}
    j = CHANNELS.index(job["lost"])
    first = plant.run(ONSET)
    kc = float(params.controller_gain) * params.inertia()
    # the plant's applied gain: this axis's actuator produces nothing from now on (private
    # attribute of our own simulator; the public API has no actuator-loss switch)
    plant._Kc[j, :] = 0.0
    second = plant.run(dur - ONSET)
    t = np.concatenate([first.t, second.t])
    y = np.concatenate([first.y, second.y])
    applied = np.concatenate([first.u, second.u])
    commanded = -(y @ kc.T)
    fault = np.zeros_like(y)
    late = t >= ONSET
    fault[late, j] = applied[late, j] - commanded[late, j]
    return {"t": t, "u": commanded, "y": y, "faults": fault, "seed": int(job["seed"])}


def run_matrix(monitor_path: str | Path, seeds: Sequence[int] = SCORING_SEEDS, quick: bool = False,
               log=print, conds: Sequence[Mapping] | None = None) -> list[dict]:
    """Score the satellite monitor file on every condition and seed (one row each)."""
    from fdi_monitor.monitor import load_monitor

    sizes = mdf(monitor_path)
    conds = list(conditions(sizes, quick) if conds is None else conds)
    jobs = [dict(c, seed=int(s)) for c in conds for s in seeds]
    t0 = time.time()
    runs = [simulate(j) for j in jobs]
    log(f"  simulated {len(jobs)} satellite runs ({sum(j['duration'] for j in jobs):.0f} s) in "
        f"{time.time() - t0:.0f} s; minimal detectable steps {np.round(sizes, 4).tolist()} N·m")
    mon = load_monitor(monitor_path)
    hold = mon.evaluator.decision.release_after_s or 0.0
    return [score_run(job, run, monitor_run(mon, run), hold, channels=CHANNELS, skip=SKIP, settle=SETTLE)
            for job, run in zip(jobs, runs)]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m satellite_fdi.robustness --design [--monitor FILE]``: the latch's release time
    chosen on the design records (:data:`DESIGN_SEEDS`) with
    :func:`dfim_fdi.robustness.choose_release_after`."""
    import argparse

    from dfim_fdi.robustness import choose_release_after

    parser = argparse.ArgumentParser(prog="python -m satellite_fdi.robustness", description=main.__doc__.split("\n")[0])
    parser.add_argument("--monitor", default=None, help="monitor file (default: config/satellite_monitor.yaml)")
    parser.add_argument("--design", action="store_true", help="choose the latch's release time on design seeds")
    args = parser.parse_args(argv)
    from fdi_monitor.resources import config_path

    path = Path(args.monitor) if args.monitor else config_path("satellite_monitor.yaml")
    if not args.design:
        parser.error("nothing to do: the scoring matrix is bench/bench_robustness.py; use --design")
    conds = conditions(mdf(path))
    runs = [simulate(dict(c, seed=int(s))) for c in conds for s in DESIGN_SEEDS]
    res = choose_release_after(path, runs, conds, DESIGN_SEEDS, channels=CHANNELS, skip=SKIP, settle=SETTLE)
    print(f"release_after_s = {res['release_after_s']} (hysteresis {res['hysteresis']})")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
