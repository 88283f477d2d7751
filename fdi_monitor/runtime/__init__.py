"""One node API, two backends: rclpy (ROS 2 Jazzy) or Cyclone DDS on ROS 2 wire conventions.

Usage (identical under both backends; see docs/runtime.md)::

    from fdi_monitor import runtime

    runtime.init()                                   # parses --ros-args from sys.argv
    msgs = runtime.messages()
    node = runtime.create_node("talker")
    rate = node.declare_parameter("rate", 10.0, description="Hz").value
    pub = node.create_publisher(msgs.geometry_msgs.Vector3Stamped, "vec", runtime.qos.DEFAULT)
    node.create_subscription(msgs.geometry_msgs.Vector3Stamped, "vec", print, runtime.qos.DEFAULT)
    node.create_timer(1.0 / rate, lambda: pub.publish(msgs.geometry_msgs.Vector3Stamped()))
    runtime.spin(node)                               # returns on Ctrl-C / SIGTERM
    runtime.shutdown()

What a subscription cannot read is reported the same way on both backends: pass
``on_incompatible=f`` to ``create_subscription`` and ``f(kind, detail)`` is called, in the
thread that spins, once per publisher the subscription cannot match (``kind``
``"incompatible_qos"``, ``"wrong_type"``, ``"incompatible_type"``) and per kind of data the
middleware dropped (``"lost"``); DDS backend: :mod:`fdi_monitor.runtime.dds.events`,
rclpy: rclpy's QoS event callbacks (``rclpy_backend.ReadProblemEvents``).

Backend selection happens at :func:`init` (or the first call that needs a backend):
``FDI_MONITOR_BACKEND=rclpy`` or ``=dds`` forces one; otherwise rclpy if it imports, else
DDS.  Environment: ``ROS_DOMAIN_ID`` (0-232), ``ROS_AUTOMATIC_DISCOVERY_RANGE``
(``LOCALHOST`` default, ``SUBNET``, ``OFF``, ``SYSTEM_DEFAULT``), ``CYCLONEDDS_URI``.
"""
from __future__ import annotations

import os
import sys

from fdi_monitor.runtime import qos
from fdi_monitor.runtime.qos import QoSProfile
from fdi_monitor.runtime.rosargs import NameError_ as RosNameError
from fdi_monitor.runtime.rosargs import ParameterError, RosArgsError

__all__ = ["init", "ok", "backend", "select_backend", "create_node", "spin", "spin_once", "spin_all", "spin_until",
           "shutdown", "request_shutdown", "messages", "message_class", "ros_type_of", "type_info",
           "qos", "QoSProfile", "ParameterError", "RosArgsError", "RosNameError", "Time",
           "Duration", "time_from_msg", "run_nodes", "BACKEND_ENV", "describe_backend",
           "wait_for_acknowledgments", "serialize_message", "deserialize_message", "lost_count",
           "source_timestamp_ns"]

BACKEND_ENV = "FDI_MONITOR_BACKEND"

_backend = None          # the backend object, chosen once per process
_context = None          # DDS backend: the Context of the current init


def _choose_backend():
    choice = os.environ.get(BACKEND_ENV, "").strip().lower()
    if choice not in ("", "rclpy", "dds"):
        raise ValueError(f"{BACKEND_ENV}={choice!r}: expected 'rclpy', 'dds' or unset")
    if choice in ("", "rclpy"):
        try:
            from fdi_monitor.runtime import rclpy_backend
        except ImportError as exc:
            if choice == "rclpy":
                raise ImportError(f"{BACKEND_ENV}=rclpy but rclpy cannot be imported: {exc}") from exc
        else:
            return rclpy_backend.Backend()
    return _DdsBackend()


def _get_backend():
    global _backend
    if _backend is None:
        _backend = _choose_backend()
    return _backend


def backend() -> str:
    """``"rclpy"`` or ``"dds"``."""
    return _get_backend().name


