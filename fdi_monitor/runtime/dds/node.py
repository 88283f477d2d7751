"""The DDS backend's node: names, parameters, endpoints and graph queries, as in rclpy.

A :class:`Node` has the names and semantics of ``rclpy.node.Node`` for what the package's
nodes call: ``declare_parameter`` / ``get_parameter`` (statically typed, overrides from
``--ros-args``), ``create_publisher`` / ``create_subscription`` (``raw=True`` too) /
``create_timer``, ``get_logger``, ``get_clock`` and the graph queries
(``get_topic_names_and_types``, ``get_node_names_and_namespaces``, ``count_publishers``,
``get_publishers_info_by_topic``, ``get_subscriptions_info_by_topic``).  Every node
declares ``use_sim_time``; when it is true the node's clock follows ``/clock``
(``rosgraph_msgs/msg/Clock``), as a ROS 2 node's does.
"""
from __future__ import annotations

from fdi_monitor.runtime import qos as qos_mod, rosargs
from fdi_monitor.runtime.dds.endpoints import Publisher, Subscription, Timer
from fdi_monitor.runtime.dds.graph import names_and_types
from fdi_monitor.runtime.dds.log import LOG_LEVELS, Logger
from fdi_monitor.runtime.rosargs import ParameterError
from fdi_monitor.runtime.time import Clock, ClockType

__all__ = ["Node", "Parameter", "CLOCK_QOS"]

#: rclcpp's ``ClockQoS`` (best effort, keep-last 1): matches reliable and best-effort
#: ``/clock`` publishers alike.
CLOCK_QOS = qos_mod.QoSProfile(reliability="best_effort", depth=1)


class Parameter:
    """A declared parameter: ``name``, ``value``, ``type_`` (rclpy ``Parameter.Type`` name),
    ``description``, ``read_only`` and ``source`` (``"default"`` or where the override came
    from)."""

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


def _check_msg_type(msg_type, where):
    if not (isinstance(msg_type, type) and hasattr(msg_type, "__ros_type__")
            and hasattr(msg_type, "__idl__")):
        raise TypeError(f"{where}: {msg_type!r} is not a DDS-backend message class; use "
                        "runtime.messages().<pkg>.<Name>")


