"""The observer core: input guard → fault monitor → status records, without middleware.

The live node calls :meth:`ObserverCore.offer` per paired sample (the monitor's ``step``);
the offline replay, and the live node on a backlog, call :meth:`ObserverCore.process_batch`
(the monitor's ``run_batch`` between re-initialisations).  Both go through the same guard
verdicts and the same bookkeeping (:meth:`ObserverCore._book`), so a live run and its
replay give the same outputs and the same statuses, sample for sample.

Beyond the guard's checks (docs/reliability.md), the core watches the monitor itself: when
a state or statistic is not finite or exceeds ``state_limit`` times the scale of the
measurements, the sample is reported (WARN ``diverged``) and the monitor is re-initialised
from the next accepted sample, so that the node never stays blind behind a NaN.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Sequence

import numpy as np

from fdi_monitor.pipeline.guard import InputGuard, Verdict
from fdi_monitor.pipeline.status import (COUNTER_KEYS, ERROR, WARN, StatusRecord, format_value,
                                         status_message)

__all__ = ["Outcome", "ObserverCore"]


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
                    "plausible": True, "implausible_detail": "", "implausible_channels": []}

    def __getattr__(self, name: str) -> Any:
        col = getattr(self._b, name)
        if col is None and name in self._NO_VALIDITY:
            return self._NO_VALIDITY[name]
        v = col[self._k]
        if name in ("isolated", "candidates", "implausible_channels"):
            return np.flatnonzero(v).tolist()   # as MonitorStep: fault indices
        return v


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
                 gap_fill: bool = True, settle_s: float = 0.0):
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
        self._settle_until: int | None = None
        # per channel: whether an ERROR may be shown again after a hold-off.  The evaluator
        # may have latched on the monitor's own transient while detection was held off; a
        # latch that clears by itself would then carry that transient past the hold-off.  So
        # after a hold-off an ERROR needs fresh evidence: a sample past the hold-off whose
        # statistic exceeds its threshold (or the channel's level first dropping below ERROR).
        self._armed: list[bool] = [True] * len(self.channels)
        self._held: tuple | None = None         # (t_ns, u, y) of the last accepted sample
        self._warn: list[tuple[int, str, str] | None] = [None] * nc   # (until_ns, kind, detail)
        self._last_step: Any | None = None
        self._last_pub_ns: int | None = None
        self._last_signature: tuple | None = None
        self.last_stamp: int | None = None
        self.last_statuses: list[StatusRecord] | None = None

    # ------------------------------------------------------------------ per sample
    def offer(self, t_ns: int | None, u: np.ndarray | None, y: np.ndarray | None,
              problem: str | None = None, detail: str = "", bad_outputs: Sequence[int] = ()) -> Outcome:
        """One received sample (values in model units) → verdict, monitor step, statuses."""
        verdict = self._verdict(t_ns, problem, detail, bad_outputs)
        if not verdict.accepted:
            return self._book(verdict, None)
        if verdict.reset:
            self._reset(u, y)
            self._hold_off(verdict.t_ns)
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

        The guard judges sample by sample as in :meth:`offer`; each stretch of accepted
        samples up to the next re-initialisation or rejection goes through the monitor's
        ``run_batch``; then the same bookkeeping as :meth:`offer`, sample by sample (each
        status shows the counters as they were after its sample).  Continues from the
        current state, so a recording can be given whole (replay) or in consecutive pieces
        (the live node's backlog)."""
        K = len(t_ns)
        U = np.asarray(U, float)
        Y = np.asarray(Y, float)
        problems = problems if problems is not None else [(None, "", ())] * K
        out: list[Outcome] = []
        carried: tuple[Verdict, tuple] | None = None
        k = 0
        while k < K:
            if carried is None:
                verdict = self._verdict(t_ns[k], *problems[k])
                counters = self.counters()
            else:
                verdict, counters = carried
                carried = None
            if not verdict.accepted:
                out.append(self._book(verdict, None, counters))
                k += 1
                continue
            seg = [(k, verdict, counters)]
            j = k + 1
            while j < K:
                v = self._verdict(t_ns[j], *problems[j])
                c = self.counters()
                if not v.accepted or v.reset:
                    carried = (v, c)
                    break
                seg.append((j, v, c))
                j += 1
            out += self._run_stretch(seg, U, Y)
            k = j
        return out

    def _run_stretch(self, seg: list[tuple[int, Verdict, tuple]], U, Y) -> list[Outcome]:
        out: list[Outcome] = []
        while seg:
            k0, v0, c0 = seg[0]
            if self._must_reset and not v0.reset:
                v0 = v0._replace(reset=True)
                seg[0] = (k0, v0, c0)
            if v0.reset:
                self._reset(U[k0], Y[k0])
            # the monitor's rows: held samples filling the gaps (as offer() steps them), then
            # each accepted sample; `booked` is the row of each accepted sample
            rows_u, rows_y, rows_t, booked = [], [], [], []
            settle: list[bool] = []     # whether a sample starts a hold-off, as in offer()
            for i, (k, v, _) in enumerate(seg):
                if i == 0 and v0.reset:
                    settle.append(True)
                else:
                    fills = self._fill(v.t_ns, U[k], Y[k])
                    for t_fill, u_fill, y_fill in fills:
                        rows_u.append(u_fill)
                        rows_y.append(y_fill)
                        rows_t.append(t_fill)
                    settle.append(bool(fills or v.missing))
                booked.append(len(rows_t))
                rows_u.append(U[k])
                rows_y.append(Y[k])
                rows_t.append(v.t_ns)
                self._held = (v.t_ns, U[k], Y[k])
            batch = self.monitor.run_batch(np.array(rows_t, dtype=np.int64) * 1e-9, np.array(rows_u), np.array(rows_y))
            bad = self._diverged_rows(batch, booked, U[[k for k, _, _ in seg]], Y[[k for k, _, _ in seg]])
            n = len(seg) if bad is None else bad + 1
            for i in range(n):
                if settle[i]:
                    self._hold_off(seg[i][1].t_ns)
                o = self._book(seg[i][1], _Row(batch, booked[i]), seg[i][2])
                out.append(self._book_divergence(o, seg[i][2]) if i == bad else o)
            # after a divergence the rest of the stretch starts again from a reset, as
            # offer() does for the sample after it
            seg = seg[n:]
        return out

    def _diverged_rows(self, batch, booked: list[int], U, Y) -> int | None:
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
            if not all(self._armed) and t is not None and not self._settling(t):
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
                tuple(self._armed), bool(getattr(s, "valid", True)), bool(getattr(s, "plausible", True)))

    def _settling(self, stamp: int) -> bool:
        """Whether detection is held off at ``stamp`` (after a gap or a re-initialisation)."""
        return self._settle_until is not None and stamp < self._settle_until

    def _hold_off(self, t_ns: int) -> None:
        # the monitor's own transient after a gap or a (re-)initialisation must not raise
        # a sensor-fault ERROR: detection is held off for `settle_s` of stamp time
        if self.settle_ns > 0:
            self._settle_until = t_ns + self.settle_ns
            self._armed = [False] * len(self.channels)

    def _rearm(self, step: Any) -> None:
        # fresh evidence after a hold-off (see __init__): the statistic above its threshold on
        # a sample past the hold-off, or the channel no longer at ERROR
        ev = np.asarray(step.evaluation, float)
        th = np.asarray(step.threshold, float)
        lv = np.asarray(step.level)
        for j in range(len(self._armed)):
            if not self._armed[j] and (not ev[j] <= th[j] or lv[j] < ERROR):
                self._armed[j] = True

    def compose(self, stamp: int, counters: tuple | None = None) -> list[StatusRecord]:
        """The statuses for ``stamp`` from the current state (one record per channel);
        ``counters`` overrides the current :meth:`counters`."""
        s = self._last_step
        c = list(self.counters() if counters is None else counters)
        c[-1] += self.guard.counts["diverged"]
        counters = [(k, str(v)) for k, v in zip(COUNTER_KEYS, c)]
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
                if (settling or not self._armed[j]) and lvl >= ERROR:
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
            records.append(StatusRecord(self._names[j], self.hardware_id, lvl, msg, values + counters))
        return records
