"""The Cyclone DDS backend: an rclpy-shaped Node on ROS 2 wire conventions.

One DDS DomainParticipant per process (as rmw_cyclonedds has one per context) holds every
node; nodes announce themselves on ``ros_discovery_info`` (rmw_dds_common
ParticipantEntitiesInfo, 16-byte GIDs as in Jazzy).  Topics are ``rt/<fully qualified
name>`` with the ROS 2 DDS type names; readers and writers use XCDR1 and carry
``typehash=RIHS01_…;`` in USER_DATA.  Callbacks run in the thread that spins (a
single-threaded executor over a DDS WaitSet), never on a DDS thread, as with rclpy's
default executor.
"""
from __future__ import annotations

import enum
import os
import signal
import sys
import threading
import time
import weakref

from fdi_monitor.runtime import dds_msgs, qos as qos_mod, rosargs
from fdi_monitor.runtime.rosargs import ParameterError
from fdi_monitor.runtime.time import Clock, ClockType

__all__ = ["Context", "Node", "Publisher", "Subscription", "Timer", "Parameter", "Executor",
           "Logger", "RuntimeShutdown", "TopicEndpointInfo", "TopicEndpointTypeEnum",
           "discovery_config_xml"]

_LOG_LEVELS = {"debug": 10, "info": 20, "warn": 30, "warning": 30, "error": 40, "fatal": 50,
               "unset": 0}
_LEVEL_NAMES = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "FATAL"}
_MAX_WAIT_SLICE_S = 0.1  # signal handlers run between waits: bounds shutdown latency
_MAX_WAIT_SLICE_NS = int(_MAX_WAIT_SLICE_S * 1e9)


class RuntimeShutdown(RuntimeError):
    """Raised when using the runtime after :func:`fdi_monitor.runtime.shutdown`."""


# ====================================================================== discovery config
def discovery_config_xml(range_: str | None = None) -> str:
    """Cyclone DDS configuration for ``ROS_AUTOMATIC_DISCOVERY_RANGE``.

    ``LOCALHOST`` (also for an unset variable, stricter than Jazzy's SUBNET default, and for
    unknown values, as rcl does): multicast off,
    participant index ``auto`` with ``MaxAutoParticipantIndex`` 32 and a unicast peer on
    127.0.0.1 (rmw_cyclonedds ``check_create_domain``), and, stricter than Jazzy, the
    loopback interface only so no packet leaves the host.  ``SUBNET`` / ``SYSTEM_DEFAULT``:
    Cyclone's default (multicast discovery on the default interface).  ``OFF``: multicast
    off, no peers, a per-process discovery tag.
    """
    value = (range_ if range_ is not None else os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
             ).strip().upper()
    if value == "":
        # Jazzy's rcl defaults to SUBNET when the variable is unset; this package defaults to
        # LOCALHOST on purpose so that nothing leaves the host unless asked for (SUBNET).
        value = "LOCALHOST"
    if value in ("SUBNET", "SYSTEM_DEFAULT"):
        return ""
    if value == "OFF":
        return ("<CycloneDDS><Domain id=\"any\"><General><AllowMulticast>false</AllowMulticast>"
                "<Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces></General>"
                "<Discovery><ParticipantIndex>none</ParticipantIndex>"
                f"<Tag>ros_discovery_off_{os.getpid()}</Tag></Discovery></Domain></CycloneDDS>")
    return ("<CycloneDDS><Domain id=\"any\"><General>"
            "<Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>"
            "<AllowMulticast>false</AllowMulticast></General>"
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
            "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>")


def domain_id_from_env() -> int:
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID={text!r}: expected an integer in [0, 232]") from None
    if not 0 <= value <= 232:
        raise ValueError(f"ROS_DOMAIN_ID={value}: expected an integer in [0, 232]")
    return value


def _gid(entity) -> list:
    return list(entity.get_guid().bytes)


# ====================================================================== logging
class Logger:
    """rcutils-style console logger: ``[INFO] [<epoch s>] [<name>]: message`` on stderr."""

    def __init__(self, name: str, level: int = 20):
        self.name = name
        self._level = level
        self._once: set = set()
        self._last: dict = {}

    def set_level(self, level) -> None:
        self._level = _LOG_LEVELS[level.lower()] if isinstance(level, str) else int(level)

    def get_effective_level(self) -> int:
        return self._level

    def get_child(self, suffix: str) -> "Logger":
        return Logger(f"{self.name}.{suffix}", self._level)

    def is_enabled_for(self, level) -> bool:
        return (_LOG_LEVELS[level] if isinstance(level, str) else level) >= self._level

    def _log(self, level: int, message, once=False, throttle_duration_sec=None, skip_first=False,
             **_ignored) -> bool:
        if level < self._level:
            return False
        key = sys._getframe(2).f_code.co_filename, sys._getframe(2).f_lineno
        if once:
            if key in self._once:
                return False
            self._once.add(key)
        if skip_first and key not in self._last:
            self._last[key] = time.monotonic()
            return False
        if throttle_duration_sec is not None:
            now = time.monotonic()
            last = self._last.get(key)
            if last is not None and now - last < throttle_duration_sec and not skip_first:
                return False
            self._last[key] = now
        stamp = time.time()
        sys.stderr.write(f"[{_LEVEL_NAMES[level]}] [{stamp:.9f}] [{self.name}]: {message}\n")
        sys.stderr.flush()
        return True

    def debug(self, message, **kw):
        return self._log(10, message, **kw)

    def info(self, message, **kw):
        return self._log(20, message, **kw)

    def warning(self, message, **kw):
        return self._log(30, message, **kw)

    warn = warning

    def error(self, message, **kw):
        return self._log(40, message, **kw)

    def fatal(self, message, **kw):
        return self._log(50, message, **kw)