def select_backend(name: str | None) -> str | None:
    """Choose the backend explicitly (``"rclpy"``, ``"dds"``; None: automatic again).

    Only allowed while the runtime is not initialised.  Returns the previously selected
    backend name (None if none was chosen yet) so that callers (tests) can restore it.
    """
    global _backend
    if ok():
        raise RuntimeError("select_backend: call runtime.shutdown() first")
    previous = None if _backend is None else _backend.name
    if name is None:
        _backend = None
    elif name == "dds":
        _backend = _DdsBackend()
    elif name == "rclpy":
        from fdi_monitor.runtime import rclpy_backend

        _backend = rclpy_backend.Backend()
    else:
        raise ValueError(f"select_backend: name={name!r}, expected 'rclpy', 'dds' or None")
    return previous


class _DdsBackend:
    name = "dds"

    def __init__(self):
        self._executor = None

    def init(self, args):
        global _context
        from fdi_monitor.runtime.dds import Context

        if _context is not None and _context.ok():
            raise RuntimeError("runtime.init() called twice without runtime.shutdown()")
        _context = Context(args)
        _context.install_signal_handlers()
        self._executor = None

    def ok(self):
        return _context is not None and _context.ok() and not _context.shutdown_requested

    def context(self):
        if _context is None or not _context.ok():
            raise RuntimeError("fdi_monitor.runtime is not initialised: call runtime.init() first")
        return _context

    def create_node(self, name, namespace="", **kwargs):
        from fdi_monitor.runtime.dds import Node

        unknown = set(kwargs) - {"allow_undeclared_parameters",
                                 "automatically_declare_parameters_from_overrides"}
        if unknown:
            raise TypeError(f"create_node: unsupported keyword(s) {sorted(unknown)}")
        return Node(name, namespace=namespace, context=self.context())

    def executor(self):
        from fdi_monitor.runtime.dds import Executor

        if self._executor is None:
            self._executor = Executor(self.context())
        return self._executor

    def _prepare(self, nodes):
        ex = self.executor()
        for node in nodes:
            ex.add_node(node)
        return ex

    def spin(self, nodes):
        self._prepare(nodes).spin()

    def spin_once(self, nodes, timeout_sec):
        self._prepare(nodes).spin_once(timeout_sec)

    def spin_until(self, predicate, nodes, timeout_sec):
        return self._prepare(nodes).spin_until(predicate, timeout_sec)

    def request_shutdown(self):
        if _context is not None:
            _context.request_shutdown()

    def shutdown(self, drain_timeout_sec):
        global _context
        try:
            if self._executor is not None:
                # after a requested shutdown (signal, request_shutdown) the readers may still
                # hold samples that arrived before it: deliver them before destroying readers
                requested = _context is not None and _context.shutdown_requested
                self._executor.shutdown(drain_timeout_sec if requested else None)
        finally:
            self._executor = None
            if _context is not None:
                _context.shutdown()
            _context = None

    def messages(self):
        from fdi_monitor.runtime import dds_msgs

        return dds_msgs.packages()

    @staticmethod
    def describe():
        from importlib.metadata import PackageNotFoundError, version

        try:
            release = " " + version("cyclonedds")
        except PackageNotFoundError:
            release = ""
        return f"backend: Cyclone DDS{release} (no ROS)"

    @staticmethod
    def wait_for_acknowledgments(publisher, timeout_s):
        return bool(publisher.wait_for_acknowledgments(timeout_s))

    @staticmethod
    def lost_count(subscription):
        return int(subscription.lost_count)

    @staticmethod
    def serialize_message(msg):
        # XCDR1 (plain CDR): the encoding ROS 2's rmw implementations put on the wire
        return bytes(msg.serialize(use_version_2=False))

    @staticmethod
    def deserialize_message(data, msg_type):
        return msg_type.deserialize(bytes(data))

    @staticmethod
    def time_types():
        from fdi_monitor.runtime.time import Duration, Time

        return Time, Duration


# ------------------------------------------------------------------ public API
def init(args=None) -> None:
    """Initialise the runtime; ``args`` is a full argv (default ``sys.argv``).

    Parses ``--ros-args`` (``-p``, ``--params-file``, ``-r``, ``--log-level``) and installs
    SIGINT/SIGTERM handlers that make :func:`spin` return.  Raises
    :class:`RosArgsError` for malformed ROS arguments.
    """
    _get_backend().init(list(sys.argv if args is None else args))


