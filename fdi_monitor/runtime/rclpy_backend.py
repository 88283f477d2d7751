"""The rclpy backend: rclpy itself, with the smallest adapter that keeps one node code base.

Only these things are adapted, everything else is plain ``rclpy.node.Node``:

* ``declare_parameter(name, value, description=...)`` also accepts the ``description`` /
  ``read_only`` keywords (turned into an ``rcl_interfaces`` ParameterDescriptor);
* ``create_publisher`` / ``create_subscription`` accept :class:`fdi_monitor.runtime.qos.QoSProfile`
  (converted to ``rclpy.qos.QoSProfile``), a profile name or an int depth; a reliable
  publisher blocks while its history is full instead of raising (see :class:`Publisher`);
  ``create_subscription(..., on_incompatible=f)`` reports what the subscription cannot read
  as the DDS backend does (:class:`ReadProblemEvents`, from rclpy's QoS events);
* ``check_parameter_overrides`` reports overrides nobody declared (rclpy ignores them);
* errors in ``--ros-args`` and parameter values raise the project's :class:`RosArgsError` /
  :class:`ParameterError` (one line, as on the DDS backend) instead of rclpy's exceptions;
* SIGINT/SIGTERM only *request* shutdown (as on the DDS backend): the context stays valid
  until :func:`fdi_monitor.runtime.shutdown`, which destroys timers, then nodes, then the
  context, so that nothing publishes or logs to ``/rosout`` on an invalid context.

This module imports rclpy at import time; it is only imported when the backend is rclpy.
It is exercised by ``test/test_runtime_rclpy.py``, which is skipped where rclpy is absent.
"""
from __future__ import annotations

import importlib
import inspect
import signal
import threading
import time
import weakref
from types import SimpleNamespace

import rclpy
import rclpy.node
import rclpy.parameter
import rclpy.publisher
import rclpy.qos
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions

from fdi_monitor.runtime import qos as qos_mod
from fdi_monitor.runtime.rosargs import ParameterError, RosArgsError, parse_ros_args

#: How often a spinning executor looks at the shutdown flag a signal handler set (seconds);
#: Python runs signal handlers only between bytecodes, not inside rcl's wait.
_SIGNAL_POLL_S = 0.1

_PACKAGES = {
    "builtin_interfaces": ("Time", "Duration"),
    "std_msgs": ("Header", "String", "Float64", "MultiArrayDimension", "MultiArrayLayout",
                 "Float64MultiArray"),
    "geometry_msgs": ("Vector3", "Vector3Stamped", "Quaternion", "Wrench", "WrenchStamped"),
    "sensor_msgs": ("Imu",),
    "diagnostic_msgs": ("KeyValue", "DiagnosticStatus", "DiagnosticArray"),
}


def to_rclpy_qos(qos):
    """:class:`QoSProfile` (or name / int depth) → ``rclpy.qos.QoSProfile``; rclpy ones pass."""
    if isinstance(qos, rclpy.qos.QoSProfile):
        return qos
    p = qos_mod.as_profile(qos)
    kwargs = dict(
        reliability=rclpy.qos.ReliabilityPolicy.RELIABLE if p.reliability == "reliable"
        else rclpy.qos.ReliabilityPolicy.BEST_EFFORT,
        durability=rclpy.qos.DurabilityPolicy.VOLATILE if p.durability == "volatile"
        else rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL,
        history=rclpy.qos.HistoryPolicy.KEEP_LAST if p.history == "keep_last"
        else rclpy.qos.HistoryPolicy.KEEP_ALL,
        depth=p.depth if p.history == "keep_last" else 0,
    )
    for name in ("deadline", "lifespan"):
        if getattr(p, name) is not None:
            kwargs[name] = Duration(nanoseconds=int(getattr(p, name) * 1e9))
    if p.liveliness_lease is not None:
        kwargs["liveliness_lease_duration"] = Duration(nanoseconds=int(p.liveliness_lease * 1e9))
    return rclpy.qos.QoSProfile(**kwargs)


