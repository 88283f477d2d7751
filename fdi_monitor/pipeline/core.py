"""The observer core: input guard → fault monitor → status records, without middleware.

The live node calls :meth:`ObserverCore.offer` per paired sample (the monitor's ``step``);
on a backlog it calls :meth:`ObserverCore.process_batch`, and the offline replay
:meth:`ObserverCore.process_columns` (the same batch path, its results in columns: the
monitor's ``run_batch`` between re-initialisations).  Both go through the same guard
verdicts and the same bookkeeping (:meth:`ObserverCore._book`; for the plainly accepted
samples between two due statuses the batch path books them together, with the same
result), so a live run and its replay give the same outputs and the same statuses, sample
for sample.

Beyond the guard's checks (docs/reliability.md), the core watches the monitor itself: when
a state or statistic is not finite or exceeds ``state_limit`` times the scale of the
measurements, the sample is reported (WARN ``diverged``) and the monitor is re-initialised
from the next accepted sample, so that the node never stays blind behind a NaN.
"""
from __future__ import annotations

from typing import Any, Mapping, NamedTuple, Sequence

import numpy as np

from fdi_monitor.pipeline.guard import InputGuard, Verdict
from fdi_monitor.pipeline.status import (COUNTER_KEYS, ERROR, MIDDLEWARE_DROPPED_KEY, NOISE_MESSAGE, OVERLOAD_DROPPED_KEY,
                                         WARN, WARN_MESSAGE, StatusRecord, format_value, status_message)

__all__ = ["Outcome", "ObserverCore", "BatchRun"]


class Outcome(NamedTuple):
    """Result of one received sample.

    ``verdict`` is the guard's; ``step`` the monitor step (accepted samples, else None);
    ``statuses`` the records due for publication (None when none is due); ``stamp_ns``
    the stamp of ``step`` / ``statuses``."""

    verdict: Verdict
    step: Any | None = None
    statuses: list[StatusRecord] | None = None
    stamp_ns: int | None = None


class _Row:
    """One sample of a MonitorBatch, exposing the MonitorStep attribute names."""

    __slots__ = ("_b", "_k")

    def __init__(self, batch: Any, k: int):
        self._b = batch
        self._k = k

    # MonitorStep's values of the validity fields, for a batch of a monitor without a
    # ``validity`` section (whose MonitorBatch has None there)
    _NO_VALIDITY = {"valid": True, "validity_score": 0.0, "validity_variable": None,
                    "plausible": True, "implausible_detail": "", "implausible_channels": [],
                    "noise_ratio": None, "noise_high": None}

    def __getattr__(self, name: str) -> Any:
        col = getattr(self._b, name)
        if col is None and name in self._NO_VALIDITY:
            return self._NO_VALIDITY[name]
        v = col[self._k]
        if name in ("isolated", "candidates", "implausible_channels"):
            return np.flatnonzero(v).tolist()   # as MonitorStep: fault indices
        return v


class _Segment:
    """Accepted samples up to the next re-initialisation or rejection, as the batch path
    collects them: runs of plainly accepted samples and single samples with a verdict."""

    def __init__(self):
        self._ks: list[np.ndarray] = []
        self._counters: list[np.ndarray] = []
        self.verdicts: dict[int, Verdict] = {}   # local index → verdict (single samples)
        self.end = 0                             # one past the last sample index
        self._n = 0

    def add_one(self, k: int, verdict: Verdict, counters: tuple) -> None:
        self.verdicts[self._n] = verdict
        self._ks.append(np.array([k], np.int64))
        self._counters.append(np.array([counters], np.int64))
        self._n += 1
        self.end = k + 1

    def add_run(self, k: int, n: int, counters_before: tuple) -> None:
        # counters() after each of the n accepted samples: one more accepted each
        c = np.tile(np.array(counters_before, np.int64), (n, 1))
        c[:, 0] += np.arange(1, n + 1)
        self._ks.append(np.arange(k, k + n, dtype=np.int64))
        self._counters.append(c)
        self._n += n
        self.end = k + n

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self._ks), np.concatenate(self._counters)


class BatchRun:
    """What :meth:`ObserverCore.process_columns` computed, in columns.

    Attributes
    ----------
    statuses : list of (int, int, list of StatusRecord)
        ``(sample index, stamp_ns, records)`` of every status published, in order.
    """

    def __init__(self, t_ns: np.ndarray, has_stamp: np.ndarray):
        self._t = t_ns
        self._has_t = has_stamp
        self._single: dict[int, Outcome] = {}
        self._accepted: list[tuple[np.ndarray, Any, np.ndarray, np.ndarray]] = []
        self._plain_statuses: dict[int, list[StatusRecord]] = {}
        self.statuses: list[tuple[int, int, list[StatusRecord]]] = []

    def __len__(self) -> int:
        return len(self._t)

    def book(self, k: int, outcome: Outcome, batch: Any = None, row: int | None = None) -> None:
        self._single[k] = outcome
        if outcome.statuses is not None:
            self.statuses.append((k, outcome.stamp_ns, outcome.statuses))
        if batch is not None:
            self._accepted.append((np.array([k], np.int64), batch, np.array([row], np.int64),
                                   np.array([outcome.stamp_ns], np.int64)))

    def book_plain(self, ks: np.ndarray, batch: Any, rows: np.ndarray, stamps: np.ndarray) -> None:
        self._accepted.append((ks, batch, rows, stamps))

    def note_status(self, k: int, stamp: int, statuses: list[StatusRecord]) -> None:
        self.statuses.append((k, stamp, statuses))
        self._plain_statuses[k] = statuses

    def accepted(self) -> np.ndarray:
        """Indices of the accepted samples (those with a monitor step), in order."""
        return np.concatenate([p[0] for p in self._accepted]) if self._accepted else np.zeros(0, np.int64)

    def stamps(self) -> np.ndarray:
        """``stamp_ns`` of the outcome of each accepted sample."""
        return np.concatenate([p[3] for p in self._accepted]) if self._accepted else np.zeros(0, np.int64)

    def column(self, name: str) -> np.ndarray | None:
        """A :class:`~fdi_monitor.monitor.MonitorBatch` field over the accepted samples
        (None when the monitor has no such field, e.g. ``valid`` without validity)."""
        parts = []
        for _, batch, rows, _ in self._accepted:
            col = getattr(batch, name)
            if col is None:
                return None
            parts.append(np.asarray(col)[rows])
        return np.concatenate(parts) if parts else None

    def outcomes(self) -> list[Outcome]:
        """One :class:`Outcome` per sample, as :meth:`ObserverCore.offer` returns them."""
        plain: dict[int, tuple[Any, int, int]] = {}
        for ks, batch, rows, stamps in self._accepted:
            for k, r, st in zip(ks.tolist(), rows.tolist(), stamps.tolist()):
                plain[k] = (batch, r, st)
        out = []
        for k in range(len(self._t)):
            o = self._single.get(k)
            if o is None:
                batch, r, st = plain[k]
                o = Outcome(Verdict(int(self._t[k]), True), _Row(batch, r), self._plain_statuses.get(k), st)
            out.append(o)
        return out


