"""``/diagnostics`` composition for the observer node (ARCHITECTURE.md "Conventions").

One ``diagnostic_msgs/DiagnosticStatus`` per monitored fault channel:

* ``level`` — ``OK`` (0) / ``WARN`` (1) / ``ERROR`` (2) from the monitor's per-channel
  level (CONTRACTS.md "Monitor": ``MonitorStep.level``), raised to at least ``WARN`` while
  the input has recently been rejected or re-initialised (the reason is in ``message``),
  and ``STALE`` (3) when no input has arrived for longer than the stale timeout;
* ``values`` — ``residual``, ``evaluation``, ``threshold``, ``fault_estimate`` (in topic
  units, the unit in brackets in the key), ``detected``, ``isolated``, and the input
  bookkeeping counters (``accepted``, ``rejected``, ``gaps``, ``missing_samples``).

Records are plain data (:class:`StatusRecord`) so that the live node and the offline replay
compose byte-identical statuses; :func:`to_msg` / :func:`from_msg` convert to and from the
message classes of whichever backend is in use.  Time is the stamp of the sample the status
describes (never the wall clock); a STALE status carries the last input stamp advanced by
the silence measured on the node's clock (:class:`StaleTracker`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "StatusRecord", "format_value",
           "to_msg", "from_msg", "StaleTracker"]

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def format_value(v: Any) -> str:
    """Deterministic text for a KeyValue value (``repr``-exact floats are not needed by a
    reader; 9 significant digits keep live and replay identical and short)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.9g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(format_value(x) for x in v) + "]"
    return str(v)


@dataclass
class StatusRecord:
    """Backend-free ``DiagnosticStatus``."""

    name: str
    hardware_id: str
    level: int
    message: str
    values: list[tuple[str, str]] = field(default_factory=list)

    def value(self, key: str) -> str | None:
        for k, v in self.values:
            if k == key:
                return v
        return None


def to_msg(records: Sequence[StatusRecord], stamp: tuple[int, int], msgs: Any) -> Any:
    """Build a ``DiagnosticArray`` with ``msgs.diagnostic_msgs`` classes (runtime messages).

    ``level`` is a ``byte`` in ROS 2; both the rclpy classes and the DDS runtime classes take
    ``bytes([level])`` or an int depending on the backend, so we try int first.
    """
    dm = msgs.diagnostic_msgs
    arr = dm.DiagnosticArray()
    arr.header.stamp.sec, arr.header.stamp.nanosec = int(stamp[0]), int(stamp[1])
    statuses = []
    for r in records:
        st = dm.DiagnosticStatus()
        st.level = _level_field(st, r.level)
        st.name = r.name
        st.message = r.message
        st.hardware_id = r.hardware_id
        st.values = [dm.KeyValue(key=k, value=v) for k, v in r.values]
        statuses.append(st)
    arr.status = statuses
    return arr


def _level_field(st: Any, level: int) -> Any:
    cur = getattr(st, "level", 0)
    if isinstance(cur, (bytes, bytearray)):
        return bytes([level])
    return level


def _level_int(level: Any) -> int:
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def from_msg(arr: Any) -> tuple[int, list[StatusRecord]]:
    """``DiagnosticArray`` → ``(stamp_ns, records)`` (evaluation, tests)."""
    stamp = int(arr.header.stamp.sec) * 1_000_000_000 + int(arr.header.stamp.nanosec)
    out = []
    for st in arr.status:
        out.append(StatusRecord(st.name, st.hardware_id, _level_int(st.level), st.message,
                                [(kv.key, kv.value) for kv in st.values]))
    return stamp, out


class StaleTracker:
    """Silence detection on the node's monotonic clock.

    The observer never *computes* with the wall clock, but "the input has been silent for
    1 s" can only be seen on a clock that runs while nothing arrives.  ``note(stamp_ns)`` is
    called on every received message; ``silent_for()`` is the monotonic time since then;
    ``stale_stamp_ns()`` is the last input stamp plus that silence, so STALE statuses are
    stamped on the input's own time base and keep increasing.

    Parameters
    ----------
    timeout_s : float
        Silence after which the channels are STALE (``> 0``).
    clock : callable, optional
        Monotonic seconds (default ``time.monotonic``); tests inject a fake clock.
    """

    def __init__(self, timeout_s: float, clock=time.monotonic):
        if not (isinstance(timeout_s, (int, float)) and timeout_s > 0):
            raise ValueError(f"StaleTracker: `timeout_s` = {timeout_s!r}: must be a number > 0")
        self.timeout_s = float(timeout_s)
        self._clock = clock
        self._last_rx: float | None = None
        self._last_stamp_ns: int | None = None
        self._started = clock()

    def note(self, stamp_ns: int | None) -> None:
        self._last_rx = self._clock()
        if stamp_ns is not None:
            self._last_stamp_ns = int(stamp_ns)

    def silent_for(self) -> float:
        ref = self._last_rx if self._last_rx is not None else self._started
        return self._clock() - ref

    def is_stale(self) -> bool:
        return self.silent_for() > self.timeout_s

    @property
    def ever_received(self) -> bool:
        return self._last_rx is not None

    def stale_stamp_ns(self) -> int:
        base = self._last_stamp_ns if self._last_stamp_ns is not None else 0
        return base + int(round(self.silent_for() * 1e9))