class Publisher(rclpy.publisher.Publisher):
    """``rclpy.publisher.Publisher`` whose reliable ``publish`` blocks while the history is full.

    It also has the DDS backend publisher's ``wait_for_acknowledgments(timeout_sec)``.

    The runtime's reliable profiles promise ``max_blocking_time`` = infinity (a slow
    subscriber slows a keep-all publisher down instead of losing samples), which the DDS
    backend sets on its writers.  rclpy cannot set it: Fast DDS blocks for its default
    (100 ms) and rclpy then raises ``RCLError: Failed to publish: cannot publish data``.
    Here the write is retried until it succeeds or the context is shut down.
    """

    def wait_for_acknowledgments(self, timeout_sec: float = 5.0) -> bool:
        """The DDS backend publisher's method (``wait_for_all_acked`` with seconds), so that
        node code calling it on a publisher works on both backends; prefer
        :func:`fdi_monitor.runtime.wait_for_acknowledgments`."""
        return bool(self.wait_for_all_acked(Duration(nanoseconds=int(timeout_sec * 1e9))))

    def publish(self, msg) -> None:
        try:
            super().publish(msg)
        except RuntimeError as exc:       # rclpy's RCLError
            if "cannot publish data" not in str(exc) or \
                    self.qos_profile.reliability != rclpy.qos.ReliabilityPolicy.RELIABLE:
                raise
            while True:                   # each attempt blocks up to Fast DDS's 100 ms
                if not rclpy.ok():
                    raise
                try:
                    super().publish(msg)
                    return
                except RuntimeError as again:
                    if "cannot publish data" not in str(again):
                        raise


class Node(rclpy.node.Node):
    """``rclpy.node.Node`` plus the keyword adapters listed in the module docstring."""

    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False, *,
                          description: str = "", read_only: bool = False):
        if descriptor is None and (description or read_only):
            from rcl_interfaces.msg import ParameterDescriptor

            descriptor = ParameterDescriptor(description=description, read_only=read_only)
        try:
            if descriptor is None:
                return super().declare_parameter(name, value, ignore_override=ignore_override)
            return super().declare_parameter(name, value, descriptor, ignore_override)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ParameterError(self._parameter_error_text(name, value, exc)) from None

    def _parameter_error_text(self, name, default, exc) -> str:
        """One line for a rejected parameter override (rclpy's static typing, as ROS 2)."""
        node = self.get_fully_qualified_name()
        override = getattr(self, "_parameter_overrides", {}).get(name)
        if override is None or isinstance(exc, InvalidParameterValueException):
            return f"parameter '{name}' of node '{node}': {exc}"
        given = override.value
        expected = rclpy.parameter.Parameter.Type.from_parameter_value(default).name
        hint = ""
        if isinstance(given, int) and not isinstance(given, bool) and expected == "DOUBLE":
            hint = f" (write {given}.0 for a float)"
        return (f"parameter '{name}' of node '{node}': value {given!r} has type "
                f"{override.type_.name}, expected {expected}{hint}")

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        kwargs.setdefault("publisher_class", Publisher)
        return super().create_publisher(msg_type, topic, to_rclpy_qos(qos_profile), **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, *, on_incompatible=None,
                            **kwargs):
        """rclpy's ``create_subscription``; ``on_incompatible(kind, detail)`` (as on the DDS
        backend) is called once per publisher the subscription cannot read and per kind of
        data the middleware dropped, from rclpy's QoS events (:class:`ReadProblemEvents`)."""
        qos = to_rclpy_qos(qos_profile)
        events = None
        if on_incompatible is not None:
            if not callable(on_incompatible):
                raise TypeError(f"create_subscription on {topic!r}: on_incompatible must be callable")
            if kwargs.get("event_callbacks") is not None:
                raise TypeError(f"create_subscription on {topic!r}: give on_incompatible or "
                                "event_callbacks, not both")
            events = ReadProblemEvents(self, msg_type, qos, on_incompatible)
            kwargs["event_callbacks"] = events.callbacks()
        sub = super().create_subscription(msg_type, topic, callback, qos, **kwargs)
        if events is not None:
            events.topic_name = sub.topic_name
            _READ_EVENTS[sub] = events
        return sub

    def check_parameter_overrides(self, declared_elsewhere=()) -> None:
        for pname in getattr(self, "_parameter_overrides", {}):
            if pname not in self._parameters and pname not in declared_elsewhere:
                raise ParameterError(f"unknown parameter '{pname}' for node "
                                     f"'{self.get_fully_qualified_name()}'; declared parameters: "
                                     f"{sorted(self._parameters)}")


#: subscription → its :class:`ReadProblemEvents` (for :func:`fdi_monitor.runtime.lost_count`)
_READ_EVENTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


