"""``/diagnostics`` statuses as plain records, and their conversion to and from messages.

One ``diagnostic_msgs/DiagnosticStatus`` per monitored fault channel:

* ``level`` — ``OK`` (0) / ``WARN`` (1) / ``ERROR`` (2) from the monitor's per-channel
  level (``MonitorStep.level``), raised to at least ``WARN`` while the input has recently
  been rejected or the monitor re-initialised (the reason is in ``message``), and ``STALE``
  (3) when an input stream has been silent for longer than the stale timeout;
* ``values`` — ``residual``, ``evaluation``, ``threshold``, ``fault_estimate`` (topic units,
  the unit in brackets in the key), ``detected``, ``isolated``, and the input bookkeeping
  counters (``accepted``, ``rejected``, ``gaps``, ``missing_samples``, ``reinitialised``).

Records are plain data (:class:`StatusRecord`) so that the live node and the offline replay
compose identical statuses; :func:`to_msg` / :func:`from_msg` convert to and from the
message classes of whichever backend is in use (duck-typed: no backend import here).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "COUNTER_KEYS", "MIDDLEWARE_DROPPED_KEY", "OVERLOAD_DROPPED_KEY",
           "WARN_MESSAGE",
           "NOISE_MESSAGE", "StatusRecord",
           "format_value", "status_message", "stale_records", "to_msg", "from_msg"]

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}

COUNTER_KEYS = ("accepted", "rejected", "gaps", "missing_samples", "reinitialised")
"""The input bookkeeping values every status carries, in this order."""

WARN_MESSAGE = "evaluation above the warning level"
NOISE_MESSAGE = "noise above calibration"
"""The WARN of a noise-adaptive threshold raised by the measured noise (value ``noise_ratio``)."""

MIDDLEWARE_DROPPED_KEY = "dropped_by_middleware"
"""The value after :data:`COUNTER_KEYS` in every status of a live node: how many input
messages the middleware dropped so far (its lost and rejected statuses, a running total)."""

OVERLOAD_DROPPED_KEY = "overload_dropped"
"""The value after :data:`MIDDLEWARE_DROPPED_KEY` in every status of a live node: how many
input messages the node discarded unmonitored because it was more than ``max_input_lag_s``
behind its input (a running total; docs/reliability.md, overload)."""


def format_value(v: Any) -> str:
    """Deterministic text of a KeyValue value: 9 significant digits for floats (identical
    live and in replay, and short), ``true``/``false`` for booleans."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.9g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(format_value(x) for x in v) + "]"
    return str(v)


@dataclass
class StatusRecord:
    """Backend-free ``DiagnosticStatus``: ``values`` is a list of ``(key, text)``."""

    name: str
    hardware_id: str
    level: int
    message: str
    values: list[tuple[str, str]] = field(default_factory=list)

    def value(self, key: str) -> str | None:
        """The text of ``key`` (None when absent)."""
        for k, v in self.values:
            if k == key:
                return v
        return None


def status_message(level: int, isolated: bool) -> str:
    """The message of a channel from its level when the input is fine.

    Constant texts: the numbers are in ``values``, and a message that changed with every
    sample would force a publication at every sample."""
    if level >= ERROR:
        return "fault detected and isolated" if isolated else "fault detected"
    if level == WARN:
        return WARN_MESSAGE
    return "OK"


def stale_records(records: Iterable[StatusRecord], silent_for: float, timeout_s: float,
                  ever_received: bool, streams: str = "") -> list[StatusRecord]:
    """Copies of ``records`` with level STALE and the silence in the message.

    Parameters
    ----------
    records : iterable of StatusRecord
        The statuses as they would be published now.
    silent_for, timeout_s : float
        Seconds of silence (node clock) and the stale timeout.
    ever_received : bool
        Whether any input arrived at all.
    streams : str, optional
        Which input streams are silent (e.g. ``"/imu"``), when not all of them.
    """
    what = f"no input on {streams}" if streams else "no input"
    why = (f"{what} for {silent_for:.3f} s (timeout {timeout_s:g} s)" if ever_received
           else f"no input received yet ({silent_for:.3f} s, timeout {timeout_s:g} s)")
    out = []
    for r in records:
        vals = [(k, v) for k, v in r.values if k != "silent_for_s"]
        vals.append(("silent_for_s", format_value(float(silent_for))))
        out.append(StatusRecord(r.name, r.hardware_id, STALE, "STALE: " + why, vals))
    return out


def to_msg(records: Sequence[StatusRecord], stamp_ns: int, msgs: Any, frame_id: str = "") -> Any:
    """A ``DiagnosticArray`` of ``records`` built with ``msgs.diagnostic_msgs`` classes.

    Parameters
    ----------
    records : sequence of StatusRecord
    stamp_ns : int
        Header stamp (integer nanoseconds).
    msgs : namespace
        The backend's message packages (``runtime.messages()``).
    frame_id : str, optional
    """
    dm = msgs.diagnostic_msgs
    arr = dm.DiagnosticArray()
    arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    arr.header.frame_id = frame_id
    statuses = []
    for r in records:
        st = dm.DiagnosticStatus()
        # ``level`` is a ROS ``byte``: bytes in rclpy's classes, an int in the DDS classes
        st.level = bytes([r.level]) if isinstance(st.level, (bytes, bytearray)) else r.level
        st.name = r.name
        st.message = r.message
        st.hardware_id = r.hardware_id
        st.values = [dm.KeyValue(key=k, value=v) for k, v in r.values]
        statuses.append(st)
    arr.status = statuses
    return arr


def _level_int(level: Any) -> int:
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def from_msg(arr: Any) -> tuple[int, list[StatusRecord]]:
    """``DiagnosticArray`` → ``(stamp_ns, records)``."""
    stamp = int(arr.header.stamp.sec) * 1_000_000_000 + int(arr.header.stamp.nanosec)
    out = [StatusRecord(st.name, st.hardware_id, _level_int(st.level), st.message,
                        [(kv.key, kv.value) for kv in st.values]) for st in arr.status]
    return stamp, out