def ok() -> bool:
    """True between :func:`init` and a shutdown request (signal or :func:`shutdown`)."""
    return _backend is not None and _backend.ok()


def create_node(name: str, namespace: str = "", **kwargs):
    """A node: ``rclpy.node.Node`` (rclpy backend) or the DDS backend's Node."""
    return _get_backend().create_node(name, namespace, **kwargs)


def spin(node) -> None:
    """Run ``node``'s callbacks until Ctrl-C, SIGTERM or :func:`request_shutdown`."""
    _get_backend().spin([node])


def spin_all(nodes) -> None:
    """Spin several nodes in one process (one single-threaded executor, as a container)."""
    _get_backend().spin(list(nodes))


def spin_once(node, timeout_sec: float | None = None) -> None:
    """Run the callbacks that are ready, waiting at most ``timeout_sec`` for one."""
    _get_backend().spin_once([node], timeout_sec)


def spin_until(predicate, nodes, timeout_sec: float | None = None) -> bool:
    """Spin ``nodes`` (a node or a list) until ``predicate()`` is true or the timeout passes."""
    if not isinstance(nodes, (list, tuple)):
        nodes = [nodes]
    return _get_backend().spin_until(predicate, list(nodes), timeout_sec)


def request_shutdown() -> None:
    """Make :func:`spin` return (safe from callbacks and signal handlers)."""
    if _backend is not None:
        _backend.request_shutdown()


#: Default bound on how long :func:`shutdown` delivers samples the readers still hold.
SHUTDOWN_DRAIN_S = 2.0


def shutdown(drain_timeout_sec: float = SHUTDOWN_DRAIN_S) -> None:
    """Destroy every node and release the middleware (idempotent).

    After a requested shutdown (SIGINT/SIGTERM or :func:`request_shutdown`), the samples
    the subscriptions already hold are first delivered to their callbacks, for at most
    ``drain_timeout_sec`` seconds (0: none); nothing is waited for. Timers no longer fire.
    rclpy backend: timers, then nodes, then the context are destroyed, so no callback,
    publisher or log line meets an invalid context.
    """
    if isinstance(drain_timeout_sec, bool) or not isinstance(drain_timeout_sec, (int, float)) \
            or not drain_timeout_sec >= 0:
        raise ValueError(f"shutdown: drain_timeout_sec={drain_timeout_sec!r}, expected "
                         "seconds >= 0")
    if _backend is not None:
        _backend.shutdown(float(drain_timeout_sec))


def describe_backend() -> str:
    """One line naming the backend this process uses, for the first line a node prints.

    ``"backend: rclpy (rmw_fastrtps_cpp)"`` or ``"backend: Cyclone DDS 0.10.5 (no ROS)"``;
    chooses the backend (as :func:`init` would) if none is chosen yet.
    """
    return _get_backend().describe()


def announce_backend(who: str) -> None:
    """Print ``"<who>: backend: ..."`` (:func:`describe_backend`) on stdout: the first line of
    every node, so that a log always says which middleware it ran on."""
    print(f"{who}: {describe_backend()}", flush=True)


def wait_for_acknowledgments(publisher, timeout_s: float) -> bool:
    """Block until every matched reliable subscription acknowledged what ``publisher`` wrote.

    Parameters
    ----------
    publisher
        A publisher of the active backend (from ``node.create_publisher``).
    timeout_s
        Upper bound of the wait in seconds (>= 0).

    Returns
    -------
    bool
        True if everything was acknowledged within ``timeout_s``.

    Notes
    -----
    Short-lived publishers call this before exiting so that no sample is lost at shutdown.
    DDS backend: the writer's ``wait_for_acks``; rclpy: ``Publisher.wait_for_all_acked``.
    Best-effort subscriptions acknowledge nothing and do not delay the return.
    """
    if isinstance(timeout_s, bool) or not isinstance(timeout_s, (int, float)) \
            or not timeout_s >= 0:
        raise ValueError(f"wait_for_acknowledgments: timeout_s={timeout_s!r}, expected "
                         "seconds >= 0")
    return _get_backend().wait_for_acknowledgments(publisher, float(timeout_s))