class Node:
    """The DDS backend's node (names and semantics of ``rclpy.node.Node``).

    Parameters
    ----------
    node_name : str
        Valid ROS node name; ``-r __node:=`` can rename it.
    namespace : str, optional
        Absolute or relative namespace; ``-r __ns:=`` can replace it.
    context : fdi_monitor.runtime.dds.context.Context
        The runtime context (from :func:`fdi_monitor.runtime.init`).

    Raises
    ------
    fdi_monitor.runtime.RosNameError
        For an invalid node name or namespace.
    """

    def __init__(self, node_name: str, *, namespace: str = "", context):
        context.ensure_ok()
        original = rosargs.validate_node_name(node_name)
        self._context = context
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
                              LOG_LEVELS.get(level, 20))
        self._clock = Clock(ClockType.ROS_TIME)
        context.participant  # noqa: B018 - create the participant (and its config) now
        context.add_node(self)
        use_sim_time = self.declare_parameter(
            "use_sim_time", False,
            description="Node clock = the last rosgraph_msgs/Clock received on /clock").value
        if use_sim_time:
            self._follow_clock_topic()
        context.publish_graph()

    def _follow_clock_topic(self):
        from fdi_monitor.runtime import dds_msgs

        self._clock.set_ros_time_override(0)   # no /clock yet: time 0, as in ROS 2

        def on_clock(msg):
            self._clock.set_ros_time_override(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

        self.create_subscription(dds_msgs.Clock, "/clock", on_clock, CLOCK_QOS)

    # -- identity
    def get_name(self) -> str:
        return self._name

    def get_namespace(self) -> str:
        return self._namespace

    def get_fully_qualified_name(self) -> str:
        return self._fqn

    @property
    def context(self):
        return self._context

    def get_logger(self) -> Logger:
        return self._logger

    def get_clock(self) -> Clock:
        """The node's ROS clock: system time, or ``/clock`` when ``use_sim_time`` is true."""
        return self._clock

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
        have the same type (rclpy's static typing).

        Raises
        ------
        ParameterError
            Invalid or duplicate name, an override of another type, an empty-list default,
            or neither a default nor an override.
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

    def get_parameter(self, name: str) -> Parameter:
        try:
            return self._parameters[name]
        except KeyError:
            raise ParameterError(f"parameter '{name}' of node '{self._fqn}' is not declared; "
                                 f"declared: {sorted(self._parameters)}") from None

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

    # -- endpoints
    def create_publisher(self, msg_type, topic: str, qos_profile, *, callback_group=None,
                         event_callbacks=None) -> Publisher:
        """A :class:`Publisher` on ``topic`` (resolved and remapped); ``qos_profile`` is a
        :class:`~fdi_monitor.runtime.qos.QoSProfile`, a profile name or a keep-last depth."""
        self._check_alive()
        _check_msg_type(msg_type, "create_publisher")
        pub = Publisher(self, msg_type, self.resolve_topic_name(topic), qos_mod.as_profile(qos_profile))
        self._publishers.append(pub)
        self._context.publish_graph()
        return pub

    def create_subscription(self, msg_type, topic: str, callback, qos_profile, *,
                            callback_group=None, event_callbacks=None, raw: bool = False,
                            on_incompatible=None) -> Subscription:
        """A :class:`Subscription` calling ``callback(msg)`` (``raw=True``: the CDR bytes).

        ``on_incompatible(kind, detail)``: called once per publisher the subscription cannot
        read and per kind of data dropped (:attr:`Subscription.incompatible_events`), in the
        thread that spins; the same keyword exists on the rclpy backend."""
        self._check_alive()
        if on_incompatible is not None and not callable(on_incompatible):
            raise TypeError(f"create_subscription on {topic!r}: on_incompatible must be callable")
        _check_msg_type(msg_type, "create_subscription")
        if not callable(callback):
            raise TypeError(f"create_subscription on {topic!r}: callback must be callable")
        sub = Subscription(self, msg_type, self.resolve_topic_name(topic), callback,
                           qos_mod.as_profile(qos_profile), raw)
        sub.on_incompatible = on_incompatible
        self._subscriptions.append(sub)
        self._context.publish_graph()
        self._notify_executor()
        return sub

    def create_timer(self, timer_period_sec: float, callback, callback_group=None, clock=None) -> Timer:
        """A :class:`Timer` calling ``callback()`` every ``timer_period_sec`` of steady time."""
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

    def destroy_node(self) -> None:
        if self._destroyed:
            return
        executor = self._executor_ref() if self._executor_ref else None
        if executor is not None:
            executor.remove_node(self)
        for entity in self._timers + self._subscriptions + self._publishers:
            entity.destroy()
        self._timers, self._subscriptions, self._publishers = [], [], []
        self._destroyed = True
        self._context.remove_node(self)

    # -- graph
    def get_topic_names_and_types(self, no_demangle: bool = False) -> list:
        """``[(topic, [types])]`` of every ROS topic seen by DDS discovery (pubs and subs)."""
        return names_and_types(self._context.graph.endpoints("both"), no_demangle)

    def get_node_names_and_namespaces(self) -> list:
        """``[(name, namespace)]`` from ``ros_discovery_info`` (what ``ros2 node list`` reads)."""
        return self._context.graph.node_names_and_namespaces()

    def count_publishers(self, topic: str) -> int:
        name = "rt" + self.resolve_topic_name(topic)
        return sum(1 for t, *_ in self._context.graph.endpoints("pub") if t == name)

    def get_publishers_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> list:
        """Publishers of ``topic_name`` as :class:`~.graph.TopicEndpointInfo` (rclpy's method).

        Parameters
        ----------
        topic_name : str
            ROS topic name, expanded and remapped as for ``create_publisher``.
        no_mangle : bool
            If True, ``topic_name`` is the DDS topic name as is (no ``rt`` prefix, no
            expansion), as in rclpy.
        """
        return self._endpoints_info("pub", topic_name, no_mangle)

    def get_subscriptions_info_by_topic(self, topic_name: str, no_mangle: bool = False) -> list:
        """Subscriptions of ``topic_name``; arguments as :meth:`get_publishers_info_by_topic`."""
        return self._endpoints_info("sub", topic_name, no_mangle)

    def _endpoints_info(self, kind, topic_name, no_mangle):
        if not isinstance(topic_name, str) or not topic_name:
            raise ValueError(f"topic_name={topic_name!r}: expected a non-empty topic name")
        self._check_alive()
        dds_name = topic_name if no_mangle else "rt" + self.resolve_topic_name(topic_name)
        return self._context.graph.endpoints_info(kind, dds_name, no_mangle)

    # -- for the graph and the executor
    def reader_gids(self) -> list:
        return [s.gid for s in self._subscriptions if s._reader is not None]

    def writer_gids(self) -> list:
        return [p.gid for p in self._publishers if p._writer is not None]

    def _check_alive(self):
        if self._destroyed:
            raise RuntimeError(f"node '{self._fqn}' was destroyed")
        self._context.ensure_ok()

    def _notify_executor(self):
        executor = self._executor_ref() if self._executor_ref else None
        if executor is not None:
            executor.mark_dirty()

    def __repr__(self):
        return f"<fdi_monitor DDS Node {self._fqn}>"