class ReadProblemEvents:
    """rclpy's subscription QoS events turned into ``on_incompatible(kind, detail)`` calls,
    one per publisher and kind (the contract of the DDS backend's ``ReadProblems``).

    * ``incompatible_qos`` (rmw's requested-incompatible-QoS event): every publisher of the
      topic whose QoS ``rclpy.qos.qos_check_compatible`` finds incompatible with the
      subscription's is reported with rclpy's reason and its GID; if the graph does not
      show it yet, the event's last incompatible policy is reported instead;
    * ``incompatible_type`` (rmw's incompatible-type event, where the RMW has it): a
      publisher with another type name is ``wrong_type``, one with the same name and another
      type hash ``incompatible_type``;
    * ``message_lost`` (rmw's message-lost event, where the RMW has it): counted in
      :attr:`lost`, reported once as ``lost``.

    The events are taken by the executor like any other callback, so ``on_incompatible``
    runs in the thread that spins.
    """

    def __init__(self, node, msg_type, qos, on_incompatible):
        self._node = node
        self._qos = qos
        self._type = _ros_type_name(msg_type)
        self._callback = on_incompatible
        self._seen: set = set()
        self.topic_name = None
        self.lost = 0

    def callbacks(self):
        from rclpy.event_handler import SubscriptionEventCallbacks

        kwargs = {"incompatible_qos": self._on_qos, "message_lost": self._on_lost}
        if "incompatible_type" in inspect.signature(SubscriptionEventCallbacks).parameters:
            kwargs["incompatible_type"] = self._on_type
        return SubscriptionEventCallbacks(**kwargs)

    def _report(self, kind: str, detail: str) -> None:
        if (kind, detail) not in self._seen:
            self._seen.add((kind, detail))
            self._callback(kind, detail)

    def _publishers(self):
        if self.topic_name is None:
            return []
        try:
            return list(self._node.get_publishers_info_by_topic(self.topic_name))
        except Exception:  # noqa: BLE001 - graph introspection is best effort
            return []

    def _on_qos(self, status) -> None:
        from rclpy.qos import QoSCompatibility, qos_check_compatible, qos_policy_name_from_kind

        found = False
        for info in self._publishers():
            try:
                compatibility, reason = qos_check_compatible(info.qos_profile, self._qos)
            except Exception:  # noqa: BLE001 - a profile rcl cannot judge
                continue
            if compatibility == QoSCompatibility.ERROR:
                found = True
                self._report("incompatible_qos", f"publisher {bytes(info.endpoint_gid).hex()}: "
                             f"{' '.join(reason.split())}")
        if not found:
            policy = qos_policy_name_from_kind(status.last_policy_kind)
            self._report("incompatible_qos", f"a publisher offers an incompatible {policy} policy")

    def _on_type(self, _status) -> None:
        found = False
        for info in self._publishers():
            if info.topic_type != self._type:
                found = True
                self._report("wrong_type", f"publisher {bytes(info.endpoint_gid).hex()}: type "
                             f"{info.topic_type}, expected {self._type}")
        if not found:
            self._report("incompatible_type", f"a publisher of {self._type} of another structure "
                         "(the middleware's incompatible-type event)")

    def _on_lost(self, status) -> None:
        # the event's cumulative count (rmw_message_lost_status_t.total_count); the sum of
        # the changes where an RMW leaves it at 0
        self.lost = max(self.lost + int(status.total_count_change), int(getattr(status, "total_count", 0)))
        self._report("lost", "messages lost inside the middleware (message-lost event)")


def _ros_type_name(msg_type) -> str:
    module = msg_type.__module__.split(".")     # geometry_msgs.msg._vector3_stamped
    return f"{module[0]}/{module[1]}/{msg_type.__name__}"


def _check_ros_args(args) -> None:
    """Raise the DDS backend's one-line :class:`RosArgsError` for a malformed ``--ros-args``.

    rcl would reject the same arguments with a multi-line ``RCLError`` (and log an error of
    its own); options the project's parser does not know are left to rcl to judge.
    """
    try:
        parse_ros_args(args)
    except RosArgsError as exc:
        if not str(exc).startswith("unknown ROS argument"):
            raise


