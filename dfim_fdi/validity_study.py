"""The DFIM monitor outside its identification data: envelope backfill and measurement.

Two commands::

    python -m dfim_fdi.validity_study backfill [--model config/dfim_multimodel.yaml]
    python -m dfim_fdi.validity_study measure [--duration 60] [--seeds 800 801 802]

``backfill`` re-simulates the identification data exactly as :mod:`dfim_fdi.identify` does
(seed 0, 120 s, scenario ``identification``; the simulator is deterministic) and writes the
:class:`~fdi_monitor.envelope.OperatingEnvelope` of the shipped model as its ``envelope``
section (the clusters, radius and normalisation are the model's own).

``measure`` runs the shipped monitor with and without a ``validity`` section on fault-free
and faulty runs in and beyond the identification range and prints, per condition, ERROR
episodes, time outside validity, detection delays and misses (docs/validity.md).  The
operating conditions the identification never saw:

* ``load_x1.5``: PRBS load 0/3 N·m (identification 0/2: +50 % mean load and a level above);
* ``load_1_3``: PRBS load 1/3 N·m (+100 % mean);
* ``speed_300``: speed reference APRBS U[0, 300] rpm (identification U[0, 200]).

Design seeds (margin, hold time) and scoring seeds are disjoint: :data:`DESIGN_SEEDS`,
:data:`SCORING_SEEDS`.
"""
from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from fdi_monitor.envelope import OperatingEnvelope

__all__ = ["DESIGN_SEEDS", "SCORING_SEEDS", "CONDITIONS", "identification_envelope", "backfill",
           "simulate_condition", "episodes", "score_run", "main"]

DESIGN_SEEDS = (700, 701, 702)
SCORING_SEEDS = (800, 801, 802, 803, 804)
CONDITIONS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "load_x1.5": {"load": {"kind": "prbs9", "offset": 0.0, "amplitude": 3.0, "clock": 0.2}},
    "load_1_3": {"load": {"kind": "prbs9", "offset": 1.0, "amplitude": 2.0, "clock": 0.2}},
    "speed_300": {"speed_ref": {"kind": "aprbs", "low": 0.0, "high": 300.0, "hold_min": 0.1, "hold_max": 0.5}},
}
# faults of the measurement: steps at 5 x the shipped monitor's minimal detectable sizes
# (0.48 rpm, 0.22 A, 0.11 A; README), in rpm, A, A
FAULTS = {"speed": 2.4, "i_rd": 1.1, "i_rq": 0.55}
CHANNELS = ("speed", "i_rd", "i_rq")
ROOT = Path(__file__).resolve().parent.parent


def identification_envelope(model, margin: float = 0.1) -> OperatingEnvelope:
    """The envelope of ``model`` (a DecoupledMultiModel identified by :func:`dfim_fdi.identify.identify_dfim`
    with its defaults) from its re-simulated identification data."""
    from dfim_fdi.identify import DfimIdentificationConfig
    from dfim_fdi.plant import DfimSimulator

    cfg = DfimIdentificationConfig()
    run = DfimSimulator(seed=cfg.seed, scenario=cfg.scenario, noise_std=cfg.noise_std).run(cfg.duration)
    skip = cfg.options.skip
    v = model.validity
    names = tuple(model.input_names) + tuple(model.output_names)
    return OperatingEnvelope.from_data(run.u.reshape(-1, 1)[skip:], run.y[skip:], v.centres, v.radius, names,
                                       v.signals, margin=margin, low=v.z_min, high=v.z_max)