def source_timestamp_ns(subscription) -> int | None:
    """The middleware source timestamp (the writer's wall clock, ns since the epoch) of the
    oldest sample of ``subscription``'s last take, on the DDS backend (Cyclone's
    ``SampleInfo.source_timestamp``); None before the first sample, and on rclpy, whose
    callbacks receive it per message instead (a two-argument callback gets rclpy's
    ``MessageInfo`` dict with ``'source_timestamp'``).

    Parameters
    ----------
    subscription
        A subscription of the active backend (from ``node.create_subscription``).
    """
    return getattr(subscription, "oldest_source_ns", None)


def lost_count(subscription) -> int:
    """How many messages the middleware dropped for ``subscription`` so far (cumulative).

    Parameters
    ----------
    subscription
        A subscription of the active backend (from ``node.create_subscription``).

    Returns
    -------
    int
        DDS backend: the reader's sample-lost status (``total_count``), the samples a
        best-effort reader rejected (sample-rejected status) and the payloads that did not
        deserialise; rclpy: the message-lost event's count (``total_count``; only when the
        subscription was created with ``on_incompatible``, and where the RMW raises the
        event).  0 when nothing was dropped.

    Notes
    -----
    A payload Cyclone DDS refuses on receipt before any reader status changes (truncated CDR
    from a writer that announces no type) is counted by neither (docs/reliability.md).
    """
    return _get_backend().lost_count(subscription)


def serialize_message(msg) -> bytes:
    """CDR bytes of a message of the active backend (what the middleware sends).

    rclpy's serialiser leaves alignment padding uninitialised: compare decoded values, not
    these bytes, across backends.
    """
    return _get_backend().serialize_message(msg)


def deserialize_message(data, msg_type):
    """The message of class ``msg_type`` (active backend) encoded in CDR ``data``."""
    return _get_backend().deserialize_message(data, msg_type)


def messages():
    """Namespace of message classes: ``messages().geometry_msgs.Vector3Stamped`` etc.

    ``messages().get("geometry_msgs/msg/Vector3Stamped")`` looks a class up by ROS type.
    """
    return _get_backend().messages()


def message_class(ros_type: str):
    """Message class of the active backend for a ROS type string."""
    return messages().get(ros_type)


def ros_type_of(msg_or_cls) -> str:
    """``"pkg/msg/Name"`` of a message class or instance of either backend."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    name = getattr(cls, "__ros_type__", None)
    if name:
        return name
    module = cls.__module__.split(".")  # rclpy: geometry_msgs.msg._vector3_stamped
    if len(module) >= 2 and module[1] == "msg":
        return f"{module[0]}/msg/{cls.__name__}"
    raise TypeError(f"{cls!r} is not a ROS message class")


def type_info(ros_type: str) -> dict:
    """``{"ros2msg": definition text, "hash": "RIHS01_..."}`` for a supported ROS type."""
    from fdi_monitor.runtime._typeinfo import TYPE_INFO

    parts = ros_type.strip("/").split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    key = "/".join(parts)
    try:
        return dict(TYPE_INFO[key])
    except KeyError:
        raise KeyError(f"no type information for {ros_type!r}; known: {sorted(TYPE_INFO)}") from None


def __getattr__(name):
    # Time / Duration of the active backend (rclpy.time.Time or runtime.time.Time)
    if name in ("Time", "Duration"):
        time_cls, duration_cls = _get_backend().time_types()
        return time_cls if name == "Time" else duration_cls
    raise AttributeError(f"module 'fdi_monitor.runtime' has no attribute {name!r}")


def time_from_msg(stamp) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time`` message (either backend)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def run_nodes(factories, args=None) -> int:
    """Entry-point helper: init, build nodes, spin them together, shut down; exit code.

    ``factories`` is a callable or a list of callables, each returning a node.  Errors in
    ROS arguments or parameters are printed as one line on stderr and give exit code 2.
    """
    if callable(factories):
        factories = [factories]
    try:
        init(args)
        nodes = [factory() for factory in factories]
        spin_all(nodes)
    except (RosArgsError, ParameterError, RosNameError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        shutdown()
        return 2
    shutdown()
    return 0


