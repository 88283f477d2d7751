"""Publishers, subscriptions and timers of the DDS backend's nodes.

A :class:`Publisher` is one Cyclone DDS writer on ``rt/<topic>``; a :class:`Subscription`
is one reader whose samples the executor takes and hands to the callback, as messages or
(``raw=True``) as the CDR bytes received; a :class:`Timer` is a period on the steady clock.
Samples are XCDR1 (classic CDR) with the 4-byte encapsulation header, as every ROS 2 RMW
puts them on the wire.  What a subscription cannot read (publishers it cannot match, data
DDS dropped) is counted and reported through :class:`ReadProblems` (``docs/runtime.md``,
"What cannot be read").
"""
from __future__ import annotations

import collections
import time

from fdi_monitor.runtime import qos as qos_mod
from fdi_monitor.runtime.dds.graph import gid_of

__all__ = ["Publisher", "Subscription", "Timer", "serialize"]

#: Samples per take: the executor's round-robin unit (see executor.py).
TAKE_MAX = 64


def serialize(msg) -> bytes:
    """XCDR1 bytes (encapsulation header included) of a DDS-backend message."""
    try:
        return msg.serialize(use_version_2=False)
    except Exception:
        # numpy arrays / tuples in sequence fields: Cyclone wants lists; convert and retry
        _listify(msg)
        return msg.serialize(use_version_2=False)


def _listify(msg) -> None:
    for name in msg.__dataclass_fields__:
        value = getattr(msg, name)
        if hasattr(value, "__dataclass_fields__"):
            _listify(value)
        elif hasattr(value, "tolist") and not isinstance(value, (bytes, bytearray)):
            object.__setattr__(msg, name, value.tolist())
        elif isinstance(value, (tuple, list)) or type(value).__name__ == "array":
            items = list(value)
            for item in items:
                if hasattr(item, "__dataclass_fields__"):
                    _listify(item)
            object.__setattr__(msg, name, [float(v) if hasattr(v, "dtype") else v for v in items])


class Publisher:
    """Writes samples on one topic (``publish(msg)``; ``bytes`` = already serialised CDR).

    Created by :meth:`Node.create_publisher`; ``topic_name`` is the resolved ROS name.
    """

    def __init__(self, node, msg_type, topic: str, qos):
        from cyclonedds._clayer import ddspy_write
        from cyclonedds.pub import DataWriter

        self.msg_type = msg_type
        self.topic_name = topic
        self.qos_profile = qos
        self._writer = DataWriter(node.context.participant,
                                  node.context.topic("rt" + topic, msg_type),
                                  qos_mod.to_dds_qos(qos, msg_type.__type_hash__))
        self._write = ddspy_write
        self._ref = self._writer._ref

    def publish(self, msg) -> None:
        """Write one sample.

        Raises
        ------
        TypeError
            ``msg`` is neither this publisher's message class nor bytes.
        ValueError
            Raw bytes without the little-endian XCDR1 encapsulation header.
        RuntimeShutdown
            The publisher (its node, or the runtime) was destroyed.
        """
        if self._writer is None:
            from fdi_monitor.runtime.dds.context import RuntimeShutdown

            raise RuntimeShutdown(f"publish on {self.topic_name}: the publisher was destroyed "
                                  "(runtime shut down)")
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
            if len(data) < 4 or data[:2] != b"\x00\x01":
                raise ValueError(f"publish on {self.topic_name}: raw bytes must be little-endian "
                                 "XCDR1 with the 4-byte encapsulation header 00 01 00 00")
        else:
            if type(msg) is not self.msg_type:
                raise TypeError(f"publish on {self.topic_name}: expected {self.msg_type.__ros_type__}, "
                                f"got {type(msg).__name__}")
            data = serialize(msg)
        if len(data) % 4:
            data = data + b"\0" * (4 - len(data) % 4)  # what DataWriter.write does too
        ret = self._write(self._ref, data)
        if ret < 0:
            from cyclonedds.core import DDSException

            raise DDSException(ret, f"publish on {self.topic_name}")

    def get_subscription_count(self) -> int:
        """Number of matched readers."""
        return len(self._writer.get_matched_subscriptions())

    def wait_for_acknowledgments(self, timeout_sec: float = 5.0) -> bool:
        """Block until every matched reliable reader acknowledged all samples written.

        Returns False on timeout.  Short-lived publishers call it before exiting.
        """
        return bool(self._writer.wait_for_acks(int(timeout_sec * 1e9)))

    def wait_for_all_acked(self, timeout=None) -> bool:
        """rclpy's name of :meth:`wait_for_acknowledgments`; ``timeout`` is a
        :class:`~fdi_monitor.runtime.time.Duration` (None or negative: wait without end)."""
        ns = -1 if timeout is None else int(timeout.nanoseconds)
        return bool(self._writer.wait_for_acks(2**63 - 1 if ns < 0 else ns))

    @property
    def gid(self) -> list:
        return gid_of(self._writer)

    def destroy(self) -> None:
        if self._writer is not None:
            self._writer.__del__()
            self._writer = None


