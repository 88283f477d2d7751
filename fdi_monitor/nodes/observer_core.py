"""The observer node's core without any middleware: input checks, bookkeeping, monitor
stepping and diagnostics composition, shared by the live node and the offline replay.

Why one core for both: ARCHITECTURE.md requires that "a live run and its replay give the
same residuals and the same flags, sample for sample".  The live node calls
:meth:`ObserverCore.offer` per received sample (the monitor's ``step`` path); the replay
calls :meth:`ObserverCore.process_batch` on a whole bag (the monitor's ``run_batch`` path
between re-initialisations).  Both go through the same :class:`InputGuard` verdicts and the
same :meth:`ObserverCore._book` bookkeeping, so the statuses are identical records.

Bad input (issue 6): every problem is *counted* (``InputGuard.counts``), *reported* (WARN with
the reason on the affected channels for ``warn_hold_s`` of stamp time, the counters in the
status values) and *handled* so that no estimate is silently wrong:

======================  =====================================================================
problem                 handling
======================  =====================================================================
non-finite value        sample rejected (observer not stepped); WARN on the channel(s)
wrong array length,     sample rejected; WARN on all channels
missing field, wrong
type, malformed bytes
duplicate stamp         sample rejected; WARN on all channels
out-of-order stamp      sample rejected; WARN on all channels
gap ≤ max_gap_samples   sample accepted (observer steps once across the gap); WARN
gap > max_gap_samples   observer and evaluation re-initialised from this sample (warm start);
                        WARN "re-initialised"
======================  =====================================================================
"""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any, NamedTuple, Sequence

import numpy as np

from fdi_monitor.nodes.diagnostics import ERROR, WARN, StatusFrame, StatusRecord
from fdi_monitor.nodes.fastcdr import _LENGTHS, _NUL_PAD, StatusArrayEncoder

__all__ = ["Verdict", "InputGuard", "Outcome", "ObserverCore", "PROBLEM_KINDS"]

PROBLEM_KINDS = ("non_finite", "wrong_length", "missing_field", "not_a_number", "wrong_type",
                 "malformed", "duplicate", "out_of_order", "gap", "reinitialised", "unpaired")
"""Every counted kind of input problem."""


class Verdict(NamedTuple):
    """What the guard decided about one received sample (immutable; a named tuple because
    one is made per sample)."""

    t_ns: int | None
    accepted: bool
    reset: bool = False          # re-initialise the monitor from this sample
    kind: str | None = None      # problem kind (rejected) or note ("gap", "reinitialised")
    detail: str = ""
    channels: tuple[int, ...] = ()   # affected fault channels; () = all
    missing: int = 0             # samples missing just before this one