class Backend:
    name = "rclpy"

    def __init__(self):
        self._executor = None
        self._nodes = []                 # every node created since init, destroyed at shutdown
        self._shutdown_requested = False
        self._previous_handlers = {}

    def init(self, args):
        if rclpy.ok():
            raise RuntimeError("runtime.init() called twice without runtime.shutdown()")
        _check_ros_args(args)
        try:
            # rclpy's own handlers would shut the context down inside the signal, while the
            # node may still publish (a simulator's loop, acknowledgements at exit)
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:  # rclpy's RCLError: rcl rejected the arguments
            raise RosArgsError(f"invalid ROS arguments: {str(exc).splitlines()[0]}") from None
        self._shutdown_requested = False
        self._nodes = []
        self._install_signal_handlers()

    def _install_signal_handlers(self):
        if threading.current_thread() is not threading.main_thread():
            return

        def handler(_signum, _frame):
            self.request_shutdown()

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous_handlers[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):
                pass

    def _restore_signal_handlers(self):
        for sig, previous in self._previous_handlers.items():
            try:
                signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
            except (ValueError, OSError, TypeError):
                pass
        self._previous_handlers.clear()

    def ok(self) -> bool:
        return rclpy.ok() and not self._shutdown_requested

    def create_node(self, name, namespace="", **kwargs):
        if not rclpy.ok():
            raise RuntimeError("fdi_monitor.runtime is not initialised: call runtime.init() first")
        node = Node(name, namespace=namespace or None, **kwargs)
        self._nodes.append(node)
        return node

    def executor(self):
        if self._executor is None:
            self._executor = SingleThreadedExecutor()
        return self._executor

    def _prepare(self, nodes):
        ex = self.executor()
        for node in nodes:
            ex.add_node(node)
        declared = set()
        for node in ex.get_nodes():
            declared.update(node._parameters)
        for node in ex.get_nodes():
            if hasattr(node, "check_parameter_overrides"):
                node.check_parameter_overrides(declared)
        return ex

    def spin(self, nodes):
        ex = self._prepare(nodes)
        try:
            while self.ok():
                ex.spin_once(timeout_sec=_SIGNAL_POLL_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def spin_once(self, nodes, timeout_sec):
        ex = self._prepare(nodes)
        try:
            ex.spin_once(timeout_sec=timeout_sec)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def spin_until(self, predicate, nodes, timeout_sec):
        ex = self._prepare(nodes)
        end = None if timeout_sec is None else time.monotonic() + timeout_sec
        try:
            while not predicate() and self.ok():
                if end is not None and time.monotonic() >= end:
                    break
                ex.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return bool(predicate())

    def request_shutdown(self):
        # only a flag and a wake-up (safe from callbacks and signal handlers): the context
        # stays valid until shutdown(), so publishers can still flush what they wrote
        self._shutdown_requested = True
        if self._executor is not None:
            try:
                self._executor.wake()
            except Exception:  # noqa: BLE001 (an executor already shut down needs no wake-up)
                pass

    def shutdown(self, drain_timeout_sec=None):
        # Order: timers (nothing fires any more), then -- after a requested shutdown, as on
        # the DDS backend -- the samples the subscriptions already hold are delivered for at
        # most drain_timeout_sec, then executor, nodes (their /rosout publishers go with
        # them, so a later log line goes to the console only), and the context last.
        requested = self._shutdown_requested and rclpy.ok()
        self._shutdown_requested = True
        try:
            for node in self._nodes:
                for timer in list(node.timers):
                    node.destroy_timer(timer)
            if self._executor is not None:
                if requested and drain_timeout_sec:
                    self._drain(drain_timeout_sec)
                self._executor.shutdown()
            for node in self._nodes:
                node.destroy_node()
        finally:
            self._executor = None
            self._nodes = []
            rclpy.try_shutdown()
            self._restore_signal_handlers()

    def _drain(self, timeout_sec):
        """Run ready callbacks until one wait finds nothing ready (or ``timeout_sec``).

        rclpy's ``spin_once`` does not say whether it ran a callback: a wait that lasts its
        whole timeout found nothing ready (the timers are destroyed already).
        """
        idle_wait_s = 0.05
        end = time.monotonic() + timeout_sec
        while time.monotonic() < end:
            start = time.monotonic()
            try:
                self._executor.spin_once(timeout_sec=idle_wait_s)
            except (KeyboardInterrupt, ExternalShutdownException):
                return
            if time.monotonic() - start >= idle_wait_s:
                return

    def messages(self):
        pkgs = {}
        for pkg, names in _PACKAGES.items():
            module = importlib.import_module(f"{pkg}.msg")
            pkgs[pkg] = SimpleNamespace(**{n: getattr(module, n) for n in names})
        ns = SimpleNamespace(**pkgs)
        ns.get = get_message_class
        return ns

    @staticmethod
    def describe():
        from rclpy.utilities import get_rmw_implementation_identifier

        return f"backend: rclpy ({get_rmw_implementation_identifier()})"

    @staticmethod
    def wait_for_acknowledgments(publisher, timeout_s):
        return bool(publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9))))

    @staticmethod
    def lost_count(subscription):
        events = _READ_EVENTS.get(subscription)
        return 0 if events is None else int(events.lost)

    @staticmethod
    def serialize_message(msg):
        return serialize_message(msg)

    @staticmethod
    def deserialize_message(data, msg_type):
        return deserialize_message(bytes(data), msg_type)

    @staticmethod
    def time_types():
        from rclpy.duration import Duration
        from rclpy.time import Time

        return Time, Duration


def get_message_class(ros_type: str):
    parts = ros_type.strip("/").split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3:
        raise ValueError(f"ros_type {ros_type!r}: expected 'pkg/msg/Name' or 'pkg/Name'")
    pkg, sub, name = parts
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)