# ====================================================================== parameters
class Parameter:
    """A declared parameter: ``name``, ``value``, ``type_`` (rclpy Parameter.Type name)."""

    class Type:
        NOT_SET = "NOT_SET"
        BOOL = "BOOL"
        INTEGER = "INTEGER"
        DOUBLE = "DOUBLE"
        STRING = "STRING"
        BYTE_ARRAY = "BYTE_ARRAY"
        BOOL_ARRAY = "BOOL_ARRAY"
        INTEGER_ARRAY = "INTEGER_ARRAY"
        DOUBLE_ARRAY = "DOUBLE_ARRAY"
        STRING_ARRAY = "STRING_ARRAY"

    __slots__ = ("name", "value", "type_", "description", "read_only", "source")

    def __init__(self, name, value=None, type_=None, description="", read_only=False,
                 source="default"):
        self.name = name
        self.value = value
        self.type_ = type_ or rosargs.parameter_type_of(value)
        self.description = description
        self.read_only = read_only
        self.source = source

    def __repr__(self):
        return f"Parameter({self.name!r}, {self.value!r}, type_={self.type_})"


# ====================================================================== context
class Context:
    """Process-wide DDS state: parsed ROS args, the participant, discovery writer, nodes."""

    def __init__(self, args=None):
        self.args = rosargs.parse_ros_args(sys.argv if args is None else args)
        self.domain_id = domain_id_from_env()
        self._lock = threading.RLock()
        self._participant = None
        self._domain = None
        self._topics: dict = {}
        self._nodes: list = []
        self._shutdown = False
        self._guards: "weakref.WeakSet" = weakref.WeakSet()
        self._graph_writer = None
        self._builtin_readers = None
        self._prev_handlers: dict = {}
        self._shutdown_requested = False
        self._builtin_conds = None
        self._endpoint_cache: list = [None, None]
        self._graph_reader = None
        self._graph_topic = None
        self.signal_received = None

    # -- lifecycle
    def ok(self) -> bool:
        return not self._shutdown

    def ensure_ok(self):
        if self._shutdown:
            raise RuntimeShutdown("fdi_monitor.runtime was shut down; call runtime.init() again")

    @property
    def participant(self):
        with self._lock:
            self.ensure_ok()
            if self._participant is None:
                self._create_participant()
            return self._participant

    def _create_participant(self):
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        config = discovery_config_xml()
        user_uri = os.environ.get("CYCLONEDDS_URI", "").strip()
        if config:
            # Our fragment goes last so that a user CYCLONEDDS_URI cannot widen the
            # discovery range beyond what ROS_AUTOMATIC_DISCOVERY_RANGE asks for.
            self._domain = Domain(self.domain_id, (user_uri + "," if user_uri else "") + config)
        self._participant = DomainParticipant(
            self.domain_id, qos=Qos(Policy.Userdata(data=b"enclave=/;")))
        graph_type = dds_msgs.ParticipantEntitiesInfo
        self._graph_topic = Topic(self._participant, "ros_discovery_info", graph_type)
        history = Policy.History.KeepLast(1)
        self._graph_writer = DataWriter(self._participant, self._graph_topic, Qos(
            history, Policy.Reliability.Reliable(max_blocking_time=2**63 - 1),
            Policy.Durability.TransientLocal,
            Policy.DurabilityService(cleanup_delay=0, history=history, max_samples=-1,
                                     max_instances=-1, max_samples_per_instance=-1),
            Policy.WriterDataLifecycle(autodispose=False),
            Policy.Userdata(data=f"typehash={graph_type.__type_hash__};".encode()),
            Policy.DataRepresentation(use_cdrv0_representation=True)))
        self._participant_gid = _gid(self._participant)

    def topic(self, dds_name: str, msg_type):
        from cyclonedds.topic import Topic

        with self._lock:
            key = dds_name
            existing = self._topics.get(key)
            if existing is not None:
                if existing.data_type is not msg_type:
                    raise TypeError(f"topic {dds_name!r} already used with type "
                                    f"{existing.data_type.__ros_type__}, not {msg_type.__ros_type__}")
                return existing
            topic = Topic(self.participant, dds_name, msg_type)
            self._topics[key] = topic
            return topic

    # -- graph
    def publish_graph(self):
        """Write this participant's ParticipantEntitiesInfo on ``ros_discovery_info``."""
        with self._lock:
            if self._graph_writer is None or self._shutdown:
                return
            infos = []
            for node in self._nodes:
                infos.append(dds_msgs.NodeEntitiesInfo(
                    node_namespace=node.get_namespace(), node_name=node.get_name(),
                    reader_gid_seq=[dds_msgs.Gid(data=g) for g in node._reader_gids()],
                    writer_gid_seq=[dds_msgs.Gid(data=g) for g in node._writer_gids()]))
            self._graph_writer.write(dds_msgs.ParticipantEntitiesInfo(
                gid=dds_msgs.Gid(data=self._participant_gid), node_entities_info_seq=infos))

    def builtin_readers(self):
        from cyclonedds.builtin import (BuiltinDataReader, BuiltinTopicDcpsPublication,
                                        BuiltinTopicDcpsSubscription)

        with self._lock:
            if self._builtin_readers is None:
                self._builtin_readers = (
                    BuiltinDataReader(self.participant, BuiltinTopicDcpsPublication),
                    BuiltinDataReader(self.participant, BuiltinTopicDcpsSubscription))
            return self._builtin_readers

    def endpoints(self, kind: str = "both") -> list:
        """Alive DDS endpoints seen by discovery: ``[(dds topic, dds type, qos, key)]``.

        Internal (``key`` is the endpoint's DDS GUID as a ``uuid.UUID``); node code uses
        :meth:`Node.get_publishers_info_by_topic` / :meth:`Node.get_subscriptions_info_by_topic`.
        """
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState

        pubs, subs = self.builtin_readers()
        out = []
        with self._lock:
            if self._builtin_conds is None:
                # per reader: its alive endpoints, and a condition that triggers on anything
                # not yet read (a new, changed or disappeared endpoint)
                alive = SampleState.Any | ViewState.Any | InstanceState.Alive
                fresh = SampleState.NotRead | ViewState.Any | InstanceState.Any
                self._builtin_conds = (ReadCondition(pubs, alive), ReadCondition(pubs, fresh),
                                       ReadCondition(subs, alive), ReadCondition(subs, fresh))
                self._endpoint_cache = [None, None]
            conds, cache = self._builtin_conds, self._endpoint_cache
            for i, reader in enumerate((pubs, subs)):
                if (kind == "pub" and i == 1) or (kind == "sub" and i == 0):
                    continue
                alive, fresh = conds[2 * i], conds[2 * i + 1]
                # Deserialising every endpoint's QoS costs milliseconds; nodes poll the graph
                # every second (the observer's wrong-type check, the recorder's topic
                # discovery), so the list is re-read only when discovery changed something.
                if cache[i] is None or fresh.triggered:
                    reader.read(N=100000, condition=fresh)   # marks every change as seen
                    cache[i] = [(ep.topic_name, ep.type_name, ep.qos, ep.key)
                                for ep in reader.read(N=100000, condition=alive)]
                out.extend(cache[i])
        return out

    def graph_entities(self) -> list:
        """ParticipantEntitiesInfo samples of alive participants on ``ros_discovery_info``
        (this process included), as rmw_dds_common's graph cache consumes them."""
        from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState
        from cyclonedds.sub import DataReader

        with self._lock:
            if self._graph_reader is None:
                self._graph_reader = DataReader(self.participant, self._graph_topic, Qos(
                    Policy.History.KeepLast(1),
                    Policy.Reliability.Reliable(max_blocking_time=2**63 - 1),
                    Policy.Durability.TransientLocal,
                    Policy.DataRepresentation(use_cdrv0_representation=True)))
                self._graph_cond = ReadCondition(
                    self._graph_reader, SampleState.Any | ViewState.Any | InstanceState.Alive)
            return [s for s in self._graph_reader.read(N=100000, condition=self._graph_cond)]

    def endpoint_nodes(self, kind: str) -> dict:
        """``{16-byte endpoint GID: (node name, node namespace)}`` from ``ros_discovery_info``
        (``kind`` ``"pub"``: writer GIDs, ``"sub"``: reader GIDs), as rmw_dds_common's graph
        cache associates DDS endpoints with the nodes that announced them."""
        out = {}
        for info in self.graph_entities():
            for node in info.node_entities_info_seq:
                gids = node.writer_gid_seq if kind == "pub" else node.reader_gid_seq
                for gid in gids:
                    out[bytes(gid.data)] = (node.node_name, node.node_namespace)
        return out

    def node_names_and_namespaces(self) -> list:
        """``[(name, namespace)]`` of every node announced on ``ros_discovery_info``."""
        out = set()
        for info in self.graph_entities():
            for node in info.node_entities_info_seq:
                out.add((node.node_name, node.node_namespace))
        return sorted(out)

    # -- nodes
    def add_node(self, node):
        with self._lock:
            self._nodes.append(node)

    def remove_node(self, node):
        with self._lock:
            if node in self._nodes:
                self._nodes.remove(node)
                self.publish_graph()

    def nodes(self) -> list:
        return list(self._nodes)

    def register_guard(self, guard):
        self._guards.add(guard)

    def wake_all(self):
        for guard in list(self._guards):
            try:
                guard.set(True)
            except Exception:  # noqa: BLE001 - a deleted guard during shutdown is harmless
                pass

    # -- signals
    def install_signal_handlers(self):
        if threading.current_thread() is not threading.main_thread():
            return

        def handler(signum, _frame):
            self.signal_received = signum
            self.request_shutdown()

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._prev_handlers[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):
                pass

    def restore_signal_handlers(self):
        for sig, prev in self._prev_handlers.items():
            try:
                signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
            except (ValueError, OSError, TypeError):
                pass
        self._prev_handlers.clear()

    def request_shutdown(self):
        """Ask spinning executors to return (signal handler / callback safe)."""
        self._shutdown_requested = True
        self.wake_all()

    @property
    def shutdown_requested(self) -> bool:
        return self._shutdown_requested or self._shutdown

    def shutdown(self):
        """Destroy every node and the participant (idempotent)."""
        with self._lock:
            if self._shutdown:
                return
            for node in list(self._nodes):
                node.destroy_node()
            self._shutdown = True
            self.wake_all()
            for entity in (self._builtin_conds or ()) + (self._builtin_readers or ()):
                entity.__del__()
            self._builtin_conds = None
            if self._graph_reader is not None:
                self._graph_cond.__del__()
                self._graph_reader.__del__()
                self._graph_reader = None
            if self._graph_writer is not None:
                self._graph_writer.__del__()
            for topic in list(self._topics.values()) + [self._graph_topic]:
                if topic is not None:
                    topic.__del__()
            self._topics.clear()
            if self._participant is not None:
                self._participant.__del__()
            if self._domain is not None:
                self._domain.__del__()
            self._participant = self._domain = self._graph_writer = self._builtin_readers = None
            self.restore_signal_handlers()


