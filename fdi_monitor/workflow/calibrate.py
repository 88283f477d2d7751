"""Thresholds from fault-free bags for a target false-alarm rate in alarms per hour.

The monitor is the PI multiobserver of a model and its gains, a low pass on the fault signal
``M f̂`` (the statistic ``s_j(k) = |LPF_τ(M f̂)_j|``), fixed thresholds and the diagonal
signature of paper [DFIM] Table 3 (each residual isolates its own sensor).

**Threshold for a rate.**  An alarm is a rising edge of any channel's detection.  The target
rate ``λ`` (alarms/hour) is shared equally among the ``p`` channels (``λ/p`` each; the
union bound keeps the total at or below ``λ``).  Fault-free bags rarely contain enough
hours to *observe* rates of one alarm in many hours, so the tail is extrapolated by extreme
value theory: the statistic's maxima over blocks of ``block_s`` seconds are fitted by a
Gumbel law (``scipy.stats.gumbel_r``) and the threshold is the level a block maximum
exceeds with probability ``(λ/p) · block_s / 3600``, ``h_j = G_j⁻¹(1 − λ block_s / (3600 p))``
-- never below the largest fault-free value seen (zero alarms on the calibration data).

**Cross-validation.**  With several bags, each bag in turn is held out, the thresholds are
calibrated on the others and the alarms of the held-out bag are counted; the achieved rate
is ``A / H`` (alarms over held-out hours) with an exact Poisson 95 % interval
(``χ²`` quantiles, Garwood).  The thresholds written are those calibrated on every bag.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from .identify import WorkflowError
from .records import Record, RecordError, Signal, parse_signal, read_record

__all__ = ["CalibrationOutput", "calibrate_from_bags", "calibrate_records", "thresholds_for_rate",
           "count_alarms", "poisson_interval", "monitor_document", "signals_of_model", "statistics"]


def poisson_interval(count: int, hours: float, level: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval of a Poisson rate from ``count`` events in ``hours``."""
    from scipy.stats import chi2

    a = 1 - level
    lo = 0.0 if count == 0 else chi2.ppf(a / 2, 2 * count) / 2
    hi = chi2.ppf(1 - a / 2, 2 * count + 2) / 2
    return float(lo / hours), float(hi / hours)


def count_alarms(stat: np.ndarray, thresholds: np.ndarray) -> tuple[int, np.ndarray]:
    """Alarms (rising edges of ``any_j stat_j > h_j``) and per-channel rising edges."""
    D = stat > np.asarray(thresholds)[None, :]
    def edges(d):
        d = d.astype(np.int8)
        return int(np.sum(np.diff(np.concatenate([[0], d])) == 1))
    return edges(D.any(axis=1)), np.array([edges(D[:, j]) for j in range(D.shape[1])])


def thresholds_for_rate(stats: Sequence[np.ndarray], sample_time: float, rate_per_hour: float,
                        block_s: float = 10.0) -> tuple[np.ndarray, dict]:
    """Per-channel thresholds for a total rate ``rate_per_hour`` (module docstring)."""
    from scipy.stats import gumbel_r

    if not rate_per_hour > 0:
        raise WorkflowError(f"`far` = {rate_per_hour}: the target false-alarm rate must be > 0 alarms/hour")
    n = int(round(block_s / sample_time))
    p = stats[0].shape[1]
    blocks = []
    for s in stats:
        m = s.shape[0] // n
        if m:
            blocks.append(s[: m * n].reshape(m, n, p).max(axis=1))
    if not blocks or sum(len(b) for b in blocks) < 10:
        hours = sum(s.shape[0] for s in stats) * sample_time / 3600
        raise WorkflowError(f"too little data: {hours * 3600:.0f} s of fault-free data give fewer than 10 blocks "
                            f"of {block_s} s for the tail fit; record longer bags")
    B = np.vstack(blocks)
    q = rate_per_hour * block_s / (3600.0 * p)
    thr = np.empty(p)
    fits = []
    seen = np.max(np.vstack([s.max(axis=0) for s in stats]), axis=0)
    for j in range(p):
        loc, scale = gumbel_r.fit(B[:, j])
        h = float(gumbel_r.isf(min(q, 0.5), loc, scale))
        thr[j] = max(h, float(seen[j]))
        fits.append({"loc": float(loc), "scale": float(scale), "gumbel_threshold": h,
                     "max_seen": float(seen[j])})
    return thr, {"block_s": block_s, "blocks": int(len(B)), "exceedance_per_block": q, "fits": fits}


def signals_of_model(model) -> tuple[list[Signal], list[Signal]]:
    """The ``TOPIC.FIELD`` mapping recorded in a model identified from bags."""
    io = (model.provenance or {}).get("io")
    if not io:
        raise WorkflowError("the model has no signal mapping (provenance `io`); it was not identified from bags: "
                            "give --inputs and --outputs")
    return [parse_signal(d) for d in io["inputs"]], [parse_signal(d) for d in io["outputs"]]


