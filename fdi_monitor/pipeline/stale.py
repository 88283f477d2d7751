"""Silence detection on the node's monotonic clock, per input stream.

The observer never *computes* with the wall clock, but "an input has been silent for 1 s"
can only be seen on a clock that runs while nothing arrives.  STALE statuses are stamped
on the inputs' own time base: the last input stamp plus the silence since it arrived.
"""
from __future__ import annotations

import time
from typing import Callable

__all__ = ["StaleTracker"]


class StaleTracker:
    """When each input stream was last heard from.

    Parameters
    ----------
    timeout_s : float
        Silence after which a stream is stale (``> 0``).
    n_streams : int, optional
        Number of input streams (default 1).
    clock : callable, optional
        Monotonic seconds (default ``time.monotonic``); tests inject a fake clock.

    Raises
    ------
    ValueError
        ``timeout_s`` is not a number > 0, or ``n_streams`` < 1.
    """

    def __init__(self, timeout_s: float, n_streams: int = 1, clock: Callable[[], float] = time.monotonic):
        if not (isinstance(timeout_s, (int, float)) and timeout_s > 0):
            raise ValueError(f"StaleTracker: `timeout_s` = {timeout_s!r}: must be a number > 0")
        if int(n_streams) < 1:
            raise ValueError(f"StaleTracker: `n_streams` = {n_streams!r}: must be ≥ 1")
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self._started = clock()
        self._last_rx: list[float | None] = [None] * int(n_streams)
        self._last_stamp_ns: int | None = None
        self._stamp_rx: float | None = None

    def note(self, stamp_ns: int | None, stream: int = 0) -> None:
        """A message arrived on ``stream`` (``stamp_ns``: its stamp, None if unusable)."""
        now = self._clock()
        self._last_rx[stream] = now
        if stamp_ns is not None:
            self._last_stamp_ns = int(stamp_ns)
            self._stamp_rx = now

    def silent_for(self, stream: int | None = None) -> float:
        """Seconds since ``stream`` (default: any stream) was last heard from."""
        if stream is None:
            heard = [t for t in self._last_rx if t is not None]
            ref = max(heard) if heard else self._started
        else:
            t = self._last_rx[stream]
            ref = t if t is not None else self._started
        return self._clock() - ref

    def silent_streams(self) -> list[int]:
        """The streams silent for longer than the timeout."""
        return [s for s in range(len(self._last_rx)) if self.silent_for(s) > self.timeout_s]

    def is_stale(self) -> bool:
        """Whether some stream is silent for longer than the timeout."""
        return bool(self.silent_streams())

    @property
    def ever_received(self) -> bool:
        return any(t is not None for t in self._last_rx)

    def stale_stamp_ns(self) -> int:
        """The last input stamp plus the time elapsed since it arrived (0 + uptime before
        any stamp): the input's time base, still increasing while nothing arrives."""
        if self._last_stamp_ns is None:
            return int(round((self._clock() - self._started) * 1e9))
        return self._last_stamp_ns + int(round((self._clock() - self._stamp_rx) * 1e9))
