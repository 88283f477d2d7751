"""ROS time types of the DDS backend (the rclpy backend uses ``rclpy.time`` itself).

Same names and semantics as ``rclpy.time.Time`` / ``rclpy.duration.Duration`` for the
calls the package uses: ``Time(seconds=, nanoseconds=)``, ``.nanoseconds``,
``.seconds_nanoseconds()``, ``.to_msg()``, ``Time.from_msg(msg)``, ``Time - Time → Duration``,
``Time ± Duration → Time``; and ``Clock().now()``.  A node's clock is a ``ROS_TIME`` clock:
system time, or the last ``/clock`` sample when the node's ``use_sim_time`` is true.
"""
from __future__ import annotations

import time as _time
from functools import total_ordering

__all__ = ["Time", "Duration", "Clock", "ClockType"]


class ClockType:
    ROS_TIME = 1
    SYSTEM_TIME = 2
    STEADY_TIME = 3


def _total_ns(seconds, nanoseconds) -> int:
    seconds = 0 if seconds is None else seconds
    nanoseconds = 0 if nanoseconds is None else int(nanoseconds)
    if isinstance(seconds, int):
        return seconds * 1_000_000_000 + nanoseconds
    return int(round(float(seconds) * 1e9)) + nanoseconds


@total_ordering
class Duration:
    """A signed span of time in integer nanoseconds."""

    __slots__ = ("_ns",)

    def __init__(self, *, seconds=0, nanoseconds=0):
        self._ns = _total_ns(seconds, nanoseconds)

    @property
    def nanoseconds(self) -> int:
        return self._ns

    def to_msg(self):
        from fdi_monitor.runtime.dds_msgs import Duration as DurationMsg

        sec, nsec = divmod(self._ns, 1_000_000_000)
        return DurationMsg(sec=sec, nanosec=nsec)

    @classmethod
    def from_msg(cls, msg) -> "Duration":
        return cls(seconds=int(msg.sec), nanoseconds=int(msg.nanosec))

    def __eq__(self, other):
        return isinstance(other, Duration) and self._ns == other._ns

    def __lt__(self, other):
        if not isinstance(other, Duration):
            return NotImplemented
        return self._ns < other._ns

    def __hash__(self):
        return hash(("Duration", self._ns))

    def __repr__(self):
        return f"Duration(nanoseconds={self._ns})"


@total_ordering
class Time:
    """A point in time: integer nanoseconds since the epoch of its clock."""

    __slots__ = ("_ns", "clock_type")

    def __init__(self, *, seconds=0, nanoseconds=0, clock_type=ClockType.SYSTEM_TIME):
        ns = _total_ns(seconds, nanoseconds)
        if ns < 0:
            raise ValueError(f"Time: seconds={seconds!r}, nanoseconds={nanoseconds!r} is negative")
        self._ns = ns
        self.clock_type = clock_type

    @property
    def nanoseconds(self) -> int:
        return self._ns

    def seconds_nanoseconds(self) -> tuple:
        return divmod(self._ns, 1_000_000_000)

    def to_msg(self):
        from fdi_monitor.runtime.dds_msgs import Time as TimeMsg

        sec, nsec = divmod(self._ns, 1_000_000_000)
        return TimeMsg(sec=sec, nanosec=nsec)

    @classmethod
    def from_msg(cls, msg, clock_type=ClockType.ROS_TIME) -> "Time":
        return cls(seconds=int(msg.sec), nanoseconds=int(msg.nanosec), clock_type=clock_type)

    def __sub__(self, other):
        if isinstance(other, Time):
            return Duration(nanoseconds=self._ns - other._ns)
        if isinstance(other, Duration):
            return Time(nanoseconds=self._ns - other.nanoseconds, clock_type=self.clock_type)
        return NotImplemented

    def __add__(self, other):
        if isinstance(other, Duration):
            return Time(nanoseconds=self._ns + other.nanoseconds, clock_type=self.clock_type)
        return NotImplemented

    __radd__ = __add__

    def __eq__(self, other):
        return isinstance(other, Time) and self._ns == other._ns

    def __lt__(self, other):
        if not isinstance(other, Time):
            return NotImplemented
        return self._ns < other._ns

    def __hash__(self):
        return hash(("Time", self._ns))

    def __repr__(self):
        return f"Time(nanoseconds={self._ns}, clock_type={self.clock_type})"


class Clock:
    """A clock: ``now()`` as a :class:`Time`.

    Parameters
    ----------
    clock_type : int
        ``ClockType.SYSTEM_TIME`` (``time.time_ns()``), ``ClockType.STEADY_TIME``
        (``time.monotonic_ns()``) or ``ClockType.ROS_TIME``: system time, or, once
        :meth:`set_ros_time_override` was called (a node with ``use_sim_time``), the last
        time given there, as rcl's ROS clock with a time source attached.
    """

    def __init__(self, clock_type=ClockType.SYSTEM_TIME):
        if clock_type not in (ClockType.ROS_TIME, ClockType.SYSTEM_TIME, ClockType.STEADY_TIME):
            raise ValueError(f"Clock: clock_type={clock_type!r}, expected a ClockType value")
        self.clock_type = clock_type
        self._override_ns = None

    def set_ros_time_override(self, nanoseconds: int) -> None:
        """Make ``now()`` return ``nanoseconds`` from now on (ROS_TIME clocks only)."""
        if self.clock_type != ClockType.ROS_TIME:
            raise ValueError("set_ros_time_override: only a ROS_TIME clock follows /clock")
        self._override_ns = int(nanoseconds)

    def now(self) -> Time:
        if self._override_ns is not None:
            return Time(nanoseconds=self._override_ns, clock_type=self.clock_type)
        if self.clock_type == ClockType.STEADY_TIME:
            return Time(nanoseconds=_time.monotonic_ns(), clock_type=self.clock_type)
        return Time(nanoseconds=_time.time_ns(), clock_type=self.clock_type)