class InputGuard:
    """Stamp and content checks for a stream with a nominal sample time.

    Parameters
    ----------
    sample_time : float
        Nominal sample time in seconds (the model's ``T_s``), ``> 0``.
    max_gap_samples : int
        A gap of more missing samples than this since the last *accepted* sample
        re-initialises the observer, ``≥ 0``.
    jitter : float
        A stamp step up to ``(1 + jitter)·T_s`` is not a gap (``0 ≤ jitter < 1``).
    """

    def __init__(self, sample_time: float, max_gap_samples: int = 50, jitter: float = 0.5):
        if not (isinstance(sample_time, (int, float)) and sample_time > 0):
            raise ValueError(f"InputGuard: `sample_time` = {sample_time!r}: must be a number > 0")
        if not (isinstance(max_gap_samples, (int, np.integer)) and max_gap_samples >= 0):
            raise ValueError(f"InputGuard: `max_gap_samples` = {max_gap_samples!r}: must be an int ≥ 0")
        if not (0 <= jitter < 1):
            raise ValueError(f"InputGuard: `jitter` = {jitter!r}: must be in [0, 1)")
        self.ts_ns = int(round(sample_time * 1e9))
        self.max_gap = int(max_gap_samples)
        self.jitter = float(jitter)
        self.counts: dict[str, int] = {k: 0 for k in PROBLEM_KINDS}
        self.counts.update(received=0, accepted=0, rejected=0, missing_samples=0)
        self._last_rx: int | None = None
        self._last_acc: int | None = None

    def _missing(self, t_ns: int, ref: int | None) -> int:
        if ref is None:
            return 0
        dt = t_ns - ref
        if dt <= (1.0 + self.jitter) * self.ts_ns:
            return 0
        return max(0, int(round(dt / self.ts_ns)) - 1)

    def check(self, t_ns: int | None, problem: str | None = None, detail: str = "",
              channels: Sequence[int] = ()) -> Verdict:
        """Judge one received sample (``problem`` is the mapping's finding, if any)."""
        c = self.counts
        c["received"] += 1
        if t_ns is None:
            kind = problem or "malformed"
            c[kind] += 1
            c["rejected"] += 1
            return Verdict(None, False, kind=kind, detail=detail or "message without a usable stamp")
        t_ns = int(t_ns)
        if self._last_rx is not None and t_ns <= self._last_rx:
            kind = "duplicate" if t_ns == self._last_rx else "out_of_order"
            c[kind] += 1
            c["rejected"] += 1
            what = ("duplicate stamp" if kind == "duplicate" else
                    f"stamp {t_ns * 1e-9:.6f} s before the previous {self._last_rx * 1e-9:.6f} s")
            return Verdict(t_ns, False, kind=kind, detail=what)
        missing = self._missing(t_ns, self._last_rx)
        if missing:
            c["gap"] += 1
            c["missing_samples"] += missing
        self._last_rx = t_ns
        if problem is not None:
            c[problem] += 1
            c["rejected"] += 1
            return Verdict(t_ns, False, kind=problem, detail=detail, channels=tuple(channels),
                           missing=missing)
        since_acc = self._missing(t_ns, self._last_acc)
        first = self._last_acc is None
        self._last_acc = t_ns
        c["accepted"] += 1
        if first:
            return Verdict(t_ns, True, reset=True, missing=missing)
        if since_acc > self.max_gap:
            c["reinitialised"] += 1
            return Verdict(t_ns, True, reset=True, kind="reinitialised", missing=missing,
                           detail=f"{since_acc} samples ({since_acc * self.ts_ns * 1e-9:.3f} s) "
                                  "without valid input: observer re-initialised")
        if missing:
            return Verdict(t_ns, True, kind="gap", missing=missing,
                           detail=f"gap of {missing} samples before {t_ns * 1e-9:.6f} s")
        return Verdict(t_ns, True)

    def is_next(self, t_ns: int) -> bool:
        """Whether :meth:`check` would give ``t_ns`` a plain accept without looking further:
        exactly one sample time after the last accepted sample, and nothing received since
        (no gap, no re-initialisation, no note)."""
        prev = t_ns - self.ts_ns
        return self._last_acc == prev and self._last_rx == prev

    def accept_next(self, t_ns: int) -> None:
        """The bookkeeping of :meth:`check` for a sample :meth:`is_next` holds for (counters
        and stamps), without making the verdict (the observer node's fast lane)."""
        c = self.counts
        c["received"] += 1
        c["accepted"] += 1
        self._last_rx = self._last_acc = t_ns


class Outcome:
    """Result of one received sample: the guard's verdict, the monitor step (accepted
    samples), and the statuses when a publication is due (``frame``; None otherwise)."""

    __slots__ = ("verdict", "step", "frame", "stamp_ns")

    def __init__(self, verdict: Verdict, step: Any | None = None, frame: StatusFrame | None = None,
                 stamp_ns: int | None = None):
        self.verdict = verdict
        self.step = step                    # MonitorStep-like (accepted samples)
        self.frame = frame                  # due diagnostics, else None
        self.stamp_ns = stamp_ns            # stamp of ``frame`` / ``step``

    @property
    def statuses(self) -> list[StatusRecord] | None:
        """The due statuses as records (None when no publication is due)."""
        return None if self.frame is None else self.frame.records()

    def diagnostics_cdr(self) -> bytes | None:
        """The ``DiagnosticArray`` bytes to publish (None when no publication is due)."""
        return None if self.frame is None else self.frame.to_cdr(self.stamp_ns)