# ====================================================================== entities
class Publisher:
    """``publish(msg)`` writes one sample (``bytes`` = already serialised CDR, as in rclpy)."""

    def __init__(self, node, msg_type, topic: str, qos):
        self._node = node
        self.msg_type = msg_type
        self.topic_name = topic
        self.qos_profile = qos
        from cyclonedds.pub import DataWriter

        self._writer = DataWriter(node._context.participant,
                                  node._context.topic("rt" + topic, msg_type),
                                  qos_mod.to_dds_qos(qos, msg_type.__type_hash__))
        from cyclonedds._clayer import ddspy_write

        self._write = ddspy_write
        self._ref = self._writer._ref

    @property
    def topic(self) -> str:
        return self.topic_name

    def publish(self, msg) -> None:
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
            if len(data) < 4 or data[:2] != b"\x00\x01":
                raise ValueError(f"publish on {self.topic_name}: raw bytes must be little-endian "
                                 "XCDR1 with the 4-byte encapsulation header 00 01 00 00")
        else:
            if type(msg) is not self.msg_type:
                raise TypeError(f"publish on {self.topic_name}: expected {self.msg_type.__ros_type__}, "
                                f"got {type(msg).__name__}")
            data = _serialize(msg)
        if len(data) % 4:
            data = data + b"\0" * (4 - len(data) % 4)  # what DataWriter.write does too
        ret = self._write(self._ref, data)
        if ret < 0:
            from cyclonedds.core import DDSException

            raise DDSException(ret, f"publish on {self.topic_name}")

    def get_subscription_count(self) -> int:
        return len(self._writer.get_matched_subscriptions())

    def wait_for_acknowledgments(self, timeout_sec: float = 5.0) -> bool:
        """Block until reliable readers acknowledged everything written (no rclpy equivalent
        on all distros; used by short-lived publishers before exiting)."""
        return bool(self._writer.wait_for_acks(int(timeout_sec * 1e9)))

    @property
    def gid(self) -> list:
        return _gid(self._writer)

    def destroy(self):
        if self._writer is not None:
            self._writer.__del__()
            self._writer = None