def stale_records(records: Iterable[StatusRecord], silent_for: float, timeout_s: float,
                  ever_received: bool) -> list[StatusRecord]:
    """Copies of the last records with level STALE and the silence in the message."""
    out = []
    why = (f"no input for {silent_for:.3f} s (timeout {timeout_s:g} s)" if ever_received
           else f"no input received yet ({silent_for:.3f} s, timeout {timeout_s:g} s)")
    for r in records:
        vals = [(k, v) for k, v in r.values if k != "silent_for_s"]
        vals.append(("silent_for_s", format_value(float(silent_for))))
        out.append(StatusRecord(r.name, r.hardware_id, STALE, "STALE: " + why, vals))
    return out


__all__.append("stale_records")


def to_cdr(records: Sequence[StatusRecord], stamp_ns: int, frame_id: str = "") -> bytes:
    """CDR bytes of the ``DiagnosticArray`` of ``records`` (what :func:`to_msg` serialises to,
    byte for byte, ~6× faster: the observer publishes and the replay writes these)."""
    from fdi_monitor.nodes.fastcdr import encode_diagnostic_array

    return encode_diagnostic_array(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, frame_id,
                                   [(r.level, r.name, r.message, r.hardware_id, r.values) for r in records])


__all__.append("to_cdr")


class StatusFrame:
    """The statuses of one publication, as the observer core composes them: per channel a
    level, a message and its own value texts, then the shared counters (value texts as UTF-8
    bytes: the encoder's input; :meth:`records` decodes them).

    Two views of the same content: :meth:`records` (``StatusRecord`` list, built on first
    use) and :meth:`to_cdr` (the ``DiagnosticArray`` bytes, encoded straight from the parts
    by a :class:`~fdi_monitor.nodes.fastcdr.StatusArrayEncoder`).  The live node publishes
    the bytes and the replay writes them, so both go through the same encoder; that
    ``to_cdr(frame.records(), stamp) == frame.to_cdr(stamp)`` is tested.
    """

    __slots__ = ("encoder", "_rows", "shared_keys", "_shared_texts", "_records", "_make")

    def __init__(self, encoder, rows, shared_keys: tuple, shared_texts):
        self.encoder = encoder
        self._rows = rows                 # [(level, message, keys, texts)] per channel
        self.shared_keys = shared_keys
        self._shared_texts = shared_texts
        self._records: list[StatusRecord] | None = None
        self._make = None

    @classmethod
    def deferred(cls, encoder, shared_keys: tuple, make, args: tuple) -> "StatusFrame":
        """A frame whose ``rows`` and ``shared_texts`` are ``make(*args)`` (a pair), built on
        first use: the observer's fast lane encodes its bytes directly and keeps the frame
        only as the record of what it published (usually never read)."""
        frame = cls.__new__(cls)
        frame.encoder = encoder
        frame._rows = frame._shared_texts = frame._records = None
        frame.shared_keys = shared_keys
        frame._make = (make, args)
        return frame

    def _build(self) -> None:
        make, args = self._make
        self._rows, self._shared_texts = make(*args)
        self._make = None

    @property
    def rows(self) -> list:
        if self._make is not None:
            self._build()
        return self._rows

    @property
    def shared_texts(self):
        if self._make is not None:
            self._build()
        return self._shared_texts

    def records(self) -> list[StatusRecord]:
        if self._records is None:
            shared = [(k, t.decode("utf-8")) for k, t in zip(self.shared_keys, self.shared_texts)]
            enc = self.encoder
            self._records = [StatusRecord(name, enc.hardware_id, level, message,
                                          [(k, t.decode("utf-8")) for k, t in zip(keys, texts)] + shared)
                             for name, (level, message, keys, texts) in zip(enc.names, self.rows)]
        return self._records

    def to_cdr(self, stamp_ns: int) -> bytes:
        return self.encoder.encode(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, self.rows,
                                   self.shared_keys, self.shared_texts)


__all__.append("StatusFrame")
