"""The rclpy backend: rclpy itself, with the smallest adapter that keeps one node code base.

Only three things are adapted, everything else is plain ``rclpy.node.Node``:

* ``declare_parameter(name, value, description=...)`` also accepts the ``description`` /
  ``read_only`` keywords (turned into an ``rcl_interfaces`` ParameterDescriptor);
* ``create_publisher`` / ``create_subscription`` accept :class:`fdi_monitor.runtime.qos.QoSProfile`
  (converted to ``rclpy.qos.QoSProfile``), a profile name or an int depth;
* ``check_parameter_overrides`` reports overrides nobody declared (rclpy ignores them).

This module imports rclpy at import time; it is only imported when the backend is rclpy.
It is exercised by ``test/test_runtime_rclpy.py``, which is skipped where rclpy is absent.
"""
from __future__ import annotations

import importlib
from types import SimpleNamespace

import rclpy
import rclpy.node
import rclpy.qos
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from fdi_monitor.runtime import qos as qos_mod
from fdi_monitor.runtime.rosargs import ParameterError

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
    from rclpy.duration import Duration

    for name in ("deadline", "lifespan"):
        if getattr(p, name) is not None:
            kwargs[name] = Duration(nanoseconds=int(getattr(p, name) * 1e9))
    if p.liveliness_lease is not None:
        kwargs["liveliness_lease_duration"] = Duration(nanoseconds=int(p.liveliness_lease * 1e9))
    return rclpy.qos.QoSProfile(**kwargs)


class Node(rclpy.node.Node):
    """``rclpy.node.Node`` plus the keyword adapters listed in the module docstring."""

    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False, *,
                          description: str = "", read_only: bool = False):
        if descriptor is None and (description or read_only):
            from rcl_interfaces.msg import ParameterDescriptor

            descriptor = ParameterDescriptor(description=description, read_only=read_only)
        if descriptor is None:
            return super().declare_parameter(name, value, ignore_override=ignore_override)
        return super().declare_parameter(name, value, descriptor, ignore_override)

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        return super().create_publisher(msg_type, topic, to_rclpy_qos(qos_profile), **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        return super().create_subscription(msg_type, topic, callback, to_rclpy_qos(qos_profile),
                                           **kwargs)

    def check_parameter_overrides(self, declared_elsewhere=()) -> None:
        for pname in getattr(self, "_parameter_overrides", {}):
            if pname not in self._parameters and pname not in declared_elsewhere:
                raise ParameterError(f"unknown parameter '{pname}' for node "
                                     f"'{self.get_fully_qualified_name()}'; declared parameters: "
                                     f"{sorted(self._parameters)}")


class Backend:
    name = "rclpy"

    def __init__(self):
        self._executor = None

    def init(self, args):
        rclpy.init(args=args)

    def ok(self) -> bool:
        return rclpy.ok()

    def create_node(self, name, namespace="", **kwargs):
        return Node(name, namespace=namespace or None, **kwargs)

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
            ex.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def spin_once(self, nodes, timeout_sec):
        ex = self._prepare(nodes)
        try:
            ex.spin_once(timeout_sec=timeout_sec)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass

    def spin_until(self, predicate, nodes, timeout_sec):
        import time

        ex = self._prepare(nodes)
        end = None if timeout_sec is None else time.monotonic() + timeout_sec
        try:
            while not predicate() and rclpy.ok():
                if end is not None and time.monotonic() >= end:
                    break
                ex.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return bool(predicate())

    def request_shutdown(self):
        if rclpy.ok():
            rclpy.shutdown()

    def shutdown(self, drain_timeout_sec=None):
        # rclpy's shutdown runs no callbacks; samples left in the readers are not delivered
        # (drain_timeout_sec is the DDS backend's; accepted here so both have one signature)
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None
        try:
            rclpy.try_shutdown()
        except AttributeError:  # older rclpy
            if rclpy.ok():
                rclpy.shutdown()

    def messages(self):
        pkgs = {}
        for pkg, names in _PACKAGES.items():
            module = importlib.import_module(f"{pkg}.msg")
            pkgs[pkg] = SimpleNamespace(**{n: getattr(module, n) for n in names})
        ns = SimpleNamespace(**pkgs)
        ns.get = get_message_class
        return ns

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