def _serialize(msg) -> bytes:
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


class Subscription:
    """Delivers samples to ``callback(msg)``; ``raw=True`` delivers the received CDR bytes.

    The raw bytes are exactly the serialised sample Cyclone received (encapsulation header
    included, as rclpy's ``raw=True`` gives); they are taken with ``ddspy_take`` before any
    deserialisation, so nothing is re-serialised.
    """

    def __init__(self, node, msg_type, topic: str, callback, qos, raw: bool):
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState
        from cyclonedds.sub import DataReader

        self._node = node
        self.msg_type = msg_type
        self.topic_name = topic
        self.callback = callback
        self.qos_profile = qos
        self.raw = bool(raw)
        self._reader = DataReader(node._context.participant,
                                  node._context.topic("rt" + topic, msg_type),
                                  qos_mod.to_dds_qos(qos, msg_type.__type_hash__))
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self.condition = ReadCondition(self._reader, SampleState.NotRead | ViewState.Any
                                       | InstanceState.Any)
        self._take = ddspy_take
        self._ref = self._reader._ref
        self._deserialize = msg_type.deserialize

    @property
    def topic(self) -> str:
        return self.topic_name

    def take_samples(self, max_samples: int = 64) -> list:
        """Take up to ``max_samples`` valid samples: bytes (raw) or messages."""
        ret = self._take(self._ref, self._mask, max_samples)
        if isinstance(ret, int):
            from cyclonedds.core import DDSException

            raise DDSException(ret, f"take on {self.topic_name}")
        if self.raw:
            return [data for data, info in ret if info.valid_data]
        return [self._deserialize(data) for data, info in ret if info.valid_data]

    def get_publisher_count(self) -> int:
        return len(self._reader.get_matched_publications())

    @property
    def gid(self) -> list:
        return _gid(self._reader)

    def destroy(self):
        if self._reader is not None:
            self.condition.__del__()
            self._reader.__del__()
            self._reader = None


class Timer:
    """Periodic timer on the steady clock; missed periods are skipped (as rcl does)."""

    def __init__(self, period_s: float, callback):
        if not period_s > 0:
            raise ValueError(f"create_timer: timer_period_sec={period_s!r}, expected > 0")
        self.timer_period_ns = int(round(period_s * 1e9))
        self.callback = callback
        self._next = time.monotonic_ns() + self.timer_period_ns
        self._canceled = False

    def cancel(self):
        self._canceled = True

    def is_canceled(self) -> bool:
        return self._canceled

    def reset(self):
        self._canceled = False
        self._next = time.monotonic_ns() + self.timer_period_ns

    def time_until_next_call(self):
        if self._canceled:
            return None
        return max(0, self._next - time.monotonic_ns())

    def is_ready(self, now_ns: int) -> bool:
        return not self._canceled and now_ns >= self._next

    def _advance(self, now_ns: int):
        # rcl_timer_call: next = next + period, and skip whole periods already missed
        self._next += self.timer_period_ns
        if self._next <= now_ns:
            missed = (now_ns - self._next) // self.timer_period_ns + 1
            self._next += missed * self.timer_period_ns

    def destroy(self):
        self._canceled = True