_COUNTER_KEYS = ("accepted", "rejected", "gaps", "missing_samples", "reinitialised")


def _aslist(values: Any) -> list:
    # Python numbers: indexing and formatting them is several times cheaper than numpy scalars
    return values.tolist() if hasattr(values, "tolist") else list(values)


class _Row:
    """One sample of a MonitorBatch, exposing the MonitorStep attribute names."""

    __slots__ = ("_b", "_k")

    def __init__(self, batch: Any, k: int):
        self._b = batch
        self._k = k

    def __getattr__(self, name: str) -> Any:
        v = getattr(self._b, name)
        return v[self._k]


class _LazyStep:
    """The ``MonitorStep`` of a fast-lane sample, made on first attribute access (the fast
    lane itself reads only the stepper's products)."""

    __slots__ = ("_args", "_step")

    def __init__(self, stepper: Any, t: float, obs: np.ndarray, rec: np.ndarray):
        self._args = (stepper, t, obs, rec)
        self._step = None

    def __getattr__(self, name: str) -> Any:
        s = self._step
        if s is None:
            st, t, obs, rec = self._args
            s = self._step = st.monitor_step(t, obs, rec)
        return getattr(s, name)


def _reset_monitor(monitor: Any, u: np.ndarray, y: np.ndarray) -> None:
    # Warm start from the first valid sample (CONTRACTS.md observer protocol: reset(u0, y0)).
    try:
        monitor.reset(u0=u, y0=y)
    except TypeError:
        monitor.reset()