def _reset_monitor(monitor: Any, u: np.ndarray, y: np.ndarray) -> None:
    # warm start from the first valid sample (observer protocol: reset(u0, y0))
    try:
        monitor.reset(u0=u, y0=y)
    except TypeError:
        monitor.reset()


class ObserverCore:
    """Monitor + guard + status bookkeeping, backend-free.

    Parameters
    ----------
    monitor : FaultMonitor
        ``step(t, u, y)``, ``run_batch(t, U, Y)``, ``reset(u0, y0)``.
    channels : sequence of str
        Fault channel names (one status each).
    sample_time : float
        Nominal sample time (s).
    node_name, hardware_id : str
        Status ``name`` is ``"<node_name>: <channel>"``; ``hardware_id`` identifies the plant.
    n_outputs : int, optional
        Number of measured outputs (default: one per channel).
    output_channel : sequence of int, optional
        For each measured output, the fault channel it belongs to (−1: all).  Default: by
        index when there are as many outputs as channels, else all.
    fault_scale : sequence of float, optional
        Model → topic factor per fault channel for the reported residual/fault values.
    fault_units : sequence of str, optional
        Unit label per channel, shown in the value keys (``"residual [rad/s]"``).
    max_gap_samples, time_jump_s, resync_samples : see :class:`InputGuard`.
    warn_hold_s : float
        How long (stamp time) a channel stays at least WARN after a problem, ``≥ 0``.
    diagnostics_period_s : float
        Statuses are due at least this often (stamp time) and on any change, ``≥ 0``.
    state_limit : float
        Divergence bound, relative to the scale of the first accepted measurement, ``> 0``.
    gap_fill : bool
        Step the monitor through the samples missing in a gap of up to ``max_gap_samples``,
        interpolated between the samples around the gap (longer gaps re-initialise); see
        docs/reliability.md.
    settle_s : float
        After a gap or a (re-)initialisation, ERROR is held off (reported as WARN, with
        ``detected``/``isolated`` false) for this long in stamp time, ``≥ 0``.
    settle_max_s : float
        After a (re-)initialisation (a warm start), the hold goes on past ``settle_s`` on each
        channel until its statistic is back at or below its release level (the decision's
        hysteresis × threshold), at most until ``settle_max_s`` after the warm start,
        ``≥ settle_s`` (``settle_max_s = settle_s``: ``settle_s`` alone).  See
        docs/reliability.md, "Hold-off after a re-initialisation".

    Raises
    ------
    ValueError
        An argument is out of range or of the wrong size (the message names it).
    """

    def __init__(self, monitor: Any, channels: Sequence[str], sample_time: float, *,
                 node_name: str = "observer", hardware_id: str = "",
                 n_outputs: int | None = None, output_channel: Sequence[int] | None = None,
                 fault_scale: Sequence[float] | None = None, fault_units: Sequence[str] | None = None,
                 max_gap_samples: int = 50, time_jump_s: float = 10.0, resync_samples: int = 3,
                 warn_hold_s: float = 1.0, diagnostics_period_s: float = 0.1, state_limit: float = 1e6,
                 gap_fill: bool = True, settle_s: float = 0.0, settle_max_s: float | None = None):
        self.monitor = monitor
        self.channels = tuple(channels)
        if not self.channels:
            raise ValueError("ObserverCore: `channels` must not be empty")
        nc = len(self.channels)
        if warn_hold_s < 0:
            raise ValueError(f"ObserverCore: `warn_hold_s` = {warn_hold_s}: must be ≥ 0")
        if diagnostics_period_s < 0:
            raise ValueError(f"ObserverCore: `diagnostics_period_s` = {diagnostics_period_s}: must be ≥ 0")
        if not settle_s >= 0:
            raise ValueError(f"ObserverCore: `settle_s` = {settle_s}: must be ≥ 0")
        if settle_max_s is None:
            settle_max_s = settle_s
        if not settle_max_s >= settle_s:
            raise ValueError(f"ObserverCore: `settle_max_s` = {settle_max_s}: must be ≥ `settle_s` ({settle_s})")
        if not state_limit > 0:
            raise ValueError(f"ObserverCore: `state_limit` = {state_limit}: must be > 0")
        self.guard = InputGuard(sample_time, max_gap_samples, time_jump_s=time_jump_s,
                                resync_samples=resync_samples)
        self.node_name = node_name
        self.hardware_id = hardware_id
        n_outputs = nc if n_outputs is None else int(n_outputs)
        if output_channel is None:
            output_channel = list(range(nc)) if n_outputs == nc else [-1] * n_outputs
        self.output_channel = tuple(int(c) for c in output_channel)
        self.fault_scale = np.ones(nc) if fault_scale is None else np.asarray(fault_scale, float)
        if self.fault_scale.shape != (nc,):
            raise ValueError(f"ObserverCore: `fault_scale` has shape {self.fault_scale.shape}, expected ({nc},)")
        units = list(fault_units) if fault_units is not None else [""] * nc
        if len(units) != nc:
            raise ValueError(f"ObserverCore: `fault_units` has {len(units)} entries, expected {nc}")
        sfx = [f" [{u}]" if u else "" for u in units]
        self._keys = [tuple(k + s for k in ("residual", "evaluation", "threshold", "fault_estimate"))
                      for s in sfx]
        self._names = [f"{node_name}: {ch}" for ch in self.channels]
        self.warn_hold_ns = int(round(warn_hold_s * 1e9))
        self.period_ns = int(round(diagnostics_period_s * 1e9))
        self.state_limit = float(state_limit)
        self._bound: float | None = None        # state_limit × scale, set at the first reset
        self._must_reset = False                # the monitor diverged: reset at the next sample
        # a monitor with a plausibility check screens its own input (implausible values are
        # held and reported, a persistent one as that sensor's fault: docs/validity.md), so only
        # its state and outputs count for divergence, not the raw sample
        guard = getattr(monitor, "validity", None)
        self._screened = getattr(guard, "plausibility", None) is not None
        check = getattr(guard, "plausibility", None)
        self._ranges = None if check is None else (np.asarray(check.low, float), np.asarray(check.high, float))
        self.gap_fill = bool(gap_fill)
        self.settle_ns = int(round(settle_s * 1e9))
        self.settle_max_ns = int(round(settle_max_s * 1e9))
        self._settle_until: int | None = None
        # after a warm start, per channel: the hold goes on past `settle_s` until the
        # channel's statistic is back at or below its release level, at most until
        # `_release_until` (the monitor's warm-start transient: docs/reliability.md)
        self._releasing: list[bool] = [False] * nc
        self._release_until: int | None = None
        decision = getattr(getattr(monitor, "evaluator", None), "decision", None)
        release = getattr(decision, "release", 1.0)
        self._release = np.broadcast_to(np.asarray(release, float).reshape(-1), (nc,)).copy() \
            if np.size(release) in (1, nc) else np.ones(nc)
        # per channel: whether an ERROR may be shown again after a hold-off.  The evaluator
        # may have latched on the monitor's own transient while detection was held off; a
        # latch that clears by itself would then carry that transient past the hold-off.  So
        # after a hold-off an ERROR needs fresh evidence: a sample past the hold-off whose
        # statistic exceeds its threshold (or the channel's level first dropping below ERROR
        # inside the model's validity).
        self._armed: list[bool] = [True] * len(self.channels)
        self._held: tuple | None = None         # (t_ns, u, y) of the last accepted sample
        self._warn: list[tuple[int, str, str] | None] = [None] * nc   # (until_ns, kind, detail)
        self._last_step: Any | None = None
        self._last_pub_ns: int | None = None
        self._last_signature: tuple | None = None
        self.last_stamp: int | None = None
        self.last_statuses: list[StatusRecord] | None = None
        # messages the middleware dropped on the inputs so far (a running total the live node
        # keeps up to date, shown as `dropped_by_middleware` in every status); None: no
        # middleware (the offline replay), no such value
        self.middleware_dropped: int | None = None
        # set by a live node: input messages discarded unmonitored while it was behind its
        # input, and while that is (recently) so, the WARN text every status carries
        self.overload_dropped: int | None = None
        self.overload_message: str | None = None

    # ------------------------------------------------------------------ per sample
    def offer(self, t_ns: int | None, u: np.ndarray | None, y: np.ndarray | None,
              problem: str | None = None, detail: str = "", bad_outputs: Sequence[int] = ()) -> Outcome:
        """One received sample (values in model units) → verdict, monitor step, statuses."""
        verdict = self._verdict(t_ns, problem, detail, bad_outputs)
        if not verdict.accepted:
            return self._book(verdict, None)
        if verdict.reset:
            self._reset(u, y)
            self._hold_off(verdict.t_ns, warm_start=True)
        else:
            fills = self._fill(verdict.t_ns, u, y)
            for t_fill, u_fill, y_fill in fills:
                self.monitor.step(t_fill * 1e-9, u_fill, y_fill)
            if fills or verdict.missing:
                self._hold_off(verdict.t_ns)
        step = self.monitor.step(verdict.t_ns * 1e-9, u, y)
        self._held = (verdict.t_ns, u, y)
        sample = () if self._screened else (u, y)
        diverged = self._diverged(*sample, step.x_hat, step.evaluation, step.threshold, step.fault_estimate)
        out = self._book(verdict, step)
        return self._book_divergence(out) if diverged else out

    def _fill(self, t_ns: int, u, y) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """The samples missing since the last accepted one, as the monitor steps through
        them (``gap_fill``): interpolated linearly between that sample and this one.

        Why: an observer stepped once across a gap sees a jump its model does not explain,
        and one stepped through held values a lag; on the DFIM both transients raised false
        sensor-fault alarms (docs/reliability.md)."""
        if not self.gap_fill or self._held is None:
            return []
        ts = self.guard.ts_ns
        t0, u0, y0 = self._held
        n = int(round((t_ns - t0) / ts)) - 1
        if n <= 0 or n > self.guard.max_gap:
            return []
        if not (self._fillable(u0, y0) and self._fillable(u, y)):
            # a line through an absurd value is no estimate of the missing samples, and can
            # cross the plausible range (1e300 − 1e300 = 0): the monitor steps once across
            return []
        u0, y0 = np.asarray(u0, float), np.asarray(y0, float)
        du, dy = np.asarray(u, float) - u0, np.asarray(y, float) - y0
        return [(t0 + i * ts, u0 + (i / (n + 1)) * du, y0 + (i / (n + 1)) * dy) for i in range(1, n + 1)]

    def _fillable(self, u, y) -> bool:
        """Whether a sample may anchor a gap's interpolation: inside the plausible ranges of
        the monitor's plausibility check, or (without one) inside the divergence bound."""
        z = np.concatenate([np.ravel(np.asarray(u, float)), np.ravel(np.asarray(y, float))])
        if self._ranges is not None and self._ranges[0].shape == z.shape:
            return bool(np.all((self._ranges[0] <= z) & (z <= self._ranges[1])))
        return self._bound is None or bool(np.all(np.abs(z) <= self._bound))

    def _verdict(self, t_ns, problem, detail, bad_outputs) -> Verdict:
        v = self.guard.check(t_ns, problem, detail, self._channels_of(bad_outputs))
        if v.accepted and self._must_reset and not v.reset:
            v = v._replace(reset=True)
        return v

    def _reset(self, u, y) -> None:
        self._must_reset = False
        self._held = None
        if self._bound is None:
            scale = max(1.0, float(np.max(np.abs(np.asarray(y, float)))) if np.size(y) else 1.0)
            self._bound = self.state_limit * (scale if np.isfinite(scale) else 1.0)
        _reset_monitor(self.monitor, u, y)

    def _diverged(self, *arrays) -> bool:
        # not (m <= bound) is also true for a NaN: a non-finite state always counts.  The
        # array methods, not np.max: this runs on every sample, and the wrapper's dispatch
        # cost more than the reduction of these few numbers
        bound = self._bound
        for a in arrays:
            a = np.asarray(a)
            if a.size and not (np.abs(a).max() <= bound):
                return True
        return False

    def _book_divergence(self, out: Outcome, counters: tuple | None = None) -> Outcome:
        self._must_reset = True
        self.guard.counts["diverged"] += 1
        v = Verdict(out.verdict.t_ns, False, kind="diverged",
                    detail=f"monitor state not finite or beyond ±{self._bound:.3g}: "
                           "re-initialised from the next accepted sample")
        note = self._book(v, None, counters)
        return Outcome(out.verdict, out.step, note.statuses or out.statuses, out.stamp_ns)

    def note_problem(self, kind: str, detail: str) -> Outcome:
        """A problem seen outside the data (e.g. a wrong-type publisher in the graph, whose
        messages cannot arrive): counted under ``kind`` and reported (WARN) without counting
        a received or rejected sample."""
        self.guard.counts[kind] = self.guard.counts.get(kind, 0) + 1
        self._last_pub_ns = None   # published at once: a second such problem is news too
        return self._book(Verdict(None, False, kind=kind, detail=detail), None)

    # ------------------------------------------------------------------ batch
    def process_batch(self, t_ns: Sequence[int | None], U: np.ndarray, Y: np.ndarray,
                      problems: Sequence[tuple[str | None, str, Sequence[int]]] | None = None
                      ) -> list[Outcome]:
        """Many samples at once, with the outcomes :meth:`offer` gives one by one.

        :meth:`process_columns`, returned as one :class:`Outcome` per sample (the live
        node's backlog).  Continues from the current state, so a recording can be given
        whole or in consecutive pieces."""
        if problems is not None:
            problems = {k: p for k, p in enumerate(problems) if p[0] is not None}
        return self.process_columns(t_ns, U, Y, problems).outcomes()

    def process_columns(self, t_ns: Sequence[int | None], U: np.ndarray, Y: np.ndarray,
                        problems: Mapping[int, tuple[str | None, str, Sequence[int]]] | None = None,
                        *, has_stamp: np.ndarray | None = None) -> "BatchRun":
        """Many samples at once, judged and booked exactly as :meth:`offer` does one by one,
        with the results in columns (:class:`BatchRun`).

        Parameters
        ----------
        t_ns : sequence of int or None, length K
            Stamps (None: a sample without a usable stamp).
        U, Y : array_like, shape (K, m) and (K, p)
            Values in model units (ignored where a problem is given).
        problems : mapping of int to (kind, detail, bad_outputs), optional
            The mapping's finding for the samples that have one (see :meth:`offer`).
        has_stamp : array of bool, shape (K,), optional
            With ``t_ns`` an int64 array: which samples have a stamp (the others are
            samples without one, whatever ``t_ns`` holds there).

        Returns
        -------
        BatchRun

        Notes
        -----
        The guard judges the samples in order; a stretch of plainly accepted samples (on
        the time base, no gap, no note: most of a recording) is judged at once
        (:meth:`InputGuard.accept_run`).  Each stretch of accepted samples up to the next
        re-initialisation or rejection goes through the monitor's ``run_batch``.  The
        bookkeeping of :meth:`offer` then runs sample by sample for the samples with a note,
        and for the plain ones only where a status is due (a change of a level, flag,
        warning, hold-off or validity, or the publication period): between two such samples
        nothing else changes, so the statuses and counters are those :meth:`offer` gives.
        """
        K = len(t_ns)
        U = np.asarray(U, float).reshape(K, -1)
        Y = np.asarray(Y, float).reshape(K, -1)
        problems = dict(problems or {})
        if has_stamp is not None:
            has_t = np.asarray(has_stamp, bool).reshape(K)
            t_arr = np.where(has_t, np.asarray(t_ns, np.int64).reshape(K), 0)
            t_ns = [int(t) if h else None for t, h in zip(t_arr.tolist(), has_t.tolist())] \
                if not has_t.all() else t_arr.tolist()
        else:
            has_t = np.fromiter((t is not None for t in t_ns), bool, K)
            t_arr = np.fromiter((0 if t is None else t for t in t_ns), np.int64, K)
        # samples that may be judged in runs: a stamp, no problem, and no gap-filled sample
        # before them (a step that rounds to two sample times)
        clean = has_t.copy()
        if problems:
            clean[np.fromiter(problems, np.int64, len(problems))] = False
        ts = self.guard.ts_ns
        if K > 1:
            clean[1:] &= ~(self.gap_fill & (np.rint(np.diff(t_arr) / ts) >= 2))
        # run_end[k]: one past the last index of the clean run through k
        idx = np.arange(K)
        stop = np.where(~clean, idx, K)
        run_end = np.minimum.accumulate(stop[::-1])[::-1] if K else stop
        run = BatchRun(t_arr, has_t)

        def one(k: int) -> tuple[Verdict, tuple]:
            p = problems.get(k, (None, "", ()))
            return self._verdict(t_ns[k], *p), self.counters()

        def plain_run(k: int) -> int:
            if not clean[k] or self._must_reset:
                return 0
            return self.guard.accept_run(t_arr[k:run_end[k]])

        carried: tuple[Verdict, tuple] | None = None
        k = 0
        while k < K:
            seg = _Segment()
            if carried is None:
                c0 = self.counters()
                n = plain_run(k)
                if n:
                    seg.add_run(k, n, c0)
                    verdict = None
                else:
                    verdict, counters = one(k)
            else:
                (verdict, counters), carried = carried, None
            if verdict is not None:
                if not verdict.accepted:
                    run.book(k, self._book(verdict, None, counters))
                    k += 1
                    continue
                seg.add_one(k, verdict, counters)
            j = seg.end
            while j < K:
                c0 = self.counters()
                n = plain_run(j)
                if n:
                    seg.add_run(j, n, c0)
                    j += n
                    continue
                v, c = one(j)
                if not v.accepted or v.reset:
                    carried = (v, c)
                    break
                seg.add_one(j, v, c)
                j += 1
            self._run_stretch(seg, t_arr, U, Y, run)
            k = j
        return run

    def _run_stretch(self, seg: "_Segment", t_arr: np.ndarray, U: np.ndarray, Y: np.ndarray,
                     run: "BatchRun") -> None:
        ks, counters = seg.arrays()
        n = len(ks)
        noted = seg.verdicts            # local index → Verdict of the samples with a note
        pos = 0
        while pos < n:
            v0 = noted.get(pos) or Verdict(int(t_arr[ks[pos]]), True)
            if self._must_reset and not v0.reset:
                v0 = v0._replace(reset=True)
            noted[pos] = v0          # the first sample is booked one by one
            if v0.reset:
                self._reset(U[ks[pos]], Y[ks[pos]])
            # the monitor's rows: held samples filling the gaps (as offer() steps them), then
            # each accepted sample; `booked` is the row of each accepted sample.  Only the
            # first sample and those with a note can follow a gap: a plain sample is one
            # sample time after the previous one.
            slow = sorted(i for i in noted if i >= pos)
            if not slow or slow[0] != pos:
                slow.insert(0, pos)
            parts_t, parts_u, parts_y = [], [], []
            booked = np.empty(n - pos, dtype=np.int64)
            settle: dict[int, bool] = {}    # whether a sample starts a hold-off, as in offer()
            warm = False                    # whether the first one is a warm start
            rows = 0
            for s_i, i in enumerate(slow):
                k = ks[i]
                v = noted.get(i) or Verdict(int(t_arr[k]), True)
                if i == pos and v0.reset:
                    settle[i] = warm = True
                else:
                    fills = self._fill(v.t_ns, U[k], Y[k])
                    for t_fill, u_fill, y_fill in fills:
                        parts_t.append(np.array([t_fill], np.int64))
                        parts_u.append(u_fill[None, :])
                        parts_y.append(y_fill[None, :])
                        rows += 1
                    settle[i] = bool(fills or v.missing)
                nxt = slow[s_i + 1] if s_i + 1 < len(slow) else n
                sel = ks[i:nxt]
                parts_t.append(t_arr[sel])
                parts_u.append(U[sel])
                parts_y.append(Y[sel])
                booked[i - pos:nxt - pos] = rows + np.arange(nxt - i)
                rows += nxt - i
                last = int(sel[-1])
                self._held = (int(t_arr[last]), U[last], Y[last])
            batch = self.monitor.run_batch(np.concatenate(parts_t) * 1e-9, np.concatenate(parts_u),
                                           np.concatenate(parts_y))
            sel = ks[pos:]
            bad = self._diverged_rows(batch, booked, U[sel], Y[sel])
            nb = n - pos if bad is None else bad + 1
            # book: one by one the samples with a note (and the first, a hold-off, the
            # diverged one); in between, the plain ones together
            one_by_one = sorted({i for i in slow if i < pos + nb} | ({pos + bad} if bad is not None else set()))
            for s_i, i in enumerate(one_by_one):
                v = noted.get(i) or Verdict(int(t_arr[ks[i]]), True)
                if settle.get(i):
                    self._hold_off(v.t_ns, warm_start=warm and i == pos)
                o = self._book(v, _Row(batch, int(booked[i - pos])), tuple(counters[i].tolist()))
                if bad is not None and i == pos + bad:
                    o = self._book_divergence(o, tuple(counters[i].tolist()))
                run.book(int(ks[i]), o, batch, int(booked[i - pos]))
                nxt = one_by_one[s_i + 1] if s_i + 1 < len(one_by_one) else pos + nb
                if nxt > i + 1:
                    self._book_plain(run, batch, ks[i + 1:nxt], booked[i + 1 - pos:nxt - pos],
                                     t_arr[ks[i + 1:nxt]], counters[i + 1:nxt])
            # after a divergence the rest of the stretch starts again from a reset, as
            # offer() does for the sample after it
            pos += nb

    def _book_plain(self, run: "BatchRun", batch: Any, ks: np.ndarray, rows: np.ndarray,
                    t: np.ndarray, counters: np.ndarray) -> None:
        """:meth:`_book` for consecutive plainly accepted samples (``Verdict(t, True)``, no
        hold-off starting, no divergence), composing statuses only where they are due."""
        n = len(ks)
        nc = len(self.channels)
        stamps = np.maximum.accumulate(np.maximum(t, self.last_stamp if self.last_stamp is not None else t[0]))
        level = np.asarray(batch.level)[rows].reshape(n, nc)
        isolated = np.asarray(batch.isolated, bool)[rows].reshape(n, nc)
        valid = np.ones(n, bool) if batch.valid is None else np.asarray(batch.valid, bool)[rows]
        plausible = np.ones(n, bool) if batch.plausible is None else np.asarray(batch.plausible, bool)[rows]
        su = self._settle_until
        settling_t = np.zeros(n, bool) if su is None else t < su
        settling_s = np.zeros(n, bool) if su is None else stamps < su
        # the hold after a warm start (see _update_release): per channel, until the first
        # sample past settle_s at or below the release level, or past settle_max_s
        releasing = np.zeros((n, nc), bool)
        armed = np.tile(np.array(self._armed, bool), (n, 1))
        if any(self._releasing) or not armed.all():
            ev = np.asarray(batch.evaluation, float)[rows].reshape(n, nc)
            th = np.asarray(batch.threshold, float)[rows].reshape(n, nc)
        if any(self._releasing):
            ru = self._release_until
            past = ~settling_t
            ends = past[:, None] & ((ev <= self._release[None, :] * th) | (t >= ru)[:, None])
            releasing = np.array(self._releasing, bool)[None, :] & ~np.logical_or.accumulate(ends, axis=0)
        held = settling_t[:, None] | releasing
        # re-arming (see _rearm): from the first sample past the hold-off with fresh evidence
        if not armed.all():
            fresh = (~(ev <= th) | ((level < ERROR) & valid[:, None])) & ~held
            armed |= np.logical_or.accumulate(fresh, axis=0)
        # the warnings still held (see _active_warnings): until their hold time is over
        warned = np.zeros((n, nc), bool)
        for j, w in enumerate(self._warn):
            if w is not None:
                warned[:, j] = ~(stamps > w[0])
        sig = np.concatenate([level, isolated, warned, armed, settling_s[:, None], valid[:, None],
                              plausible[:, None], releasing], axis=1)
        # the signature of the last sample booked is the one last published or equal to
        # it, so a status is due where the signature changes from one sample to the next
        changed = np.flatnonzero(np.any(sig[1:] != sig[:-1], axis=1)) + 1
        first_due = self._due_first(stamps[0], level[0], isolated[0], armed[0], settling_s[0], valid[0],
                                    plausible[0], releasing[0])
        due: list[int] = []
        r = 0 if first_due else -1
        last_pub = self._last_pub_ns
        ci = 0
        while True:
            if r >= 0:
                due.append(r)
                last_pub = int(stamps[r])
            nxt_period = n if last_pub is None else int(np.searchsorted(stamps, last_pub + self.period_ns, "left"))
            nxt_period = max(nxt_period, r + 1)
            while ci < len(changed) and changed[ci] <= r:
                ci += 1
            nxt_change = int(changed[ci]) if ci < len(changed) else n
            r = min(nxt_period, nxt_change)
            if r >= n:
                break
        for r in due:
            self._armed = armed[r].tolist()
            self._releasing = releasing[r].tolist()
            self._last_step = _Row(batch, int(rows[r]))
            stamp = int(stamps[r])
            statuses = self.compose(stamp, tuple(counters[r].tolist()))
            self._last_pub_ns = stamp
            self._last_signature = self._signature(stamp)
            self.last_statuses = statuses
            run.note_status(int(ks[r]), stamp, statuses)
        self._armed = armed[-1].tolist()
        self._releasing = releasing[-1].tolist()
        self._last_step = _Row(batch, int(rows[-1]))
        self.last_stamp = int(stamps[-1])
        self._active_warnings(self.last_stamp)
        run.book_plain(ks, batch, rows, stamps)

    def _due_first(self, stamp, level, isolated, armed, settling, valid, plausible, releasing) -> bool:
        """Whether the first of the plain samples is due: its signature against the last
        published one (the state is that of the sample before it)."""
        if self._last_pub_ns is None or int(stamp) - self._last_pub_ns >= self.period_ns:
            return True
        warn = tuple(None if w is None or int(stamp) > w[0] else w[1] for w in self._warn)
        sig = (tuple(level.tolist()), tuple(np.flatnonzero(isolated).tolist()), warn, bool(settling),
               tuple(bool(a) for a in armed), bool(valid), bool(plausible), tuple(bool(r) for r in releasing))
        return sig != self._last_signature

    def _diverged_rows(self, batch, booked, U, Y) -> int | None:
        """The first accepted sample (index into ``booked``) at which the monitor diverged."""
        rows = np.asarray(booked)
        parts = [np.abs(np.asarray(a, float))[rows].reshape(rows.size, -1)
                 for a in (batch.x_hat, batch.evaluation, batch.threshold, batch.fault_estimate)]
        if not self._screened:
            parts += [np.abs(U).reshape(rows.size, -1), np.abs(Y).reshape(rows.size, -1)]
        m = np.max(np.concatenate(parts, axis=1), axis=1)
        bad = np.flatnonzero(~(m <= self._bound))
        return int(bad[0]) if bad.size else None

    # ------------------------------------------------------------------ bookkeeping
    def _channels_of(self, bad_outputs: Sequence[int]) -> tuple[int, ...]:
        if not bad_outputs:
            return ()
        chans = set()
        for j in bad_outputs:
            c = self.output_channel[j] if 0 <= j < len(self.output_channel) else -1
            if c < 0:
                return ()
            chans.add(c)
        return tuple(sorted(chans))

    def counters(self) -> tuple[int, ...]:
        """The guard's counters behind the status values :data:`COUNTER_KEYS` (the
        re-initialisations by divergence are added when the statuses are composed: they
        are found by the monitor, after the guard)."""
        c = self.guard.counts
        return (c["accepted"], c["rejected"], c["gap"], c["missing_samples"],
                c["reinitialised"] + c["resynchronised"])

    def _book(self, verdict: Verdict, step: Any | None, counters: tuple | None = None) -> Outcome:
        t = verdict.t_ns
        if verdict.kind == "resynchronised":
            # a new time base: hold times and the publication clock of the old one are void
            self._warn = [None] * len(self.channels)
            self._last_pub_ns = None
            self._settle_until = None if self._settle_until is None else t + self.settle_ns
            self._release_until = None if self._release_until is None else t + self.settle_max_ns
            self.last_stamp = t
        elif t is not None and verdict.kind != "time_jump" and (self.last_stamp is None or t > self.last_stamp):
            self.last_stamp = t
        # statuses are stamped on the time base the guard follows (never an older stamp)
        stamp = self.last_stamp if self.last_stamp is not None else t
        new_reason = False
        if verdict.kind is not None and stamp is not None:
            for c in (verdict.channels or range(len(self.channels))):
                w = self._warn[c]
                # publish at once when a channel *starts* warning or the kind changes;
                # repeats of the same problem only refresh the hold time
                if w is None or stamp > w[0] or w[1] != verdict.kind:
                    new_reason = True
                self._warn[c] = (stamp + self.warn_hold_ns, verdict.kind, verdict.detail)
        if step is not None:
            self._last_step = step
            if t is not None and not self._settling(t):
                if any(self._releasing):
                    self._update_release(step, t)
                if not all(self._armed):
                    self._rearm(step)
        if stamp is None:
            return Outcome(verdict, step, None, None)
        sig = self._signature(stamp)
        due = (self._last_pub_ns is None or new_reason or sig != self._last_signature
               or stamp - self._last_pub_ns >= self.period_ns)
        if not due:
            return Outcome(verdict, step, None, stamp)
        statuses = self.compose(stamp, counters)
        self._last_pub_ns = stamp
        self._last_signature = sig
        self.last_statuses = statuses
        return Outcome(verdict, step, statuses, stamp)

    def _active_warnings(self, stamp: int) -> tuple:
        out = []
        for j, w in enumerate(self._warn):
            if w is not None and stamp > w[0]:
                self._warn[j] = w = None   # the hold time of this problem is over
            out.append(None if w is None else w[1])
        return tuple(out)

    def _signature(self, stamp: int) -> tuple:
        # what the status texts and flags depend on besides the numbers
        warn = self._active_warnings(stamp)
        s = self._last_step
        if s is None:
            return (None, warn)
        return (tuple(np.asarray(s.level).tolist()), tuple(s.isolated), warn, self._settling(stamp),
                tuple(self._armed), bool(getattr(s, "valid", True)), bool(getattr(s, "plausible", True)),
                tuple(self._releasing))

    def _settling(self, stamp: int) -> bool:
        """Whether detection is held off at ``stamp`` (after a gap or a re-initialisation)."""
        return self._settle_until is not None and stamp < self._settle_until

    def _hold_off(self, t_ns: int, warm_start: bool = False) -> None:
        # the monitor's own transient after a gap or a (re-)initialisation must not raise
        # a sensor-fault ERROR: detection is held off for `settle_s` of stamp time; after a
        # warm start, per channel, until the statistic is back at its release level (at most
        # `settle_max_s`): the transient of a warm start mid-run can outlast `settle_s`
        if self.settle_ns > 0:
            self._settle_until = t_ns + self.settle_ns
            self._armed = [False] * len(self.channels)
        if warm_start and self.settle_max_ns > self.settle_ns:
            self._release_until = t_ns + self.settle_max_ns
            self._releasing = [True] * len(self.channels)

    def _update_release(self, step: Any, t_ns: int) -> None:
        # past settle_s after a warm start: a channel's hold ends at the first sample at or
        # below its release level, or at settle_max_s
        ev = np.asarray(step.evaluation, float)
        th = np.asarray(step.threshold, float)
        late = self._release_until is None or t_ns >= self._release_until
        for j in range(len(self._releasing)):
            if self._releasing[j] and (late or ev[j] <= self._release[j] * th[j]):
                self._releasing[j] = False

    def _held_off(self, j: int, stamp: int) -> bool:
        """Whether detection is held off on channel ``j`` at ``stamp``."""
        return self._settling(stamp) or (self._releasing[j] and self._release_until is not None
                                         and stamp < self._release_until)

    def _rearm(self, step: Any) -> None:
        # fresh evidence after a hold-off (see __init__): the statistic above its threshold on
        # a sample past the hold-off, or the channel no longer at ERROR
        # (a level lowered to WARN outside the model's validity is no release: the decision
        # may still hold the transient's latch underneath, and show it when validity returns)
        ev = np.asarray(step.evaluation, float)
        th = np.asarray(step.threshold, float)
        lv = np.asarray(step.level)
        valid = bool(getattr(step, "valid", True))
        for j in range(len(self._armed)):
            if not self._armed[j] and not self._releasing[j] and (not ev[j] <= th[j] or (lv[j] < ERROR and valid)):
                self._armed[j] = True

    def compose(self, stamp: int, counters: tuple | None = None) -> list[StatusRecord]:
        """The statuses for ``stamp`` from the current state (one record per channel);
        ``counters`` overrides the current :meth:`counters`."""
        s = self._last_step
        c = list(self.counters() if counters is None else counters)
        c[-1] += self.guard.counts["diverged"]
        counters = [(k, str(v)) for k, v in zip(COUNTER_KEYS, c)]
        if self.middleware_dropped is not None:
            counters.append((MIDDLEWARE_DROPPED_KEY, str(int(self.middleware_dropped))))
        if self.overload_dropped is not None:
            counters.append((OVERLOAD_DROPPED_KEY, str(int(self.overload_dropped))))
        overload = self.overload_message
        warn = self._active_warnings(stamp)
        if s is not None:
            level = np.asarray(s.level).tolist()
            detected = np.asarray(s.detected).tolist()
            isolated = set(s.isolated)
            res = np.asarray(s.residual, float).tolist()
            cols = [np.asarray(getattr(s, k), float).tolist() for k in ("evaluation", "threshold", "fault_estimate")]
            with_residual = len(res) == len(self.channels)
            valid = bool(getattr(s, "valid", True))
            validity_score = float(getattr(s, "validity_score", 0.0))
            validity_variable = getattr(s, "validity_variable", None)
            plausible = bool(getattr(s, "plausible", True))
            implausible_detail = str(getattr(s, "implausible_detail", "") or "")
            implausible = set(getattr(s, "implausible_channels", ()) or ())
            noise_ratio, noise_high = getattr(s, "noise_ratio", None), getattr(s, "noise_high", None)
            if implausible or not valid or not plausible:
                # the envelope module compiles kernels: imported only when it has something to say
                from fdi_monitor.envelope import IMPLAUSIBLE_MESSAGE, OUTSIDE_MESSAGE
        records = []
        settling = self._settling(stamp)
        for j in range(len(self.channels)):
            if s is None:
                lvl, msg, values = WARN, "waiting for valid input", []
            else:
                lvl = int(level[j])
                sc = float(self.fault_scale[j])
                keys = self._keys[j]
                # the floats' text of format_value, without its type dispatch (per sample)
                values = [(keys[1 + i], f"{cols[i][j] * sc:.9g}") for i in range(3)]
                if with_residual:
                    values.insert(0, (keys[0], f"{res[j] * sc:.9g}"))
                if (settling or not self._armed[j] or self._held_off(j, stamp)) and lvl >= ERROR:
                    lvl, msg = WARN, "fault detection held off while the monitor settles after a gap"
                    values += [("detected", "false"), ("isolated", "false")]
                else:
                    values += [("detected", format_value(bool(detected[j]))),
                               ("isolated", format_value(j in isolated))]
                    msg = status_message(lvl, j in isolated)
                if j in implausible:
                    # a sensor that stays implausible is that sensor's fault (FaultMonitor's
                    # validity rule set the detection); say why
                    msg = f"{IMPLAUSIBLE_MESSAGE}: {implausible_detail}" if implausible_detail else IMPLAUSIBLE_MESSAGE
                elif not valid:
                    # outside the identification data: sensor-fault ERRORs are not trusted
                    # there (FaultMonitor lowered them to WARN); the condition is the report
                    lvl = max(lvl, WARN)
                    msg = OUTSIDE_MESSAGE if msg == "OK" else f"{OUTSIDE_MESSAGE}; {msg}"
                    values += [("validity_score", format_value(validity_score)),
                               ("validity_variable", str(validity_variable))]
                if noise_ratio is not None and noise_ratio[j] == noise_ratio[j]:   # adapted channel
                    values.append(("noise_ratio", f"{float(noise_ratio[j]):.9g}"))
                    if noise_high[j]:
                        # the threshold is raised with the measured noise: say so
                        lvl = max(lvl, WARN)
                        msg = NOISE_MESSAGE if msg in ("OK", WARN_MESSAGE) else f"{msg}; {NOISE_MESSAGE}"
                if j not in implausible and not plausible:
                    # also outside the model's validity: the held sample is news of its own
                    lvl = max(lvl, WARN)
                    msg = f"implausible sample held: {implausible_detail}" if msg == "OK" else \
                        f"{msg}; implausible sample held: {implausible_detail}"
            w = self._warn[j] if warn[j] is not None else None
            if w is None and self._must_reset:
                # the monitor diverged and waits for a valid sample: its numbers mean nothing
                w = (stamp, "diverged", "monitor state not finite or out of bounds: re-initialised "
                                        "from the next accepted sample")
            if w is not None:
                lvl = max(lvl, WARN)
                why = f"input problem: {w[1]}"
                msg = why if (msg == "OK" or s is None) else f"{msg}; {why}"
                values = values + [("last_input_problem", f"{w[1]}: {w[2]}" if w[2] else w[1])]
            if overload is not None:
                # behind the input: the numbers describe the past, never OK
                lvl = max(lvl, WARN)
                msg = overload if (msg == "OK" or s is None) else f"{overload}; {msg}"
            records.append(StatusRecord(self._names[j], self.hardware_id, lvl, msg, values + counters))
        return records