# ====================================================================== node
class Node:
    """The DDS backend's node (names and semantics of ``rclpy.node.Node``).

    Parameters
    ----------
    node_name : str
        Valid ROS node name; ``-r __node:=`` can rename it.
    namespace : str, optional
        Absolute or relative namespace; ``-r __ns:=`` can replace it.
    context : Context
        The runtime context (from :func:`fdi_monitor.runtime.init`).
    """

    def __init__(self, node_name: str, *, namespace: str = "", context: Context):
        context.ensure_ok()
        original = rosargs.validate_node_name(node_name)
        self._context = context
        self._original_name = original
        self._name = context.args.node_name_for(original)
        self._namespace = rosargs.normalize_namespace(context.args.namespace_for(original, namespace))
        self._fqn = rosargs.fully_qualified_node_name(self._namespace, self._name)
        self._remaps = context.args.topic_remaps_for(original)
        self._overrides = context.args.overrides_for(original, self._fqn)
        self._parameters: dict = {}
        self._publishers: list = []
        self._subscriptions: list = []
        self._timers: list = []
        self._executor_ref = None
        self._destroyed = False
        level = context.args.log_levels.get(self._name, context.args.log_levels.get("", "info"))
        self._logger = Logger(self._name if self._namespace == "/" else
                              f"{self._namespace[1:].replace('/', '.')}.{self._name}",
                              _LOG_LEVELS.get(level, 20))
        self._clock = Clock(ClockType.SYSTEM_TIME)
        context.participant  # noqa: B018 - create the participant (and its config) now
        context.add_node(self)
        # rclpy declares use_sim_time on every node; do the same so that launch files and
        # parameter files that set it stay valid (sim time itself is not supported here).
        self.declare_parameter("use_sim_time", False,
                               description="Use /clock (not supported by the DDS backend)")
        context.publish_graph()

    # -- identity
    def get_name(self) -> str:
        return self._name

    def get_namespace(self) -> str:
        return self._namespace

    def get_fully_qualified_name(self) -> str:
        return self._fqn

    @property
    def context(self) -> Context:
        return self._context

    def get_logger(self) -> Logger:
        return self._logger

    def get_clock(self) -> Clock:
        return self._clock

    # -- names
    def resolve_topic_name(self, topic: str, *, only_expand: bool = False) -> str:
        """Expanded and remapped fully qualified topic name (rcl rules, first matching rule)."""
        expanded = rosargs.expand_topic_name(topic, self._name, self._namespace)
        if only_expand:
            return expanded
        for rule in self._remaps:
            source = rosargs.expand_topic_name(rule.source, self._name, self._namespace)
            if source == expanded:
                return rosargs.expand_topic_name(rule.target, self._name, self._namespace)
        return expanded

    # -- parameters
    def declare_parameter(self, name: str, value=None, descriptor=None, ignore_override=False, *,
                          description: str = "", read_only: bool = False) -> Parameter:
        """Declare a parameter with a default (its type is the default's type).

        An override from the command line or a parameter file replaces the default; it must
        have the same type (rclpy's static typing), else :class:`ParameterError`.
        """
        self._check_alive()
        if not isinstance(name, str) or not name or name.startswith(".") or name.endswith("."):
            raise ParameterError(f"node '{self._fqn}': invalid parameter name {name!r}")
        if name in self._parameters:
            raise ParameterError(f"parameter '{name}' of node '{self._fqn}' is already declared")
        if descriptor is not None:
            description = description or getattr(descriptor, "description", "")
            read_only = read_only or getattr(descriptor, "read_only", False)
        if value is not None:
            type_ = rosargs.parameter_type_of(value)
            if type_ == "EMPTY_ARRAY":
                raise ParameterError(f"parameter '{name}' of node '{self._fqn}': an empty list "
                                     "default has no type; give a typed default")
            value = rosargs.coerce_parameter_value(name, self._fqn, value, type_)
        override = None if ignore_override else self._overrides.get(name)
        source = "default"
        if override is not None:
            new_value, source, _specific = override
            if value is None:
                type_ = rosargs.parameter_type_of(new_value)
            value = rosargs.coerce_parameter_value(name, self._fqn, new_value, type_) \
                if value is not None or type_ != "EMPTY_ARRAY" else new_value
        if value is None:
            raise ParameterError(f"parameter '{name}' of node '{self._fqn}' declared without a "
                                 "default and no override was given")
        param = Parameter(name, value, type_, description, read_only, source)
        self._parameters[name] = param
        return param

    def declare_parameters(self, namespace: str, parameters) -> list:
        out = []
        for item in parameters:
            pname, *rest = item if isinstance(item, (tuple, list)) else (item,)
            full = f"{namespace}.{pname}" if namespace else pname
            default = rest[0] if rest else None
            desc = rest[1] if len(rest) > 1 else None
            out.append(self.declare_parameter(full, default, desc))
        return out

    def has_parameter(self, name: str) -> bool:
        return name in self._parameters

    def get_parameter(self, name: str) -> Parameter:
        try:
            return self._parameters[name]
        except KeyError:
            raise ParameterError(f"parameter '{name}' of node '{self._fqn}' is not declared; "
                                 f"declared: {sorted(self._parameters)}") from None

    def get_parameters(self, names) -> list:
        return [self.get_parameter(n) for n in names]

    def get_parameter_or(self, name: str, alternative=None):
        return self._parameters.get(name, alternative)

    def get_parameters_by_prefix(self, prefix: str) -> dict:
        pre = prefix + "." if prefix else ""
        return {k[len(pre):]: p for k, p in self._parameters.items() if k.startswith(pre)}

    def set_parameters(self, parameters) -> list:
        """Set already-declared parameters (local only; no parameter services)."""
        results = []
        for param in parameters:
            current = self.get_parameter(param.name)
            if current.read_only:
                raise ParameterError(f"parameter '{param.name}' of node '{self._fqn}' is read-only")
            current.value = rosargs.coerce_parameter_value(param.name, self._fqn, param.value,
                                                           current.type_)
            current.source = "set_parameters"
            results.append(True)
        return results

    def check_parameter_overrides(self, declared_elsewhere=()) -> None:
        """Raise :class:`ParameterError` for an override this node did not declare.

        Node-specific overrides (``-p node:name:=``, exact node keys in a parameter file)
        must be declared by this node; wildcard/global ones by this node or by another node
        of the process (``declared_elsewhere``).  rclpy ignores such overrides silently; here
        they are an error so that a typo in a parameter name is not lost.
        """
        for pname, (_value, source, specific) in self._overrides.items():
            if pname in self._parameters:
                continue
            if not specific and pname in declared_elsewhere:
                continue
            raise ParameterError(f"unknown parameter '{pname}' for node '{self._fqn}' (set by "
                                 f"{source}); declared parameters: {sorted(self._parameters)}")

    # -- entities
    def create_publisher(self, msg_type, topic: str, qos_profile, *, callback_group=None,
                         event_callbacks=None) -> Publisher:
        self._check_alive()
        _check_msg_type(msg_type, "create_publisher")
        pub = Publisher(self, msg_type, self.resolve_topic_name(topic), qos_mod.as_profile(qos_profile))
        self._publishers.append(pub)
        self._context.publish_graph()
        return pub

    def create_subscription(self, msg_type, topic: str, callback, qos_profile, *,
                            callback_group=None, event_callbacks=None, raw: bool = False) -> Subscription:
        self._check_alive()
        _check_msg_type(msg_type, "create_subscription")
        if not callable(callback):
            raise TypeError(f"create_subscription on {topic!r}: callback must be callable")
        sub = Subscription(self, msg_type, self.resolve_topic_name(topic), callback,
                           qos_mod.as_profile(qos_profile), raw)
        self._subscriptions.append(sub)
        self._context.publish_graph()
        self._notify_executor()
        return sub

    def create_timer(self, timer_period_sec: float, callback, callback_group=None, clock=None) -> Timer:
        self._check_alive()
        if not callable(callback):
            raise TypeError("create_timer: callback must be callable")
        timer = Timer(float(timer_period_sec), callback)
        self._timers.append(timer)
        self._notify_executor()
        return timer

    def destroy_publisher(self, pub) -> bool:
        if pub in self._publishers:
            self._publishers.remove(pub)
            pub.destroy()
            self._context.publish_graph()
            return True
        return False

    def destroy_subscription(self, sub) -> bool:
        if sub in self._subscriptions:
            self._subscriptions.remove(sub)
            self._notify_executor()
            sub.destroy()
            self._context.publish_graph()
            return True
        return False

    def destroy_timer(self, timer) -> bool:
        if timer in self._timers:
            self._timers.remove(timer)
            timer.destroy()
            self._notify_executor()
            return True
        return False

    @property
    def publishers(self):
        return list(self._publishers)

    @property
    def subscriptions(self):
        return list(self._subscriptions)

    @property
    def timers(self):
        return list(self._timers)

    def destroy_node(self) -> None:
        if self._destroyed:
            return
        executor = self._executor_ref() if self._executor_ref else None
        if executor is not None:
            executor.remove_node(self)
        for timer in self._timers:
            timer.destroy()
        for sub in self._subscriptions:
            sub.destroy()
        for pub in self._publishers:
            pub.destroy()
        self._timers, self._subscriptions, self._publishers = [], [], []
        self._destroyed = True
        self._context.remove_node(self)

    # -- graph introspection
    def get_topic_names_and_types(self, no_demangle: bool = False) -> list:
        """``[(topic, [types])]`` of every ROS topic seen by DDS discovery (pubs and subs).

        Built from the DCPSPublication/DCPSSubscription builtin topics: ``rt/x`` → ``/x``,
        ``pkg::msg::dds_::Name_`` → ``pkg/msg/Name``; non-ROS DDS topics are left out.
        """
        return _names_and_types(self._context.endpoints("both"), no_demangle)

    def get_node_names_and_namespaces(self) -> list:
        """``[(name, namespace)]`` from ``ros_discovery_info`` (what ``ros2 node list`` reads)."""
        return self._context.node_names_and_namespaces()

    def get_node_names(self) -> list:
        return [name for name, _ns in self.get_node_names_and_namespaces()]

    def get_publisher_names_and_types(self) -> list:
        return _names_and_types(self._context.endpoints("pub"), False)

    def count_publishers(self, topic: str) -> int:
        return self._count("pub", topic)

    def count_subscribers(self, topic: str) -> int:
        return self._count("sub", topic)

    def get_publishers_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> list:
        """Publishers of ``topic_name`` as :class:`TopicEndpointInfo` (rclpy's method).

        Parameters
        ----------
        topic_name : str
            ROS topic name, expanded and remapped as for ``create_publisher`` (rcl's
            ``rcl_get_publishers_info_by_topic``).
        no_mangle : bool
            If True, ``topic_name`` is the DDS topic name as is (no ``rt`` prefix, no
            expansion), as in rclpy.
        """
        return self._endpoints_info("pub", topic_name, no_mangle)

    def get_subscriptions_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> list:
        """Subscriptions of ``topic_name`` as :class:`TopicEndpointInfo` (rclpy's method);
        the arguments are those of :meth:`get_publishers_info_by_topic`."""
        return self._endpoints_info("sub", topic_name, no_mangle)

    def _endpoints_info(self, kind, topic_name, no_mangle):
        if not isinstance(topic_name, str) or not topic_name:
            raise ValueError(f"topic_name={topic_name!r}: expected a non-empty topic name")
        self._check_alive()
        dds_name = topic_name if no_mangle else "rt" + self.resolve_topic_name(topic_name)
        owners = self._context.endpoint_nodes(kind)
        endpoint_type = (TopicEndpointTypeEnum.PUBLISHER if kind == "pub"
                         else TopicEndpointTypeEnum.SUBSCRIPTION)
        out = []
        for topic, type_name, dds_qos, key in self._context.endpoints(kind):
            if topic != dds_name:
                continue
            gid = bytes(key.bytes)
            name, namespace = owners.get(gid, (NODE_NAME_UNKNOWN, NODE_NAMESPACE_UNKNOWN))
            out.append(TopicEndpointInfo(
                name, namespace, (type_name if no_mangle else demangle_type(type_name) or type_name),
                _type_hash_of(dds_qos), endpoint_type, list(gid), qos_profile_from_dds(dds_qos)))
        out.sort(key=lambda i: i.endpoint_gid)
        return out

    def _count(self, kind, topic):
        name = "rt" + self.resolve_topic_name(topic)
        return sum(1 for t, *_ in self._context.endpoints(kind) if t == name)

    # -- internals
    def _reader_gids(self):
        return [s.gid for s in self._subscriptions if s._reader is not None]

    def _writer_gids(self):
        return [p.gid for p in self._publishers if p._writer is not None]

    def _check_alive(self):
        if self._destroyed:
            raise RuntimeError(f"node '{self._fqn}' was destroyed")
        self._context.ensure_ok()

    def _notify_executor(self):
        executor = self._executor_ref() if self._executor_ref else None
        if executor is not None:
            executor._dirty = True
            executor.wake()

    def __repr__(self):
        return f"<fdi_monitor DDS Node {self._fqn}>"


