"""Thresholds from fault-free bags for a target false-alarm rate in alarms per hour.

The monitor is the PI multiobserver of a model and its gains, a low pass on the fault signal
``M f̂`` (the statistic ``s_j(k) = |LPF_τ(M f̂)_j|``), thresholds and the diagonal
signature of paper [DFIM] Table 3 (each residual isolates its own sensor).  Two kinds of
threshold:

* ``fixed``: ``h_j`` constant;
* ``activity``: ``h_j(k) = c_j (b_j + g_j a_j(k))`` (:class:`fdi_monitor.evaluation.thresholds.
  ActivityThreshold`), ``a_j`` the input-activity envelope -- the largest rate of change of the
  smoothed inputs, peak-held with exponential decay ``τ_d,j`` -- so that the threshold rises
  while the input moves (the model-mismatch transients of every input step reach ``M f̂``) and
  falls back to the noise floor in steady state (docs/method.md §4.10).  The *shape*
  ``b_j + g_j a_j`` is the tightest affine envelope above the fault-free statistic
  (:func:`~fdi_monitor.evaluation.thresholds.calibrate_activity`, a linear programme, ``b_j`` at
  least the median of ``s_j``), with the decay ``τ_d,j`` chosen per channel from a grid as the one
  giving the lowest mean envelope; the *scale* ``c_j`` is the rate threshold below applied to
  the normalised statistic ``z_j = s_j / (b_j + g_j a_j)`` (an alarm ``s_j > h_j`` is ``z_j > c_j``).

**Threshold for a rate.**  An alarm is a rising edge of any channel's detection.  The target
rate ``λ`` (alarms/hour) is shared equally among the ``p`` channels (``λ/p`` each; the
union bound keeps the total at or below ``λ``).  Fault-free bags rarely contain enough
hours to *observe* rates of one alarm in many hours, so the tail is extrapolated by extreme
value theory: the statistic's maxima over blocks of ``block_s`` seconds are fitted by a
Gumbel law (``scipy.stats.gumbel_r``) and the threshold is the level a block maximum
exceeds with probability ``(λ/p) · block_s / 3600``, ``h_j = G_j⁻¹(1 − λ block_s / (3600 p))``
-- never below the largest fault-free value seen (zero alarms on the calibration data).

**Cross-validation.**  With several bags, each bag in turn is held out, the thresholds are
calibrated on the others (for ``activity`` the envelope, its decays and its scale) and the
alarms of the held-out bag are counted; the achieved rate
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

__all__ = ["CalibrationOutput", "ActivitySettings", "THRESHOLD_KINDS", "calibrate_from_bags", "calibrate_records",
           "calibrate_monitor", "thresholds_for_rate", "activity_thresholds_for_rate", "activity_envelopes",
           "count_alarms", "poisson_interval", "monitor_document", "signals_of_model", "statistics",
           "SortedActivity"]

THRESHOLD_KINDS = ("fixed", "activity")
# envelope decays tried per channel (s): geometric, from a few low-pass constants to seconds, so
# that short and long model-mismatch transients both find a decay that follows them
DECAY_GRID_S = (0.05, 0.1, 0.2, 0.4, 0.8, 1.6)
# the envelope's linear programme keeps the largest statistic in each of this many activity
# bins: a coarser envelope than every sample would give, but never a looser guarantee, since
# the rate scale c_j is at least the largest normalised value seen; it bounds the cost per fit
# (an hour at 1 kHz is 3.6 million samples per channel)
ENVELOPE_POINTS = 2000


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


@dataclass(frozen=True)
class ActivitySettings:
    """How the activity envelope ``a_j(k)`` of an ``activity`` threshold is formed.

    Parameters
    ----------
    inputs : sequence of int or None
        Input components (indices into ``u``) whose rate of change is the activity; the
        envelope takes the largest of them, in their own units per second.  None: all.
    smooth_tau : float or None
        First-order smoother (s) on the inputs before differencing, against input jitter;
        None: five sample periods.
    decay_grid : sequence of float
        Envelope decays ``τ_d`` (s) tried per channel (:data:`DECAY_GRID_S`).
    floor_quantile : float
        The envelope's base is at least this quantile of the fault-free statistic (a noise
        floor for a record without activity).
    """

    inputs: tuple[int, ...] | None = None
    smooth_tau: float | None = None
    decay_grid: tuple[float, ...] = DECAY_GRID_S
    floor_quantile: float = 0.5

    def checked(self, n_inputs: int, sample_time: float) -> "ActivitySettings":
        """These settings with ``smooth_tau`` resolved; raises WorkflowError on a bad value."""
        inputs = tuple(range(n_inputs)) if self.inputs is None else tuple(int(i) for i in self.inputs)
        if not inputs or any(i < 0 or i >= n_inputs for i in inputs):
            raise WorkflowError(f"`activity inputs` = {list(inputs)}: expected indices of the model's "
                                f"{n_inputs} input(s)")
        smooth = 5.0 * sample_time if self.smooth_tau is None else float(self.smooth_tau)
        if not (smooth >= 0 and np.isfinite(smooth)):
            raise WorkflowError(f"`activity smooth` = {self.smooth_tau}: expected a non-negative number of seconds")
        grid = tuple(float(d) for d in self.decay_grid)
        if not grid or any(not (d > 0 and np.isfinite(d)) for d in grid):
            raise WorkflowError(f"`decay grid` = {list(self.decay_grid)}: expected positive seconds")
        if not 0 <= self.floor_quantile < 1:
            raise WorkflowError(f"`floor_quantile` = {self.floor_quantile}: expected a quantile in [0, 1)")
        return ActivitySettings(inputs, smooth, grid, float(self.floor_quantile))


def activity_envelopes(records: Sequence[Record], settings: ActivitySettings, n_channels: int,
                       skip_s: float) -> dict[float, list[np.ndarray]]:
    """Per decay of ``settings.decay_grid``, the activity envelope (K, p) of each record, first
    ``skip_s`` dropped: the values the monitor's :class:`ActivityThreshold` computes from a reset."""
    from fdi_monitor.evaluation.thresholds import ActivityThreshold

    out: dict[float, list[np.ndarray]] = {}
    for d in settings.decay_grid:
        envs = []
        for r in records:
            thr = ActivityThreshold(np.ones(n_channels), np.zeros(n_channels), r.sample_time, inputs=settings.inputs,
                                    smooth_tau=settings.smooth_tau, decay_tau=d)
            envs.append(thr.activity(r.u)[int(round(skip_s / r.sample_time)):])
        out[d] = envs
    return out