def monitor_document(model_path: str | Path, gains_path: str | Path, channels: Sequence[str], tau: float,
                     thresholds: Sequence[float], base_dir: str | Path, provenance: Mapping | None = None) -> dict:
    """A ``fdi_monitor/monitor`` v1 mapping; model and gains paths relative to ``base_dir``."""
    rel = lambda p: os.path.relpath(Path(p).resolve(), Path(base_dir).resolve())  # noqa: E731
    p = len(channels)
    return {"format": "fdi_monitor/monitor", "format_version": 1, "channels": list(channels),
            "observer": {"kind": "pi_multiobserver", "model": rel(model_path), "gains": rel(gains_path)},
            "evaluation": {"source": "fault_signal", "signal": "lowpass", "tau": float(tau),
                           "thresholds": [float(h) for h in thresholds]},
            "isolation": {"signature": np.eye(p, dtype=int).tolist(), "mode": "strong"},
            "provenance": dict(provenance or {})}


def statistics(monitor, records: Sequence[Record], skip_s: float) -> list[np.ndarray]:
    """The evaluated statistic (K, p) of each record (warm start, first ``skip_s`` dropped)."""
    out = []
    for r in records:
        monitor.reset(r.u[0], r.y[0])
        b = monitor.run_batch(r.t, r.u, r.y)
        out.append(np.asarray(b.evaluation)[int(round(skip_s / r.sample_time)):])
    return out


@dataclass
class CalibrationOutput:
    document: dict
    report: dict
    thresholds: np.ndarray


def calibrate_records(monitor, records: Sequence[Record], rate_per_hour: float, *, skip_s: float = 1.0,
                      block_s: float = 10.0) -> tuple[np.ndarray, dict]:
    """Thresholds on all records and the leave-one-record-out check."""
    ts = records[0].sample_time
    stats = statistics(monitor, records, skip_s)
    thr, fit = thresholds_for_rate(stats, ts, rate_per_hour, block_s)
    cv = []
    if len(records) >= 2:
        for i, r in enumerate(records):
            rest = [s for k, s in enumerate(stats) if k != i]
            thr_i, _ = thresholds_for_rate(rest, ts, rate_per_hour, block_s)
            total, per_ch = count_alarms(stats[i], thr_i)
            cv.append({"bag": r.bag, "hours": stats[i].shape[0] * ts / 3600, "alarms": total,
                       "alarms_per_channel": per_ch.tolist(), "thresholds": thr_i.tolist()})
        A = sum(c["alarms"] for c in cv)
        H = sum(c["hours"] for c in cv)
        lo, hi = poisson_interval(A, H)
        achieved = {"alarms": A, "hours": H, "rate_per_hour": A / H, "ci95_per_hour": [lo, hi],
                    "target_in_ci95": bool(lo <= rate_per_hour <= hi) or (A == 0 and rate_per_hour <= hi)}
    else:
        achieved = {"note": "one bag: no held-out bag to check the rate on; record at least two"}
    info = {"target_rate_per_hour": rate_per_hour, "thresholds": thr.tolist(), "tail_fit": fit,
            "calibration_hours": float(sum(s.shape[0] for s in stats) * ts / 3600),
            "cross_validation": {"folds": cv, "achieved": achieved}, "skip_s": skip_s}
    return thr, info


def calibrate_from_bags(model_path: str | Path, gains_path: str | Path, bags: Sequence[str | Path],
                        rate_per_hour: float, out_path: str | Path, *, tau: float = 0.1, skip_s: float = 1.0,
                        block_s: float = 10.0, inputs: Sequence[Signal] | None = None,
                        outputs: Sequence[Signal] | None = None,
                        progress: Callable[[str], None] | None = None) -> CalibrationOutput:
    """Build the monitor of a model and gains, calibrate its thresholds on fault-free bags
    for ``rate_per_hour`` and return the monitor document (to be written at ``out_path``)
    and the report.

    Raises
    ------
    WorkflowError
        Missing mapping, unreadable bags, too little data, or a target rate <= 0.
    """
    from fdi_monitor.monitor import monitor_from_config
    from fdi_monitor.multimodel import DecoupledMultiModel

    say = progress or (lambda s: None)
    if not bags:
        raise WorkflowError("no fault-free bags given")
    model = DecoupledMultiModel.load(model_path)
    if inputs is None or outputs is None:
        inputs, outputs = signals_of_model(model)
    channels = [s.name or s.label for s in outputs]
    try:
        records = []
        for b in bags:
            say(f"reading {b}")
            records.append(read_record(b, inputs, outputs))
    except RecordError as exc:
        raise WorkflowError(str(exc)) from None
    for r in records:
        if abs(r.sample_time - model.sample_time) > 1e-6 * model.sample_time:
            raise WorkflowError(f"bag {r.bag}: sample time {r.sample_time:g} s, the model's is {model.sample_time:g} s")
    base = Path(out_path).parent
    doc = monitor_document(model_path, gains_path, channels, tau, [1e300] * len(channels), base)
    monitor = monitor_from_config(doc, base)
    say("calibrating")
    thr, info = calibrate_records(monitor, records, rate_per_hour, skip_s=skip_s, block_s=block_s)
    io = {"inputs": [s.to_dict() for s in inputs], "outputs": [s.to_dict() for s in outputs]}
    doc = monitor_document(model_path, gains_path, channels, tau, thr, base,
                           {"io": io, "calibration": {"bags": [str(b) for b in bags], "target_rate_per_hour":
                                                      rate_per_hour, "tau": tau, "method": "gumbel block maxima",
                                                      "achieved": info["cross_validation"]["achieved"]}})
    report = {"monitor": str(out_path), "model": str(model_path), "gains": str(gains_path), "channels": channels,
              "tau": tau, **info}
    return CalibrationOutput(doc, report, thr)