class TopicEndpointTypeEnum(enum.IntEnum):
    """rclpy.topic_endpoint_info.TopicEndpointTypeEnum (rmw_endpoint_type_t values)."""

    INVALID = 0
    PUBLISHER = 1
    SUBSCRIPTION = 2


#: rmw_dds_common's names for an endpoint no node has announced (a plain DDS entity).
NODE_NAME_UNKNOWN = "_NODE_NAME_UNKNOWN_"
NODE_NAMESPACE_UNKNOWN = "_NODE_NAMESPACE_UNKNOWN_"


class TopicEndpointInfo:
    """One publisher or subscription of a topic, shaped like rclpy's ``TopicEndpointInfo``.

    Attributes
    ----------
    node_name, node_namespace : str
        The node that announced the endpoint on ``ros_discovery_info``;
        ``_NODE_NAME_UNKNOWN_`` / ``_NODE_NAMESPACE_UNKNOWN_`` for a DDS entity no node
        announced (rmw_dds_common's convention).
    topic_type : str
        ROS type name (``geometry_msgs/msg/Vector3Stamped``); the DDS type name if it is
        not a ROS type.
    topic_type_hash : str
        ``RIHS01_<hex>`` from the endpoint's USER_DATA, ``""`` if it carries none (rclpy
        gives a ``TypeHash`` object; here the REP 2011 string form).
    endpoint_type : TopicEndpointTypeEnum
    endpoint_gid : list of int
        The 16-byte DDS GUID (Jazzy's GID size), as rclpy gives it.
    qos_profile : fdi_monitor.runtime.qos.QoSProfile
        Reliability, durability, history + depth, deadline, lifespan and liveliness lease
        the endpoint offers (writer) or requests (reader) in discovery; infinite durations
        are ``None``.
    """

    __slots__ = ("node_name", "node_namespace", "topic_type", "topic_type_hash",
                 "endpoint_type", "endpoint_gid", "qos_profile")

    def __init__(self, node_name, node_namespace, topic_type, topic_type_hash, endpoint_type,
                 endpoint_gid, qos_profile):
        self.node_name = node_name
        self.node_namespace = node_namespace
        self.topic_type = topic_type
        self.topic_type_hash = topic_type_hash
        self.endpoint_type = endpoint_type
        self.endpoint_gid = endpoint_gid
        self.qos_profile = qos_profile

    def __repr__(self):
        return (f"TopicEndpointInfo(node_name={self.node_name!r}, node_namespace="
                f"{self.node_namespace!r}, topic_type={self.topic_type!r}, endpoint_type="
                f"{self.endpoint_type.name}, qos_profile={self.qos_profile!r})")


