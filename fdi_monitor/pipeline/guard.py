"""The input guard: stamp and content checks of the paired samples, with their counters.

Every problem is *counted* (:attr:`InputGuard.counts`) and turned into a :class:`Verdict`
that the core reports (WARN with the reason) and handles so that no estimate is silently
wrong; docs/reliability.md lists every case.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

__all__ = ["Verdict", "InputGuard", "PROBLEM_KINDS"]

PROBLEM_KINDS = ("non_finite", "wrong_length", "missing_field", "not_a_number", "wrong_type",
                 "malformed", "duplicate", "out_of_order", "gap", "reinitialised", "unpaired",
                 "overload", "time_jump", "resynchronised", "diverged")
"""Every counted kind of input problem (and of note: ``gap``, ``reinitialised``,
``resynchronised``, ``diverged``)."""


class Verdict(NamedTuple):
    """What the guard decided about one received sample (a named tuple: one per sample)."""

    t_ns: int | None
    accepted: bool
    reset: bool = False          # re-initialise the monitor from this sample
    kind: str | None = None      # problem kind (rejected) or note ("gap", "reinitialised", ...)
    detail: str = ""
    channels: tuple[int, ...] = ()   # affected fault channels; () = all
    missing: int = 0             # samples missing just before this one


class InputGuard:
    """Stamp and content checks for a stream with a nominal sample time.

    Parameters
    ----------
    sample_time : float
        Nominal sample time ``T_s`` in seconds, ``> 0``.
    max_gap_samples : int
        A gap of more missing samples than this since the last *accepted* sample
        re-initialises the observer, ``≥ 0``.
    jitter : float
        A stamp step up to ``(1 + jitter)·T_s`` is not a gap, ``0 ≤ jitter < 1``.
    time_jump_s : float
        A stamp step larger than this, forward or back, is a time jump, ``> 0``.
    resync_samples : int
        Consistent samples on a new time base after which the guard follows it, ``≥ 1``.

    Raises
    ------
    ValueError
        A parameter is out of range (the message names it).

    Notes
    -----
    A new time base is not followed at once: a single stray stamp (a clock glitch, a
    corrupt header, a repeated message) must not move it.  A sample stamped before the last
    one (``duplicate``, ``out_of_order``) or more than ``time_jump_s`` after it
    (``time_jump``) is rejected, unless it completes ``resync_samples`` such samples in a
    row, each after the previous one by less than ``time_jump_s``: the time base then moves
    to them and that sample is accepted with a re-initialisation (``resynchronised``).  A
    sample consistent with the current base in the meantime discards the candidates.  So a
    restarted publisher (stamps back to 0) or a bag played in a loop costs
    ``resync_samples − 1`` samples, never the node.
    """

    def __init__(self, sample_time: float, max_gap_samples: int = 50, jitter: float = 0.5,
                 time_jump_s: float = 10.0, resync_samples: int = 3):
        if not (isinstance(sample_time, (int, float)) and sample_time > 0):
            raise ValueError(f"InputGuard: `sample_time` = {sample_time!r}: must be a number > 0")
        if not (isinstance(max_gap_samples, (int, np.integer)) and max_gap_samples >= 0):
            raise ValueError(f"InputGuard: `max_gap_samples` = {max_gap_samples!r}: must be an int ≥ 0")
        if not (0 <= jitter < 1):
            raise ValueError(f"InputGuard: `jitter` = {jitter!r}: must be in [0, 1)")
        if not (isinstance(time_jump_s, (int, float)) and time_jump_s > 0):
            raise ValueError(f"InputGuard: `time_jump_s` = {time_jump_s!r}: must be a number > 0")
        if not (isinstance(resync_samples, (int, np.integer)) and resync_samples >= 1):
            raise ValueError(f"InputGuard: `resync_samples` = {resync_samples!r}: must be an int ≥ 1")
        self.ts_ns = int(round(sample_time * 1e9))
        self.max_gap = int(max_gap_samples)
        self.jitter = float(jitter)
        self.jump_ns = int(round(time_jump_s * 1e9))
        self.resync = int(resync_samples)
        self.counts: dict[str, int] = {k: 0 for k in PROBLEM_KINDS}
        self.counts.update(received=0, accepted=0, rejected=0, missing_samples=0)
        self._last_rx: int | None = None
        self._last_acc: int | None = None
        self._candidates: list[int] = []

    def _missing(self, t_ns: int, ref: int | None) -> int:
        if ref is None:
            return 0
        dt = t_ns - ref
        if dt <= (1.0 + self.jitter) * self.ts_ns:
            return 0
        return max(0, int(round(dt / self.ts_ns)) - 1)

    def _reject(self, t_ns: int | None, kind: str, detail: str, channels=(), missing: int = 0) -> Verdict:
        c = self.counts
        c[kind] += 1
        c["rejected"] += 1
        return Verdict(t_ns, False, kind=kind, detail=detail, channels=tuple(channels), missing=missing)

    def _off_base(self, t_ns: int, kind: str, detail: str, problem: str | None = None,
                  problem_detail: str = "", channels: Sequence[int] = ()) -> Verdict:
        """A sample off the current time base (a step back, or forward by more than the
        jump limit): rejected as ``kind`` unless it completes ``resync_samples`` consistent
        ones, which moves the time base to them.  A sample whose content is bad
        (``problem``) counts towards the new base by its stamp but is never the one that
        moves it (the monitor would be re-initialised from it): it is rejected as
        ``problem`` and the next good consistent sample moves the base."""
        cand = self._candidates
        if not (cand and 0 < t_ns - cand[-1] <= self.jump_ns):
            cand.clear()
        cand.append(t_ns)
        if len(cand) < self.resync:
            return self._reject(t_ns, kind, detail)
        if problem is not None:
            return self._reject(t_ns, problem, problem_detail, channels)
        cand.clear()
        jump = (t_ns - self._last_rx) * 1e-9
        self._last_rx = t_ns
        self._last_acc = t_ns
        c = self.counts
        c["resynchronised"] += 1
        c["accepted"] += 1
        return Verdict(t_ns, True, reset=True, kind="resynchronised",
                       detail=f"time base moved by {jump:+.3f} s: resynchronised after {self.resync} "
                              "consistent samples, observer re-initialised")

    def accept_run(self, t_ns: np.ndarray) -> int:
        """Judge the leading samples of ``t_ns`` (stamps of samples without a problem) that
        :meth:`check` would accept without any note, all at once.

        Returns how many there are (``n``): each of ``t_ns[:n]`` is on the time base, after
        its predecessor by at most ``(1 + jitter)·T_s`` (no gap), and not the first sample
        nor after more than ``max_gap_samples`` since the last accepted one.  The counters
        and the state are then what ``n`` calls of :meth:`check` leave (each would have
        returned ``Verdict(t, True)``); the rest of ``t_ns`` is not looked at.  The batch
        path of the observer core judges clean stretches of a recording this way.
        """
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        if self._last_rx is None or self._last_acc is None or not t.size:
            return 0
        if self._missing(int(t[0]), self._last_acc) > self.max_gap:
            return 0
        d = np.diff(t, prepend=np.int64(self._last_rx))
        # the same comparisons as check(): d ≤ 1e10 here, so the float compare is exact
        ok = (d > 0) & (d <= self.jump_ns) & (d <= (1.0 + self.jitter) * self.ts_ns)
        n = int(t.size) if ok.all() else int(np.argmin(ok))
        if n:
            c = self.counts
            c["received"] += n
            c["accepted"] += n
            self._last_rx = self._last_acc = int(t[n - 1])
            self._candidates.clear()
        return n

    def check(self, t_ns: int | None, problem: str | None = None, detail: str = "",
              channels: Sequence[int] = ()) -> Verdict:
        """Judge one received sample (``problem`` is the mapping's finding, if any)."""
        c = self.counts
        c["received"] += 1
        if t_ns is None:
            return self._reject(None, problem or "malformed", detail or "message without a usable stamp")
        t_ns = int(t_ns)
        last = self._last_rx
        if last is not None:
            dt = t_ns - last
            if dt > self.jump_ns or -dt > self.jump_ns:
                return self._off_base(t_ns, "time_jump", f"stamp {t_ns * 1e-9:.6f} s jumps {dt * 1e-9:+.3f} s "
                                                         "from the time base", problem, detail, channels)
            if dt <= 0:
                kind = "duplicate" if dt == 0 else "out_of_order"
                what = ("duplicate stamp" if dt == 0 else
                        f"stamp {t_ns * 1e-9:.6f} s before the previous {last * 1e-9:.6f} s")
                return self._off_base(t_ns, kind, what, problem, detail, channels)
            self._candidates.clear()   # consistent with the current time base
        missing = self._missing(t_ns, last)
        if missing:
            c["gap"] += 1
            c["missing_samples"] += missing
        self._last_rx = t_ns
        if problem is not None:
            return self._reject(t_ns, problem, detail, channels, missing)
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