class ReadProblems:
    """What one subscription could not read, collected on DDS threads, reported once each.

    Attributes
    ----------
    events : list of (str, str)
        ``(kind, detail)`` in the order found; ``kind`` is ``"incompatible_qos"``
        (a writer whose QoS or data representation the reader cannot accept),
        ``"wrong_type"`` (a writer of the same topic with another type name),
        ``"incompatible_type"`` (a writer of the same topic and type name whose type
        structure does not match) or
        ``"lost"`` (samples DDS dropped before delivery, e.g. payloads that do not
        deserialise); each distinct ``(kind, detail)`` appears once.
    lost : int
        Samples DDS reported lost or rejected for this reader (cumulative).
    """

    def __init__(self):
        self.events: list = []
        self.lost = 0
        self.recheck = False
        self.reported_gids: set = set()
        self.unexplained: dict = {}
        self._seen: set = set()
        self._pending: collections.deque = collections.deque()

    def add(self, kind: str, detail: str) -> bool:
        """Record ``(kind, detail)`` unless already seen; True if new (thread-safe enough:
        set and deque operations are atomic in CPython)."""
        key = (kind, detail)
        if key in self._seen:
            return False
        self._seen.add(key)
        self.events.append(key)
        self._pending.append(key)
        return True


class Subscription:
    """Delivers samples to ``callback(msg)``; ``raw=True`` delivers the received CDR bytes.

    The raw bytes are exactly the serialised sample Cyclone received (encapsulation header
    included, as rclpy's ``raw=True`` gives); they are taken before any deserialisation, so
    nothing is re-serialised.

    Attributes
    ----------
    incompatible_events : list of (str, str)
        Every publisher this subscription cannot read and why, and data DDS dropped
        (:class:`ReadProblems`); ``lost_count`` the number of samples dropped.
    on_incompatible : callable or None
        ``on_incompatible(kind, detail)``, called once per new entry of
        ``incompatible_events`` in the thread that spins (set it after creation).
    """

    def __init__(self, node, msg_type, topic: str, callback, qos, raw: bool):
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState
        from cyclonedds.sub import DataReader

        from fdi_monitor.runtime.dds.events import reader_listener

        self.msg_type = msg_type
        self.topic_name = topic
        self.callback = callback
        self.qos_profile = qos
        self.raw = bool(raw)
        self.problems = ReadProblems()
        self.on_incompatible = None
        self._context = node.context
        self._dds_topic = "rt" + topic
        self._reader = DataReader(node.context.participant,
                                  node.context.topic(self._dds_topic, msg_type),
                                  qos_mod.to_dds_qos(qos, msg_type.__type_hash__),
                                  listener=reader_listener(self))
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self.condition = ReadCondition(self._reader, SampleState.NotRead | ViewState.Any
                                       | InstanceState.Any)
        self._take = ddspy_take
        self._ref = self._reader._ref
        self._deserialize = msg_type.deserialize
        #: the middleware source timestamp (writer's wall clock, ns) of the oldest sample of
        #: the last take (SampleInfo.source_timestamp); None before the first one
        self.oldest_source_ns: int | None = None

    @property
    def incompatible_events(self) -> list:
        return list(self.problems.events)

    @property
    def lost_count(self) -> int:
        return self.problems.lost

    def take_samples(self, max_samples: int = TAKE_MAX) -> list:
        """Take up to ``max_samples`` valid samples: bytes (raw) or messages.

        A payload that does not deserialise is dropped and counted as ``lost`` (reported
        once), never raised into the executor.
        """
        ret = self._take(self._ref, self._mask, max_samples)
        if isinstance(ret, int):
            from cyclonedds.core import DDSException

            raise DDSException(ret, f"take on {self.topic_name}")
        if ret:
            # samples come out oldest first: the first one says how far behind the reader is
            self.oldest_source_ns = ret[0][1].source_timestamp
        if self.raw:
            return [data for data, info in ret if info.valid_data]
        out = []
        for data, info in ret:
            if info.valid_data:
                try:
                    out.append(self._deserialize(data))
                except Exception as exc:  # noqa: BLE001 - any malformed payload
                    self.problems.lost += 1
                    self.problems.add("lost", f"payload of {len(data)} bytes does not "
                                      f"deserialise as {self.msg_type.__ros_type__}: "
                                      f"{type(exc).__name__}")
        return out

    def deliver_problems(self) -> None:
        """Call ``on_incompatible`` for every problem found since the last call."""
        pending = self.problems._pending
        while pending:
            kind, detail = pending.popleft()
            if self.on_incompatible is not None:
                self.on_incompatible(kind, detail)

    def get_publisher_count(self) -> int:
        """Number of matched writers."""
        return len(self._reader.get_matched_publications())

    @property
    def gid(self) -> list:
        return gid_of(self._reader)

    def destroy(self) -> None:
        if self._reader is not None:
            self.condition.__del__()
            self._reader.__del__()
            self._reader = None


class Timer:
    """Periodic timer on the steady clock; missed periods are skipped (as rcl does).

    Parameters
    ----------
    period_s : float
        Period in seconds (> 0).
    callback : callable
        Called without arguments in the thread that spins.
    """

    def __init__(self, period_s: float, callback):
        if not period_s > 0:
            raise ValueError(f"create_timer: timer_period_sec={period_s!r}, expected > 0")
        self.timer_period_ns = int(round(period_s * 1e9))
        self.callback = callback
        self.next_ns = time.monotonic_ns() + self.timer_period_ns
        self.canceled = False

    def cancel(self) -> None:
        self.canceled = True

    def advance(self, now_ns: int) -> None:
        """Schedule the next call (rcl_timer_call: next + period, skipping missed periods)."""
        self.next_ns += self.timer_period_ns
        if self.next_ns <= now_ns:
            missed = (now_ns - self.next_ns) // self.timer_period_ns + 1
            self.next_ns += missed * self.timer_period_ns

    def destroy(self) -> None:
        self.canceled = True