_INFINITE_NS = 2**63 - 1


def qos_profile_from_dds(q) -> "qos_mod.QoSProfile":
    """:class:`~fdi_monitor.runtime.qos.QoSProfile` of a cyclonedds ``Qos`` seen in discovery.

    The inverse of :func:`fdi_monitor.runtime.qos.to_dds_qos` for the policies the profile
    models.  A policy absent from ``q`` takes the DDS default for a writer (reliable,
    volatile, keep-last 1, infinite durations); Cyclone's builtin topics carry them all.
    """
    from cyclonedds.core import Policy

    def get(policy_cls):
        try:
            return q[policy_cls]
        except (KeyError, TypeError, IndexError):
            return None

    def seconds(policy, attr):
        value = getattr(policy, attr, None) if policy is not None else None
        return None if value is None or value >= _INFINITE_NS else value / 1e9

    def kind(policy, default):
        # cyclonedds policy classes are named e.g. "Reliability.BestEffort", "KeepAll"
        return type(policy).__name__.split(".")[-1] if policy is not None else default

    hist = get(Policy.History)
    history = "keep_all" if kind(hist, "KeepLast") == "KeepAll" else "keep_last"
    depth = 0 if history == "keep_all" else max(1, int(getattr(hist, "depth", 1) or 1))
    return qos_mod.QoSProfile(
        reliability="best_effort" if kind(get(Policy.Reliability), "Reliable") == "BestEffort"
        else "reliable",
        durability="transient_local" if kind(get(Policy.Durability), "Volatile") == "TransientLocal"
        else "volatile",
        history=history, depth=depth,
        deadline=seconds(get(Policy.Deadline), "deadline"),
        lifespan=seconds(get(Policy.Lifespan), "lifespan"),
        liveliness_lease=seconds(get(Policy.Liveliness), "lease_duration"))


def _type_hash_of(q) -> str:
    from cyclonedds.core import Policy

    try:
        data = q[Policy.Userdata].data
    except (KeyError, TypeError, IndexError, AttributeError):
        return ""
    for item in bytes(data or b"").decode("ascii", "replace").split(";"):
        if item.startswith("typehash="):
            return item[len("typehash="):]
    return ""


def _check_msg_type(msg_type, where):
    if not (isinstance(msg_type, type) and hasattr(msg_type, "__ros_type__")
            and hasattr(msg_type, "__idl__")):
        raise TypeError(f"{where}: {msg_type!r} is not a DDS-backend message class; use "
                        "runtime.messages().<pkg>.<Name>")


def demangle_topic(dds_topic: str):
    return dds_topic[2:] if dds_topic.startswith("rt/") else None


def demangle_type(dds_type: str) -> str | None:
    parts = dds_type.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return None


def _names_and_types(endpoints, no_demangle) -> list:
    table: dict = {}
    for topic, type_name, *_ in endpoints:
        if no_demangle:
            table.setdefault(topic, set()).add(type_name)
            continue
        name, type_ = demangle_topic(topic), demangle_type(type_name)
        if name is None or type_ is None:
            continue
        table.setdefault(name, set()).add(type_)
    return sorted((name, sorted(types)) for name, types in table.items())


# ====================================================================== executor
_TAKE_MAX = 64   # samples per take (Subscription.take_samples default)