def backfill(model_path: str | Path) -> OperatingEnvelope:
    """Write (or replace) the ``envelope`` section at the end of a DFIM model file, leaving
    every other byte as it is."""
    from fdi_monitor.multimodel import DecoupledMultiModel

    path = Path(model_path)
    model = DecoupledMultiModel.load(path)
    env = identification_envelope(model)
    text = path.read_text()
    marker = "\nenvelope:"
    if marker in text:
        text = text[:text.index(marker) + 1]
    section = yaml.safe_dump({"envelope": env.to_dict()}, default_flow_style=None, sort_keys=False, width=100)
    if not text.endswith("\n"):
        text += "\n"
    path.write_text(text + section)
    DecoupledMultiModel.load(path)   # still a valid model file
    return env


# ------------------------------------------------------------------------------------------
# measurement
# ------------------------------------------------------------------------------------------
def simulate_condition(condition: str, seed: int, duration: float, fault: str | None = None,
                       onset: float | None = None) -> dict[str, np.ndarray]:
    """One closed-loop run of ``condition`` (:data:`CONDITIONS`), optionally with a step fault
    of :data:`FAULTS` size on ``fault`` from ``onset`` (s) on."""
    from dfim_fdi.plant import DfimSimulator

    faults = None
    if fault is not None:
        faults = {fault: {"type": "step", "start": float(onset), "amplitude": FAULTS[fault]}}
    sim = DfimSimulator(seed=int(seed), scenario="monitoring", faults=faults, **CONDITIONS[condition])
    run = sim.run(float(duration))
    return {"t": run.t, "u": run.u.reshape(-1, 1), "y": run.y, "load": run.load_torque,
            "omega_ref": run.omega_ref}


def episodes(flag: np.ndarray) -> int:
    """Number of rising edges of a boolean series (an episode starts where it turns on)."""
    f = np.asarray(flag, dtype=bool).astype(np.int8)
    return int(np.count_nonzero(np.diff(np.concatenate([[0], f])) == 1))


def score_run(batch, t: np.ndarray, warmup: float = 1.0, fault: int | None = None,
              onset: float | None = None) -> dict[str, float]:
    """ERROR episodes (any channel) and WARN-validity time outside the fault; with a fault,
    the delay of the first ERROR on its channel after ``onset`` (inf if missed)."""
    after = t >= warmup
    err = (batch.level == 2)
    res = {}
    clean = after if fault is None else after & (t < onset)
    res["error_episodes"] = sum(episodes(err[clean, j]) for j in range(err.shape[1]))
    res["error_s"] = float(err[clean].any(axis=1).sum() * (t[1] - t[0]))
    res["invalid_s"] = 0.0 if batch.valid is None else float((~batch.valid[after]).sum() * (t[1] - t[0]))
    res["implausible_samples"] = 0 if batch.plausible is None else int((~batch.plausible).sum())
    if batch.validity_score is not None:
        # of the raw fault-free detections, the share the envelope scores outside (score > 1)
        raw = batch.detected[clean].any(axis=1)
        res["raw_flags"] = int(raw.sum())
        res["raw_flags_outside"] = int((raw & (batch.validity_score[clean] > 1.0)).sum())
        res["score_median"] = float(np.median(batch.validity_score[clean]))
        res["score_median_at_flags"] = float(np.median(batch.validity_score[clean][raw])) if raw.any() else None
    if fault is not None:
        hit = np.flatnonzero(err[:, fault] & (t >= onset))
        res["delay_s"] = float(t[hit[0]] - onset) if hit.size else float("inf")
        raw = np.flatnonzero(batch.detected[:, fault] & (t >= onset))
        res["raw_delay_s"] = float(t[raw[0]] - onset) if raw.size else float("inf")
        res["cross_errors"] = int(sum(episodes(err[t >= onset, j]) for j in range(err.shape[1]) if j != fault))
    return res


def _monitor(validity: Mapping[str, Any] | None):
    from fdi_monitor.monitor import monitor_from_config

    path = ROOT / "config" / "dfim_monitor.yaml"
    doc = yaml.safe_load(path.read_text())
    doc = copy.deepcopy(doc)
    doc.pop("validity", None)
    if validity is not None:
        doc["validity"] = dict(validity)
    return monitor_from_config(doc, path.parent)