class ObserverCore:
    """Monitor + guard + diagnostics bookkeeping, backend-free.

    Parameters
    ----------
    monitor : FaultMonitor
        ``step(t, u, y)``, ``run_batch(t, U, Y)``, ``reset(u0, y0)`` (``fdi_monitor.monitor``).
    channels : sequence of str
        Fault channel names (one status each).
    sample_time : float
        Nominal sample time (s).
    node_name, hardware_id : str
        Status ``name`` is ``"<node_name>: <channel>"``; ``hardware_id`` identifies the plant.
    output_channel : sequence of int, optional
        For each measured output, the fault channel it belongs to (−1: all).  Default: by index
        when there are as many outputs as channels, else all.
    fault_scale : sequence of float, optional
        Model → topic factor per fault channel for the reported residual/fault values.
    fault_units : sequence of str, optional
        Unit label per channel, shown in the value keys (``"residual [rad/s]"``).
    max_gap_samples, warn_hold_s, diagnostics_period_s : see the node parameters.
    """

    def __init__(self, monitor: Any, channels: Sequence[str], sample_time: float, *,
                 node_name: str = "observer", hardware_id: str = "",
                 n_outputs: int | None = None, output_channel: Sequence[int] | None = None,
                 fault_scale: Sequence[float] | None = None, fault_units: Sequence[str] | None = None,
                 max_gap_samples: int = 50, warn_hold_s: float = 1.0,
                 diagnostics_period_s: float = 0.1):
        self.monitor = monitor
        self.channels = tuple(channels)
        if not self.channels:
            raise ValueError("ObserverCore: `channels` must not be empty")
        nc = len(self.channels)
        if warn_hold_s < 0:
            raise ValueError(f"ObserverCore: `warn_hold_s` = {warn_hold_s}: must be ≥ 0")
        if diagnostics_period_s < 0:
            raise ValueError(f"ObserverCore: `diagnostics_period_s` = {diagnostics_period_s}: must be ≥ 0")
        self.guard = InputGuard(sample_time, max_gap_samples)
        self.node_name = node_name
        self.hardware_id = hardware_id
        n_outputs = nc if n_outputs is None else int(n_outputs)
        if output_channel is None:
            output_channel = list(range(nc)) if n_outputs == nc else [-1] * n_outputs
        self.output_channel = tuple(int(c) for c in output_channel)
        self.fault_scale = np.ones(nc) if fault_scale is None else np.asarray(fault_scale, float)
        if self.fault_scale.shape != (nc,):
            raise ValueError(f"ObserverCore: `fault_scale` has shape {self.fault_scale.shape}, "
                             f"expected ({nc},)")
        units = list(fault_units) if fault_units is not None else [""] * nc
        if len(units) != nc:
            raise ValueError(f"ObserverCore: `fault_units` has {len(units)} entries, expected {nc}")
        suffix = [f" [{u}]" if u else "" for u in units]
        # per channel: its value keys (with and without the residual, which is only reported
        # when there is one output per channel), and the model → topic factor as a float
        own = ("evaluation", "threshold", "fault_estimate")
        self._keys_plain = [tuple(k + sfx for k in own) + ("detected", "isolated") for sfx in suffix]
        self._keys_res = [("residual" + sfx,) + keys for sfx, keys in zip(suffix, self._keys_plain)]
        self._scale = [float(v) for v in self.fault_scale]
        self._encoder = StatusArrayEncoder([f"{node_name}: {ch}" for ch in self.channels], hardware_id)
        self.warn_hold_ns = int(round(warn_hold_s * 1e9))
        self.period_ns = int(round(diagnostics_period_s * 1e9))
        # bookkeeping state (identical in live and batch use)
        self._warn: list[tuple[int, str, str] | None] = [None] * nc   # (until_ns, kind, detail)
        self._warn_active = False      # some entry of _warn may be set (else all are None)
        self._no_warn = (None,) * nc
        self._last_step: Any | None = None
        self._step_view: tuple | None = None   # (level, detected, isolated) of _last_step
        self._last_pub_ns: int | None = None
        self._last_signature: tuple | None = None
        self._last_stamp: int | None = None
        self.last_frame: StatusFrame | None = None
        self._flat = None              # FlatStepper of the fast lane (enable_flat), else None

    @property
    def last_statuses(self) -> list[StatusRecord] | None:
        """The statuses last due for publication (records)."""
        return None if self.last_frame is None else self.last_frame.records()

    # ------------------------------------------------------------------ live path
    def offer(self, t_ns: int | None, u: np.ndarray | None, y: np.ndarray | None,
              problem: str | None = None, detail: str = "",
              bad_outputs: Sequence[int] = ()) -> Outcome:
        """One received sample (values in model units) → verdict, monitor step, statuses."""
        verdict = self.guard.check(t_ns, problem, detail, self._channels_of(bad_outputs))
        step = None
        if verdict.accepted:
            t = verdict.t_ns * 1e-9
            if verdict.reset:
                _reset_monitor(self.monitor, u, y)
            step = self.monitor.step(t, u, y)
        return self._book(verdict, step)

    # ------------------------------------------------------------------ fast lane
    def flat_products(self, n_residual: int) -> list[tuple[str, int, float]]:
        """The numbers the status texts of :meth:`_compose` format, as
        ``FlatStepper`` products (per channel: residual when there is one per channel,
        evaluation, threshold, fault estimate, each times the channel's topic factor)."""
        out = []
        for j in range(len(self.channels)):
            sc = self._scale[j]
            if n_residual == len(self.channels):
                out.append(("residual", j, sc))
            out += [("evaluation", j, sc), ("threshold", j, sc), ("fault_estimate", j, sc)]
        return out

    def enable_flat(self, stepper: Any, offset: int, n_residual: int) -> None:
        """Use ``stepper`` (a ``FlatStepper`` of the monitor whose products from ``offset``
        on are :meth:`flat_products`) for :meth:`offer_flat`."""
        self._flat = stepper
        self._flat_off = offset
        n_text = len(self.flat_products(n_residual))
        self._flat_end = offset + n_text
        self._flat_res = n_residual == len(self.channels)
        # one formatting operation for every number of a frame: the texts of b"%.9g" % v
        # (format_value's), separated by a byte no such text contains
        self._flat_fmt = b" ".join([b"%.9g"] * n_text)
        self._flat_codes: dict[float, tuple] = {}
        self._flat_blocks: dict[tuple, tuple] = {}
        self._flat_acc_key = self._encoder._aligned_keys(_COUNTER_KEYS[:1])[0]

    def can_offer_flat(self, t_ns: int) -> bool:
        """Whether :meth:`offer_flat` applies to a sample stamped ``t_ns``: the sample just
        after the last accepted one with nothing since (no gap, no rejected sample between,
        not the first), and no channel warning (the guard verdict is then a plain accept
        and the statuses have no input-problem part)."""
        return self._flat is not None and not self._warn_active and self.guard.is_next(t_ns)

    def offer_flat(self, t_ns: int) -> tuple[bytes | None, list]:
        """:meth:`offer` of a valid sample (values already in the stepper's ``u``, ``y``) for
        which :meth:`can_offer_flat` holds → ``(diagnostics bytes or None, products)``.

        Updates exactly the state :meth:`offer` would (guard counters and stamps, the last
        step, signature, publication time, last frame) and produces the same bytes, with a
        fraction of the Python work: the monitor through its ``FlatStepper``, the statuses
        of one detection state looked up (levels, messages, flags, heads), the numbers
        formatted in one operation and encoded by ``StatusArrayEncoder.encode_plan``; the
        ``MonitorStep`` and the frame's records are made only if something reads them."""
        g = self.guard
        g.accept_next(t_ns)
        c = g.counts
        self._last_stamp = t_ns        # the guard's stamps only increase: t_ns is the latest
        fl = self._flat
        obs, rec, vals = fl.step()
        self._last_step = _LazyStep(fl, t_ns * 1e-9, obs, rec)
        ent = self._flat_codes.get(vals[-1])
        if ent is None:
            ent = self._flat_state(vals[-1])
        sig, view, plan, msgs = ent
        self._step_view = view
        last = self._last_pub_ns
        if not (last is None or sig != self._last_signature or t_ns - last >= self.period_ns):
            return None, vals
        texts = (self._flat_fmt % tuple(vals[self._flat_off:self._flat_end])).split(b" ")
        rest = (c["rejected"], c["gap"], c["missing_samples"], c["reinitialised"])
        blk = self._flat_blocks.get(rest)
        if blk is None:
            blk = self._flat_block(rest)
        rest_texts, rest_bytes, block_end = blk
        acc = b"%d" % c["accepted"]
        n = len(acc)
        block = b"".join((self._flat_acc_key, _LENGTHS[n], acc, _NUL_PAD[n & 3], rest_bytes))
        data = self._encoder.encode_plan(t_ns // 1_000_000_000, t_ns % 1_000_000_000, plan, texts,
                                         block, block_end)
        self._last_pub_ns = t_ns
        self._last_signature = sig
        self.last_frame = StatusFrame.deferred(self._encoder, _COUNTER_KEYS, self._flat_rows,
                                               (msgs, texts, acc, rest_texts))
        return data, vals

    def _flat_state(self, code: float) -> tuple:
        """What the statuses depend on besides the numbers, for one level code
        (``Σ_j level_j 3^j``; levels determine detections, hence the isolation):
        ``(signature, view, encoder plan, per-row (level, message, keys, fixed texts))`` —
        the values :meth:`_signature`, :meth:`_view` and :meth:`_compose` derive from a step."""
        nc = len(self.channels)
        c = int(code)
        level = []
        for _ in range(nc):
            level.append(c % 3)
            c //= 3
        detected = [lv == 2 for lv in level]
        pat = sum(1 << j for j, d in enumerate(detected) if d and j < 63)
        iso = self.monitor.isolator
        isolated = tuple(_isolated_names(SimpleNamespace(isolated=list(iso._iso_lists[pat])), self.channels))
        view = (level, detected, isolated)
        sig = (tuple(level), tuple(detected), isolated, self._no_warn)
        rows = []
        for j, ch in enumerate(self.channels):
            lvl = level[j]
            is_isolated = ch in isolated
            msg = _status_message(lvl, is_isolated)
            keys = self._keys_res[j] if self._flat_res else self._keys_plain[j]
            fixed = (b"true" if detected[j] else b"false", b"true" if is_isolated else b"false")
            rows.append((lvl, msg, keys, fixed))
        plan = self._encoder.row_plan([(lvl, msg, keys, len(keys) - 2, fixed)
                                       for lvl, msg, keys, fixed in rows], len(_COUNTER_KEYS))
        ent = (sig, view, plan, tuple(rows))
        if len(self._flat_codes) < 4096:
            self._flat_codes[code] = ent
        return ent

    def _flat_block(self, rest: tuple) -> tuple:
        """``(texts, bytes, m)`` of the counters after ``accepted`` (they change only on
        problems): their texts, their encoding ending the shared block, the position modulo
        4 after them."""
        texts = tuple(b"%d" % v for v in rest)
        enc = self._encoder
        # the counters block with a one-digit `accepted`, minus that value's encoding
        # (keys are 4-aligned, so the rest does not depend on what precedes it)
        full, m = enc.shared_block(_COUNTER_KEYS, (b"0",) + texts)
        head = self._flat_acc_key + _LENGTHS[1] + b"0" + _NUL_PAD[1]
        ent = (texts, full[len(head):], m)
        if len(self._flat_blocks) < 256:
            self._flat_blocks[rest] = ent
        return ent

    def _flat_rows(self, msgs: tuple, texts: list, acc: bytes, rest_texts: tuple) -> tuple:
        # the rows and counters of a fast-lane frame, as _compose makes them
        k = len(texts) // len(msgs)
        rows = [(lvl, msg, keys, texts[j * k:(j + 1) * k] + list(fixed))
                for j, (lvl, msg, keys, fixed) in enumerate(msgs)]
        return rows, (acc,) + rest_texts

    def note_problem(self, kind: str, detail: str) -> Outcome:
        """A problem seen outside the data (e.g. a wrong-type publisher in the graph, whose
        messages cannot arrive): counted under ``kind`` and reported (WARN) without
        counting a received or rejected sample."""
        self.guard.counts[kind] = self.guard.counts.get(kind, 0) + 1
        return self._book(Verdict(None, False, kind=kind, detail=detail), None)

    # ------------------------------------------------------------------ batch path
    def process_batch(self, t_ns: Sequence[int | None], U: np.ndarray, Y: np.ndarray,
                      problems: Sequence[tuple[str | None, str, Sequence[int]]] | None = None
                      ) -> list[Outcome]:
        """Many samples at once: guard verdicts first, then the monitor's ``run_batch`` over
        each stretch between re-initialisations, then the same bookkeeping as :meth:`offer`,
        sample by sample.  Continues from the current state, so a recording can be given
        whole (replay) or in consecutive pieces (the live node's backlog micro-batches);
        either way the numbers are those of the ``step`` loop (monitor contract)."""
        K = len(t_ns)
        U = np.asarray(U, float)
        Y = np.asarray(Y, float)
        problems = problems if problems is not None else [(None, "", ())] * K
        verdicts, counters = [], []
        for k in range(K):
            verdicts.append(self.guard.check(t_ns[k], problems[k][0], problems[k][1],
                                             self._channels_of(problems[k][2])))
            # the statuses of sample k show the counters as they were after sample k
            counters.append(self._counters())
        acc = [k for k, v in enumerate(verdicts) if v.accepted]
        rows: dict[int, Any] = {}
        seg: list[int] = []

        def flush():
            if not seg:
                return
            idx = np.array(seg)
            # a stretch starts with a re-initialisation (first valid sample, long gap) or
            # continues the current state (incremental use by the live node's micro-batches)
            if verdicts[seg[0]].reset:
                _reset_monitor(self.monitor, U[idx[0]], Y[idx[0]])
            tt = np.array([verdicts[k].t_ns for k in seg], dtype=np.int64) * 1e-9
            batch = self.monitor.run_batch(tt, U[idx], Y[idx])
            for j, k in enumerate(seg):
                rows[k] = _Row(batch, j)

        for k in acc:
            if verdicts[k].reset:
                flush()
                seg = []
            seg.append(k)
        flush()
        return [self._book(verdicts[k], rows.get(k), counters[k]) for k in range(K)]

    # ------------------------------------------------------------------ bookkeeping
    def _channels_of(self, bad_outputs: Sequence[int]) -> tuple[int, ...]:
        if not bad_outputs:
            return ()   # the per-sample common case
        chans = set()
        for j in bad_outputs:
            c = self.output_channel[j] if 0 <= j < len(self.output_channel) else -1
            if c < 0:
                return ()
            chans.add(c)
        return tuple(sorted(chans))

    def _counters(self) -> tuple[bytes, ...]:
        c = self.guard.counts
        return (b"%d" % c["accepted"], b"%d" % c["rejected"], b"%d" % c["gap"],
                b"%d" % c["missing_samples"], b"%d" % c["reinitialised"])

    def _book(self, verdict: Verdict, step: Any | None,
              counters: tuple[bytes, ...] | None = None) -> Outcome:
        stamp = verdict.t_ns if verdict.t_ns is not None else self._last_stamp
        if verdict.t_ns is not None:
            self._last_stamp = max(verdict.t_ns, self._last_stamp or verdict.t_ns)
        new_reason = False
        if verdict.kind is not None and stamp is not None:
            self._warn_active = True
            targets = verdict.channels or range(len(self.channels))
            for c in targets:
                w = self._warn[c]
                # publish at once when a channel *starts* warning or the kind of problem
                # changes; repeats of the same problem only refresh the hold time
                if w is None or stamp > w[0] or w[1] != verdict.kind:
                    new_reason = True
                self._warn[c] = (stamp + self.warn_hold_ns, verdict.kind, verdict.detail)
        if step is not None:
            self._last_step = step
            self._step_view = None
        if stamp is None:
            return Outcome(verdict, step, None, None)
        # what the status texts and flags depend on; the full statuses (string formatting)
        # are composed only when they are due
        sig = self._signature(stamp)
        due = (self._last_pub_ns is None or new_reason or sig != self._last_signature
               or stamp - self._last_pub_ns >= self.period_ns)
        if not due:
            return Outcome(verdict, step, None, stamp)
        frame = self._compose(stamp, counters)
        self._last_pub_ns = stamp
        self._last_signature = sig
        self.last_frame = frame
        return Outcome(verdict, step, frame, stamp)

    def _view(self) -> tuple[list, list, tuple]:
        """``(level, detected, isolated names)`` of the last step, as Python values (once per step)."""
        v = self._step_view
        if v is None:
            s = self._last_step
            v = self._step_view = (_aslist(s.level), _aslist(s.detected),
                                   tuple(_isolated_names(s, self.channels)))
        return v

    def _signature(self, stamp: int) -> tuple:
        if self._warn_active:
            warn = []
            for j, w in enumerate(self._warn):
                if w is not None and stamp > w[0]:
                    self._warn[j] = w = None   # the hold time of this problem is over
                warn.append(None if w is None else w[1])
            warn = tuple(warn)
            # no channel warns any more: skip this loop until the next problem (per-sample cost)
            self._warn_active = warn != self._no_warn
        else:
            warn = self._no_warn
        if self._last_step is None:
            return (None, warn)
        level, detected, isolated = self._view()
        return (tuple(level), tuple(detected), isolated, warn)

    def compose_records(self, stamp: int) -> list[StatusRecord]:
        """The statuses for ``stamp`` from the current state, as records (STALE reports)."""
        return self._compose(stamp).records()

    def _compose(self, stamp: int, counters: tuple[bytes, ...] | None = None) -> StatusFrame:
        s = self._last_step
        counters = counters if counters is not None else self._counters()
        nc = len(self.channels)
        rows = []
        if s is not None:
            level, detected, isolated = self._view()
            ev, th, fs = _aslist(s.evaluation), _aslist(s.threshold), _aslist(s.fault_estimate)
            res = _aslist(s.residual)
            with_residual = len(res) == nc
        for j, ch in enumerate(self.channels):
            if s is None:
                lvl, msg, keys, texts = WARN, "waiting for valid input", (), []
            else:
                lvl = int(level[j])
                sc = self._scale[j]
                is_isolated = ch in isolated
                # the texts of diagnostics.format_value (9 significant digits, true/false) as
                # UTF-8 bytes, what the encoder needs (b"%.9g" is format(v, ".9g"), cheaper)
                texts = [b"%.9g" % (ev[j] * sc), b"%.9g" % (th[j] * sc), b"%.9g" % (fs[j] * sc),
                         b"true" if detected[j] else b"false", b"true" if is_isolated else b"false"]
                if with_residual:
                    texts.insert(0, b"%.9g" % (res[j] * sc))
                    keys = self._keys_res[j]
                else:
                    keys = self._keys_plain[j]
                msg = _status_message(lvl, is_isolated)
            w = self._warn[j]
            if w is not None and stamp <= w[0]:
                lvl = max(lvl, WARN)
                # constant text per kind (see _book); the detail of the last one is a value
                why = f"input problem: {w[1]}"
                msg = why if (msg == "OK" or s is None) else f"{msg}; {why}"
                keys = keys + ("last_input_problem",)
                texts = texts + [(f"{w[1]}: {w[2]}" if w[2] else w[1]).encode("utf-8")]
            elif w is not None:
                self._warn[j] = None
            rows.append((lvl, msg, keys, texts))
        return StatusFrame(self._encoder, rows, _COUNTER_KEYS, counters)


def _status_message(level: int, isolated: bool) -> str:
    """The status message of a channel from its level (no input problem).

    Constant texts: the numbers are in ``values``, and a message that changed with every
    sample would force a publication at every sample (see ``ObserverCore._book``)."""
    if level >= ERROR:
        return "fault detected and isolated" if isolated else "fault detected"
    if level == WARN:
        return "evaluation above the warning level"
    return "OK"


def _isolated_names(step: Any, channels: Sequence[str]) -> list[str]:
    iso = getattr(step, "isolated", None)
    if iso is None:
        return []
    if type(iso) is list:
        # MonitorStep: a list of fault indices (the per-sample case, no array work)
        n = len(channels)
        try:
            return [channels[i] for i in iso if 0 <= i < n]
        except TypeError:
            pass   # names or other items: the general path below
    arr = np.asarray(iso)
    if arr.dtype == bool and arr.shape == (len(channels),):
        return [c for c, b in zip(channels, arr) if b]
    names = []
    for i in np.atleast_1d(arr).tolist():
        if isinstance(i, str):
            names.append(i)
        elif isinstance(i, (int, np.integer)) and 0 <= int(i) < len(channels):
            names.append(channels[int(i)])
    return names