class Executor:
    """Single-threaded executor: one DDS WaitSet over the nodes' subscriptions plus timers.

    Order of work in one :meth:`spin_once`: wait (data, guard, next timer or timeout), then
    every subscription with data (all its pending samples, oldest first), then due timers.
    """

    def __init__(self, context: Context):
        from cyclonedds.core import GuardCondition

        self._context = context
        self._nodes: list = []
        self._guard = GuardCondition(context.participant)
        context.register_guard(self._guard)
        self._waitset = None
        self._dirty = True
        self._woken = False
        self._subs: list = []
        self._timers: list = []
        self._overrides_checked: set = set()

    def add_node(self, node) -> bool:
        if node in self._nodes:
            return False
        self._nodes.append(node)
        node._executor_ref = weakref.ref(self)
        self._dirty = True
        return True

    def remove_node(self, node):
        if node in self._nodes:
            self._nodes.remove(node)
            node._executor_ref = None
            self._dirty = True

    def get_nodes(self) -> list:
        return list(self._nodes)

    def wake(self):
        self._woken = True
        self._guard.set(True)

    def _rebuild(self):
        from cyclonedds.core import WaitSet

        self._waitset = WaitSet(self._context.participant)
        self._waitset.attach(self._guard)
        # the per-wake-up work iterates over these flat lists (rebuilt whenever a node,
        # subscription or timer is added or removed: _dirty)
        self._subs = [sub for node in self._nodes for sub in node._subscriptions]
        self._timers = [timer for node in self._nodes for timer in node._timers]
        for sub in self._subs:
            self._waitset.attach(sub.condition)
        self._dirty = False

    def check_overrides(self):
        checked = self._overrides_checked
        if all(id(node) in checked for node in self._nodes):
            return   # every node checked already (the per-wake-up common case)
        declared = set()
        for node in self._nodes:
            declared.update(node._parameters)
        for node in self._nodes:
            if id(node) not in self._overrides_checked:
                node.check_parameter_overrides(declared)
                self._overrides_checked.add(id(node))

    def spin_once(self, timeout_sec: float | None = None) -> bool:
        """Wait up to ``timeout_sec`` (None: until work) and run ready callbacks once.

        Returns True if at least one callback ran.
        """
        ctx = self._context
        if ctx.shutdown_requested:
            return False
        self.check_overrides()
        if self._dirty or self._waitset is None:
            self._rebuild()
        monotonic_ns = time.monotonic_ns
        deadline = None if timeout_sec is None else monotonic_ns() + int(max(0.0, timeout_sec) * 1e9)
        while True:
            now = monotonic_ns()
            wait_ns = _MAX_WAIT_SLICE_NS
            for t in self._timers:
                if not t._canceled and t._next - now < wait_ns:
                    wait_ns = max(0, t._next - now)
            if deadline is not None and deadline - now < wait_ns:
                wait_ns = max(0, deadline - now)
            triggered = self._waitset.wait(wait_ns) if wait_ns > 0 else 0
            if triggered and self._woken:
                self._woken = False
                self._guard.set(False)
            if ctx.shutdown_requested:
                return False
            if self._dirty:
                self._rebuild()
            ran = self._run_ready()
            if triggered and not ran:
                # woken with nothing to do: the guard was set from elsewhere (Context.wake_all)
                self._guard.set(False)
            if ran or (deadline is not None and monotonic_ns() >= deadline):
                return ran

    def _run_ready(self) -> bool:
        """Run the callbacks of every subscription with data, then the due timers.

        Every sample taken from a reader reaches its callback: a shutdown requested inside
        a callback (or by a signal) ends the round only between two takes, never in the
        middle of a batch, so nothing taken is dropped; what the readers still hold is
        left to :meth:`drain`.
        """
        ran = False
        ctx = self._context
        for sub in self._subs:
            while sub._reader is not None:
                samples = sub.take_samples(_TAKE_MAX)
                if not samples:
                    break
                callback = sub.callback
                for sample in samples:
                    callback(sample)
                ran = True
                if ctx.shutdown_requested:
                    return ran
                if len(samples) < _TAKE_MAX:
                    # the reader held fewer than a full batch: it was drained, and
                    # whatever arrived since keeps its read condition triggered, so the
                    # next wait returns at once (no extra empty take per wake-up)
                    break
            if self._dirty:
                return ran   # a callback added or removed an entity: rebuild first
        now = time.monotonic_ns()
        for timer in self._timers:
            if not timer._canceled and now >= timer._next:
                timer._advance(now)
                timer.callback()
                ran = True
                if ctx.shutdown_requested or self._dirty:
                    return ran
        return ran

    def drain(self, timeout_sec: float = 2.0) -> int:
        """Deliver what the subscriptions' readers already hold; returns how many samples.

        Takes until every reader is empty or ``timeout_sec`` has passed (checked between
        batches, so a batch already taken is always delivered in full).  Nothing is waited
        for: samples still in flight or published later are not included.  Timers do not
        run.  Used by :func:`fdi_monitor.runtime.shutdown` after a requested shutdown.
        """
        if not timeout_sec >= 0:
            raise ValueError(f"drain: timeout_sec={timeout_sec!r}, expected seconds >= 0")
        end = time.monotonic() + timeout_sec
        delivered = 0
        busy = True
        while busy and time.monotonic() < end:
            busy = False
            for node in list(self._nodes):
                for sub in list(node._subscriptions):
                    if sub._reader is None:
                        continue
                    samples = sub.take_samples()
                    for sample in samples:
                        sub.callback(sample)
                    delivered += len(samples)
                    busy = busy or bool(samples)
        return delivered

    def spin(self):
        """Run callbacks until shutdown is requested (signal, ``runtime.shutdown()``)."""
        while not self._context.shutdown_requested:
            self.spin_once(None)

    def spin_until(self, predicate, timeout_sec: float | None = None) -> bool:
        """Spin until ``predicate()`` is true (returns True) or the timeout (returns False)."""
        end = None if timeout_sec is None else time.monotonic() + timeout_sec
        while not predicate():
            if self._context.shutdown_requested:
                return False
            remaining = None if end is None else end - time.monotonic()
            if remaining is not None and remaining <= 0:
                return bool(predicate())
            self.spin_once(min(remaining, 0.05) if remaining is not None else 0.05)
        return True

    def shutdown(self, drain_timeout_sec: float | None = None):
        """Detach every node; first :meth:`drain` the readers if ``drain_timeout_sec`` is
        given (the nodes are detached even if a drained callback raises)."""
        try:
            if drain_timeout_sec is not None and not self._context._shutdown:
                self.drain(drain_timeout_sec)
        finally:
            for node in list(self._nodes):
                self.remove_node(node)
            self._waitset = None