def measure(seeds: Sequence[int], duration: float, variants: Mapping[str, Mapping | None],
            conditions: Sequence[str] = tuple(CONDITIONS), with_faults: bool = True,
            say=print) -> list[dict]:
    """Rows ``{variant, condition, seed, fault, ...score_run}`` (see module docstring)."""
    monitors = {name: _monitor(v) for name, v in variants.items()}
    rows = []
    onset = duration / 2.0
    for cond in conditions:
        for seed in seeds:
            cases = [(None, None)] + ([(c, onset) for c in CHANNELS] if with_faults else [])
            for fault, t_on in cases:
                run = simulate_condition(cond, seed, duration, fault, t_on)
                for name, mon in monitors.items():
                    mon.reset(run["u"][0], run["y"][0])
                    b = mon.run_batch(run["t"], run["u"], run["y"])
                    r = score_run(b, run["t"], fault=None if fault is None else CHANNELS.index(fault), onset=t_on)
                    rows.append({"variant": name, "condition": cond, "seed": seed, "fault": fault, **r})
                    say(rows[-1])
    return rows


def summarise(rows: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Per (variant, condition): total fault-free ERROR episodes per 10 min, invalid time
    fraction, and per fault channel the median delay and the number of misses."""
    out = []
    keys = sorted({(r["variant"], r["condition"]) for r in rows}, key=lambda k: (k[1], k[0]))
    for var, cond in keys:
        rs = [r for r in rows if r["variant"] == var and r["condition"] == cond]
        free = [r for r in rs if r["fault"] is None]
        row = {"variant": var, "condition": cond, "runs": len(free)}
        row["errors_fault_free"] = int(sum(r["error_episodes"] for r in free))
        row["errors_per_10min"] = round(600.0 * row["errors_fault_free"] /
                                        max(1e-9, sum(r.get("_dur", 1.0) for r in free)), 1)
        row["implausible_samples"] = int(sum(r["implausible_samples"] for r in rs))
        if "raw_flags" in free[0]:
            row["raw_flags"] = int(sum(r["raw_flags"] for r in free))
            row["raw_flags_outside"] = int(sum(r["raw_flags_outside"] for r in free))
            row["score_median"] = round(float(np.median([r["score_median"] for r in free])), 3)
            at = [r["score_median_at_flags"] for r in free if r["score_median_at_flags"] is not None]
            row["score_median_at_flags"] = round(float(np.median(at)), 3) if at else None
        row["invalid_fraction"] = round(float(np.mean([r["invalid_s"] for r in free])) /
                                        max(1e-9, float(np.mean([r.get("_dur", 1.0) for r in free]))), 4)
        for c in CHANNELS:
            fr = [r for r in rs if r["fault"] == c]
            if fr:
                d = np.array([r["delay_s"] for r in fr])
                row[f"{c}_delay_med"] = round(float(np.median(d[np.isfinite(d)])), 3) if np.isfinite(d).any() else None
                row[f"{c}_missed"] = int((~np.isfinite(d)).sum())
                row[f"{c}_pre_fault_errors"] = int(sum(r["error_episodes"] for r in fr))
        out.append(row)
    return out


def absurd_value_case(seed: int, validity: Mapping[str, Any], duration: float = 30.0,
                      value: float = 1e200) -> dict[str, dict]:
    """One measurement of ``value`` on the speed sensor at 5 s, then a speed step fault
    (:data:`FAULTS` size) at 15 s: for the monitor without and with ``validity``, whether the
    state stays finite, the level at 10 s, and the delay of the fault's first ERROR."""
    run = simulate_condition("nominal", seed, duration, "speed", 15.0)
    k = int(round(5.0 / (run["t"][1] - run["t"][0])))
    run["y"][k, 0] = value
    out = {}
    for name, v in (("plain", None), ("validity", validity)):
        mon = _monitor(v)
        mon.reset(run["u"][0], run["y"][0])
        with np.errstate(all="ignore"):
            b = mon.run_batch(run["t"], run["u"], run["y"])
        r = score_run(b, run["t"], fault=0, onset=15.0)
        out[name] = {"state_finite_after": bool(np.isfinite(b.x_hat[k:]).all() and np.abs(b.x_hat[k:]).max() < 1e6),
                     "level_at_10s": b.level[2 * k].tolist(), "delay_s": r["delay_s"],
                     "detail": None if b.implausible_detail is None else b.implausible_detail[k]}
    return out


def smoothed_envelope_variants(seed: int = DESIGN_SEEDS[0], taus: Sequence[float] = (0.0, 0.1, 0.3, 1.0),
                               duration: float = 40.0, margins: Sequence[float] = (0.0, 0.3),
                               say=print) -> list[dict]:
    """The envelope built on low-passed ``[u, y]`` (first order, time constant τ, the same
    filter on identification and monitored data): the share of samples outside on the 3 N·m
    phases of a ``load_x1.5`` run and after an i_rd sensor fault (:data:`FAULTS` size, 20 s)
    on an identification-class run.  The study that shows why the shipped envelope is the
    unfiltered one (docs/validity.md)."""
    from scipy.signal import lfilter

    from dfim_fdi.identify import DfimIdentificationConfig
    from dfim_fdi.plant import DfimSimulator
    from fdi_monitor.multimodel import DecoupledMultiModel

    model = DecoupledMultiModel.load(ROOT / "config" / "dfim_multimodel.yaml")
    cfg = DfimIdentificationConfig()
    ident = DfimSimulator(seed=cfg.seed, scenario=cfg.scenario).run(cfg.duration)
    load = simulate_condition("load_x1.5", seed, duration)
    fault = simulate_condition("nominal", seed, duration, "i_rd", 20.0)
    v = model.validity
    names = tuple(model.input_names) + tuple(model.output_names)

    def smooth(u, y, tau):
        X = np.column_stack([u.reshape(len(u), -1), y])
        if tau > 0:
            a = math.exp(-model.sample_time / tau)
            X = lfilter([1 - a], [1, -a], X - X[0], axis=0) + X[0]
        return X[:, :1], X[:, 1:]

    rows = []
    for tau, margin in ((t, m) for t in taus for m in margins):
        ui, yi = smooth(ident.u, ident.y, tau)
        env = OperatingEnvelope.from_data(ui[1000:], yi[1000:], v.centres, v.radius, names, v.signals,
                                          margin=margin, low=v.z_min, high=v.z_max)
        a_load = env.assess_batch(*smooth(load["u"], load["y"], tau))
        a_fault = env.assess_batch(*smooth(fault["u"], fault["y"], tau))
        high = load["load"] > 2.01
        nominal_phase = (load["t"] >= 1.0) & ~high
        row = {"tau_s": tau, "margin": margin, "outside_at_3Nm": round(float((~a_load.inside[high]).mean()), 4),
               "outside_at_0Nm": round(float((~a_load.inside[nominal_phase]).mean()), 4),
               "outside_after_i_rd_fault": round(float((~a_fault.inside[fault["t"] >= 20.5]).mean()), 4),
               "outside_before_it": round(float((~a_fault.inside[(fault["t"] >= 1.0) & (fault["t"] < 20.0)]).mean()), 4)}
        rows.append(row)
        say(row)
    return rows


MARGIN_GRID = (0.1, 0.2, 0.3, 0.4, 0.5)
HOLD_GRID = (0.0, 0.25, 0.5, 1.0, 2.0)


def design(seeds: Sequence[int] = DESIGN_SEEDS, duration: float = 60.0, say=print) -> dict[str, float]:
    """Choose ``margin`` and ``hold_s`` on design runs: the smallest margin of
    :data:`MARGIN_GRID` with no invalid time on fault-free runs of the identification class
    (``nominal``), then the smallest hold of :data:`HOLD_GRID` with the fewest fault-free ERROR
    episodes on the ``speed_300`` runs (the excursion the envelope does see; episodes that a
    longer hold does not remove are not the excursion's)."""
    nominal = [simulate_condition("nominal", s, duration) for s in seeds]
    margin = MARGIN_GRID[-1]
    for mg in MARGIN_GRID:
        mon = _monitor({"envelope": "from_model", "margin": mg, "hold_s": 0.0})
        invalid = 0.0
        for run in nominal:
            mon.reset(run["u"][0], run["y"][0])
            invalid += score_run(mon.run_batch(run["t"], run["u"], run["y"]), run["t"])["invalid_s"]
        say({"margin": mg, "nominal_invalid_s": round(invalid, 3)})
        if invalid == 0.0:
            margin = mg
            break
    excursion = [simulate_condition("speed_300", s, duration) for s in seeds]
    counts = []
    for h in HOLD_GRID:
        mon = _monitor({"envelope": "from_model", "margin": margin, "hold_s": h})
        errors = 0
        for run in excursion:
            mon.reset(run["u"][0], run["y"][0])
            errors += score_run(mon.run_batch(run["t"], run["u"], run["y"]), run["t"])["error_episodes"]
        say({"margin": margin, "hold_s": h, "speed_300_error_episodes": errors})
        counts.append(errors)
    hold = HOLD_GRID[int(np.argmin(counts))]    # the first of the smallest counts
    return {"margin": margin, "hold_s": hold}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.validity_study", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("backfill", help="write the envelope section of the shipped DFIM model")
    b.add_argument("--model", default=str(ROOT / "config" / "dfim_multimodel.yaml"))
    sub.add_parser("smoothed", help="why the envelope is not built on low-passed signals (design seed)")
    a = sub.add_parser("absurd", help="one 1e200 speed measurement, then a speed fault")
    a.add_argument("--seeds", type=int, nargs="+", default=list(SCORING_SEEDS))
    d = sub.add_parser("design", help="choose margin and hold time on the design seeds")
    d.add_argument("--seeds", type=int, nargs="+", default=list(DESIGN_SEEDS))
    d.add_argument("--duration", type=float, default=60.0)
    m = sub.add_parser("measure", help="false alarms and detection cost with/without validity")
    m.add_argument("--seeds", type=int, nargs="+", default=list(SCORING_SEEDS))
    m.add_argument("--duration", type=float, default=60.0)
    m.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    m.add_argument("--margin", type=float, default=None)
    m.add_argument("--hold", type=float, default=None)
    m.add_argument("--no-faults", action="store_true")
    args = ap.parse_args(argv)
    if args.cmd == "backfill":
        env = backfill(args.model)
        print(f"{args.model}: envelope of {env.n_samples} identification samples, {env.centres.shape[0]} clusters")
        return 0
    if args.cmd == "smoothed":
        smoothed_envelope_variants()
        return 0
    if args.cmd == "absurd":
        for seed in args.seeds:
            print(seed, absurd_value_case(seed, {"envelope": "from_model", "margin": 0.3, "hold_s": 1.0}))
        return 0
    if args.cmd == "design":
        print(design(args.seeds, args.duration))
        return 0
    validity: dict[str, Any] = {"envelope": "from_model"}
    if args.margin is not None:
        validity["margin"] = args.margin
    if args.hold is not None:
        validity["hold_s"] = args.hold
    t0 = time.perf_counter()
    rows = measure(args.seeds, args.duration, {"plain": None, "validity": validity}, args.conditions,
                   not args.no_faults, say=lambda r: print(r, file=sys.stderr))
    for r in rows:
        r["_dur"] = args.duration - 1.0
    for row in summarise(rows):
        print(row)
    print(f"# {len(rows)} monitor runs in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