class SortedActivity:
    """Every record's statistic and activity envelope, per decay and channel, sorted once by
    activity over all records, so that any subset of the records (a cross-validation fold) is
    had in sorted order by a mask instead of a new sort.

    :func:`fdi_monitor.evaluation.thresholds.calibrate_activity` sorts its samples by activity
    to bin them; given them already in that order (one channel per call) it computes the same
    envelope -- the bins, their maxima, the mean activity and the floor quantile do not depend
    on the order the samples come in -- and its sort costs a fraction of a sort of unordered
    data.  Samples of equal activity keep their record order (a stable sort).
    """

    def __init__(self, stats: Sequence[np.ndarray], envs: Mapping[float, Sequence[np.ndarray]]):
        self.record = np.concatenate([np.full(len(s), i, dtype=np.int32) for i, s in enumerate(stats)])
        S = np.concatenate(list(stats), axis=0)
        self.p = S.shape[1]
        self._cols: dict[tuple[float, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for d, a in envs.items():
            A = np.concatenate(list(a), axis=0)
            for j in range(self.p):
                order = np.argsort(A[:, j], kind="stable")
                self._cols[(float(d), j)] = (self.record[order], S[order, j], A[order, j])

    def columns(self, decay: float, channel: int, records: Sequence[int] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """``(s, a)`` of ``channel`` at ``decay`` over ``records`` (all: None), sorted by ``a``."""
        rec, s, a = self._cols[(float(decay), channel)]
        if records is None:
            return s, a
        chosen = np.zeros(int(self.record.max()) + 1, dtype=bool)
        chosen[list(records)] = True
        mask = chosen[rec]
        return s[mask], a[mask]


def _activity_envelope_shape(stats: Sequence[np.ndarray], envs: Mapping[float, Sequence[np.ndarray]],
                             floor_quantile: float, presorted: tuple[SortedActivity, Sequence[int]] | None = None
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Per channel the decay and the LP envelope ``b + g·a`` with the lowest mean over the records
    (``presorted``: the same records' columns from a :class:`SortedActivity` and their indices in it)."""
    from fdi_monitor.evaluation.thresholds import calibrate_activity

    p = stats[0].shape[1]
    best = np.full(p, np.inf)
    base, gain, decay = np.zeros(p), np.zeros(p), np.zeros(p)
    objective = {}
    for d, a in envs.items():
        if presorted is None:
            b, g = calibrate_activity(stats, list(a), factor=1.0, floor_quantile=floor_quantile,
                                      max_points=ENVELOPE_POINTS)
        else:
            table, idx = presorted
            b, g = np.zeros(p), np.zeros(p)
            for j in range(p):
                s_j, a_j = table.columns(d, j, idx)
                bj, gj = calibrate_activity(s_j[:, None], a_j[:, None], factor=1.0, floor_quantile=floor_quantile,
                                            max_points=ENVELOPE_POINTS)
                b[j], g[j] = bj[0], gj[0]
        mean_env = b + g * np.concatenate(list(a)).mean(axis=0)
        objective[str(d)] = mean_env.tolist()
        better = mean_env < best
        best[better], base[better], gain[better], decay[better] = mean_env[better], b[better], g[better], d
    return base, gain, decay, objective


def _select(envs: Mapping[float, Sequence[np.ndarray]], decay: np.ndarray, index: int) -> np.ndarray:
    """Record ``index``'s envelope with column ``j`` taken at decay ``decay[j]``."""
    return np.column_stack([envs[float(d)][index][:, j] for j, d in enumerate(decay)])


def activity_thresholds_for_rate(stats: Sequence[np.ndarray], envs: Mapping[float, Sequence[np.ndarray]],
                                 sample_time: float, rate_per_hour: float, block_s: float = 10.0,
                                 floor_quantile: float = 0.5,
                                 presorted: tuple[SortedActivity, Sequence[int]] | None = None,
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Activity-adaptive thresholds ``h_j(k) = c_j (b_j + g_j a_j(k))`` for a total rate.

    Parameters
    ----------
    stats : list of (K_i, p) arrays
        Fault-free statistics of the records.
    envs : mapping decay (s) -> list of (K_i, p) arrays
        The records' activity envelopes for each decay tried (:func:`activity_envelopes`).
    sample_time, rate_per_hour, block_s
        As :func:`thresholds_for_rate`.
    floor_quantile : float
        Lower bound of ``b_j`` as a quantile of ``s_j``.
    presorted : (SortedActivity, indices), optional
        The same records' samples already sorted by activity (a table of more records and the
        indices of these in it): the same envelope, without sorting them again.

    Returns
    -------
    base, gain, decay : ndarray (p,)
        ``c_j b_j``, ``c_j g_j`` and the chosen ``τ_d,j`` (s).
    info : dict
        Envelope objective per decay, the scale ``c_j`` and its tail fit.

    Notes
    -----
    The shape is the tightest envelope of the statistic (module docstring); the scale is
    :func:`thresholds_for_rate` on ``z_j = s_j / (b_j + g_j a_j)``, so the rate target, the
    Gumbel extrapolation and the never-below-the-largest-value rule are those of fixed thresholds.
    """
    base, gain, decay, objective = _activity_envelope_shape(stats, envs, floor_quantile, presorted)
    z = [s / (base[None, :] + gain[None, :] * _select(envs, decay, i)) for i, s in enumerate(stats)]
    scale, fit = thresholds_for_rate(z, sample_time, rate_per_hour, block_s)
    info = {"decay_tau": decay.tolist(), "envelope_base": base.tolist(), "envelope_gain": gain.tolist(),
            "mean_envelope_per_decay": objective, "scale": scale.tolist(), "tail_fit_of_normalised": fit}
    return scale * base, scale * gain, decay, info


def signals_of_model(model) -> tuple[list[Signal], list[Signal]]:
    """The ``TOPIC.FIELD`` mapping recorded in a model identified from bags."""
    io = (model.provenance or {}).get("io")
    if not io:
        raise WorkflowError("the model has no signal mapping (provenance `io`); it was not identified from bags: "
                            "give --inputs and --outputs")
    return [parse_signal(d) for d in io["inputs"]], [parse_signal(d) for d in io["outputs"]]


def monitor_document(model_path: str | Path, gains_path: str | Path, channels: Sequence[str], tau: float,
                     thresholds: Sequence[float], base_dir: str | Path, provenance: Mapping | None = None,
                     adaptive: Mapping | None = None) -> dict:
    """A ``fdi_monitor/monitor`` v1 mapping; model and gains paths relative to ``base_dir``.

    ``adaptive`` (optional): ``{gain, inputs, smooth_tau, decay_tau}`` of an activity-adaptive
    threshold, ``thresholds`` then being its base (the form ``load_monitor`` reads)."""
    rel = lambda p: os.path.relpath(Path(p).resolve(), Path(base_dir).resolve())  # noqa: E731
    p = len(channels)
    evaluation = {"source": "fault_signal", "signal": "lowpass", "tau": float(tau),
                  "thresholds": [float(h) for h in thresholds]}
    if adaptive:
        evaluation["adaptive"] = {"inputs": [int(i) for i in adaptive["inputs"]],
                                  "smooth_tau": float(adaptive["smooth_tau"]),
                                  "decay_tau": [float(d) for d in adaptive["decay_tau"]],
                                  "gain": [float(g) for g in adaptive["gain"]]}
    return {"format": "fdi_monitor/monitor", "format_version": 1, "channels": list(channels),
            "observer": {"kind": "pi_multiobserver", "model": rel(model_path), "gains": rel(gains_path)},
            "evaluation": evaluation,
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
    """The monitor document to write, the report, the thresholds (the base of an activity
    threshold) and, for ``activity``, the ``adaptive`` section (else None)."""

    document: dict
    report: dict
    thresholds: np.ndarray
    adaptive: dict | None = None


def _fold_alarms(stat: np.ndarray, level: np.ndarray) -> tuple[int, np.ndarray]:
    """Alarms of ``stat`` (K, p) against a threshold (p,) or (K, p) (rising edges, as count_alarms)."""
    level = np.asarray(level, dtype=float)
    if level.ndim == 1:
        return count_alarms(stat, level)
    return count_alarms(stat / level, np.ones(stat.shape[1]))


def calibrate_records(monitor, records: Sequence[Record], rate_per_hour: float, *, skip_s: float = 1.0,
                      block_s: float = 10.0, threshold: str = "fixed",
                      activity: ActivitySettings | None = None) -> tuple[np.ndarray, dict]:
    """Thresholds on all records and the leave-one-record-out check.

    Parameters
    ----------
    monitor : FaultMonitor
        The monitor whose statistic is calibrated (its own thresholds are not used).
    records : sequence of Record
        Fault-free records.
    rate_per_hour : float
        Target false-alarm rate, alarms per hour.
    skip_s, block_s : float
        Warm-up dropped at the start of each record; block length of the tail fit (s).
    threshold : {"fixed", "activity"}
        Kind of threshold (module docstring).
    activity : ActivitySettings, optional
        Envelope settings of ``activity`` (default: :class:`ActivitySettings`, every input),
        already :meth:`ActivitySettings.checked`.

    Returns
    -------
    thresholds : ndarray (p,)
        Fixed thresholds, or the base ``c_j b_j`` of the activity thresholds.
    info : dict
        Tail fit, cross-validation folds and the achieved rate; for ``activity`` also
        ``adaptive`` (``gain``, ``inputs``, ``smooth_tau``, ``decay_tau``: the monitor file's section).

    Raises
    ------
    WorkflowError
        Unknown ``threshold`` kind, too little data or a target rate <= 0.
    """
    if threshold not in THRESHOLD_KINDS:
        raise WorkflowError(f"`threshold` = {threshold!r}: expected one of {', '.join(THRESHOLD_KINDS)}")
    ts = records[0].sample_time
    stats = statistics(monitor, records, skip_s)
    p = stats[0].shape[1]
    if threshold == "activity":
        settings = activity or ActivitySettings().checked(records[0].u.shape[1], ts)
        envs = activity_envelopes(records, settings, p, skip_s)
        table = SortedActivity(stats, envs)      # sorted once; each fold is a mask of it

        def calibrate(idx):
            idx = list(idx)
            part = {d: [e[k] for k in idx] for d, e in envs.items()}
            b, g, dec, fit = activity_thresholds_for_rate([stats[k] for k in idx], part, ts, rate_per_hour,
                                                          block_s, settings.floor_quantile, (table, idx))
            return b, {"gain": g, "decay_tau": dec}, fit

        def level(i, thr, extra):   # the threshold h_j(k) on record i
            return thr[None, :] + extra["gain"][None, :] * _select(envs, extra["decay_tau"], i)
    else:
        def calibrate(idx):
            thr, fit = thresholds_for_rate([stats[k] for k in idx], ts, rate_per_hour, block_s)
            return thr, {}, fit

        def level(i, thr, extra):
            return thr

    thr, extra, fit = calibrate(range(len(stats)))
    cv = []
    if len(records) >= 2:
        for i, r in enumerate(records):
            thr_i, extra_i, _ = calibrate([k for k in range(len(stats)) if k != i])
            total, per_ch = _fold_alarms(stats[i], level(i, thr_i, extra_i))
            fold = {"bag": r.bag, "hours": stats[i].shape[0] * ts / 3600, "alarms": total,
                    "alarms_per_channel": per_ch.tolist(), "thresholds": thr_i.tolist()}
            if extra_i:
                fold.update({k: v.tolist() for k, v in extra_i.items()})
            cv.append(fold)
        A = sum(c["alarms"] for c in cv)
        H = sum(c["hours"] for c in cv)
        lo, hi = poisson_interval(A, H)
        achieved = {"alarms": A, "hours": H, "rate_per_hour": A / H, "ci95_per_hour": [lo, hi],
                    "target_in_ci95": bool(lo <= rate_per_hour <= hi) or (A == 0 and rate_per_hour <= hi)}
    else:
        achieved = {"note": "one bag: no held-out bag to check the rate on; record at least two"}
    info = {"threshold": threshold, "target_rate_per_hour": rate_per_hour, "thresholds": thr.tolist(),
            "tail_fit": fit, "calibration_hours": float(sum(s.shape[0] for s in stats) * ts / 3600),
            "cross_validation": {"folds": cv, "achieved": achieved}, "skip_s": skip_s}
    if threshold == "activity":
        info["adaptive"] = {"inputs": list(settings.inputs), "smooth_tau": settings.smooth_tau,
                            "decay_tau": extra["decay_tau"].tolist(), "gain": extra["gain"].tolist()}
        info["activity_floor_quantile"] = settings.floor_quantile
        info["decay_grid"] = list(settings.decay_grid)
    return thr, info


def calibrate_monitor(model_path: str | Path, gains_path: str | Path, records: Sequence[Record],
                      rate_per_hour: float, out_path: str | Path, inputs: Sequence[Signal],
                      outputs: Sequence[Signal], *, tau: float = 0.1, skip_s: float = 1.0, block_s: float = 10.0,
                      threshold: str = "fixed", activity: ActivitySettings | None = None,
                      bags: Sequence[str] | None = None) -> CalibrationOutput:
    """The monitor of a model and gains with thresholds calibrated on fault-free ``records``
    for ``rate_per_hour`` (:func:`calibrate_records`); the document is meant to be written at
    ``out_path`` (model and gains paths relative to it).

    Raises
    ------
    WorkflowError
        A record's sample time differs from the model's, bad activity settings, too little
        data, or a target rate <= 0.
    """
    from fdi_monitor.monitor import monitor_from_config
    from fdi_monitor.multimodel import DecoupledMultiModel

    if threshold not in THRESHOLD_KINDS:
        raise WorkflowError(f"`threshold` = {threshold!r}: expected one of {', '.join(THRESHOLD_KINDS)}")
    if not records:
        raise WorkflowError("no fault-free records given")
    model = DecoupledMultiModel.load(model_path)
    channels = [s.name or s.label for s in outputs]
    for r in records:
        if abs(r.sample_time - model.sample_time) > 1e-6 * model.sample_time:
            raise WorkflowError(f"bag {r.bag}: sample time {r.sample_time:g} s, the model's is {model.sample_time:g} s")
    if threshold == "activity":
        activity = (activity or ActivitySettings()).checked(records[0].u.shape[1], model.sample_time)
    base = Path(out_path).parent
    doc = monitor_document(model_path, gains_path, channels, tau, [1e300] * len(channels), base)
    monitor = monitor_from_config(doc, base)
    thr, info = calibrate_records(monitor, records, rate_per_hour, skip_s=skip_s, block_s=block_s,
                                  threshold=threshold, activity=activity)
    adaptive = info.get("adaptive")
    io = {"inputs": [s.to_dict() for s in inputs], "outputs": [s.to_dict() for s in outputs]}
    method = "gumbel block maxima" if adaptive is None else \
        "activity envelope (linear programme) scaled by gumbel block maxima of the normalised statistic"
    bag_names = [str(b) for b in (bags if bags is not None else [r.bag for r in records])]
    doc = monitor_document(model_path, gains_path, channels, tau, thr, base,
                           {"io": io, "calibration": {"bags": bag_names, "target_rate_per_hour": rate_per_hour,
                                                      "tau": tau, "threshold": threshold, "method": method,
                                                      "achieved": info["cross_validation"]["achieved"]}},
                           adaptive=adaptive)
    report = {"monitor": str(out_path), "model": str(model_path), "gains": str(gains_path), "channels": channels,
              "tau": tau, **info}
    return CalibrationOutput(doc, report, thr, adaptive)


def calibrate_from_bags(model_path: str | Path, gains_path: str | Path, bags: Sequence[str | Path],
                        rate_per_hour: float, out_path: str | Path, *, tau: float = 0.1, skip_s: float = 1.0,
                        block_s: float = 10.0, inputs: Sequence[Signal] | None = None,
                        outputs: Sequence[Signal] | None = None, threshold: str = "fixed",
                        activity: ActivitySettings | None = None,
                        progress: Callable[[str], None] | None = None) -> CalibrationOutput:
    """Build the monitor of a model and gains, calibrate its thresholds (``threshold`` kind
    ``fixed`` or ``activity``) on fault-free bags for ``rate_per_hour`` and return the monitor
    document (to be written at ``out_path``) and the report (:func:`calibrate_monitor`).

    Raises
    ------
    WorkflowError
        Missing mapping, unreadable bags, too little data, bad activity settings, or a target
        rate <= 0.
    """
    from fdi_monitor.multimodel import DecoupledMultiModel

    say = progress or (lambda s: None)
    if not bags:
        raise WorkflowError("no fault-free bags given")
    if threshold not in THRESHOLD_KINDS:
        raise WorkflowError(f"`threshold` = {threshold!r}: expected one of {', '.join(THRESHOLD_KINDS)}")
    if inputs is None or outputs is None:
        inputs, outputs = signals_of_model(DecoupledMultiModel.load(model_path))
    try:
        records = []
        for b in bags:
            say(f"reading {b}")
            records.append(read_record(b, inputs, outputs))
    except RecordError as exc:
        raise WorkflowError(str(exc)) from None
    say(f"calibrating ({threshold} thresholds)")
    return calibrate_monitor(model_path, gains_path, records, rate_per_hour, out_path, inputs, outputs, tau=tau,
                             skip_s=skip_s, block_s=block_s, threshold=threshold, activity=activity,
                             bags=[str(b) for b in bags])
