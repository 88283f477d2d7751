"""The Cyclone DDS backend: rclpy-shaped nodes on ROS 2 wire conventions.

One DDS DomainParticipant per process holds every node (:mod:`.context`); nodes announce
themselves on ``ros_discovery_info`` and the graph is read back from it and from DDS
discovery (:mod:`.graph`).  A node (:mod:`.node`) owns publishers, subscriptions and
timers (:mod:`.endpoints`); what a subscription cannot read is reported by :mod:`.events`;
callbacks run in the thread that spins a single-threaded executor (:mod:`.executor`).
Topics are ``rt/<fully qualified name>`` with the ROS 2 DDS type names; readers and
writers use XCDR1 and carry ``typehash=RIHS01_…;`` in USER_DATA.  ``docs/runtime.md``
describes the whole.
"""
from fdi_monitor.runtime.dds.context import Context, RuntimeShutdown, discovery_config_xml
from fdi_monitor.runtime.dds.endpoints import Publisher, Subscription, Timer, serialize
from fdi_monitor.runtime.dds.executor import Executor
from fdi_monitor.runtime.dds.graph import TopicEndpointInfo, TopicEndpointTypeEnum
from fdi_monitor.runtime.dds.log import Logger
from fdi_monitor.runtime.dds.node import Node, Parameter

__all__ = ["Context", "Executor", "Logger", "Node", "Parameter", "Publisher", "RuntimeShutdown",
           "Subscription", "Timer", "TopicEndpointInfo", "TopicEndpointTypeEnum",
           "discovery_config_xml", "serialize"]
