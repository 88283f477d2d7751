"""The DDS backend's ROS graph with several participants, and the QoS it reports.

Real OS processes over Cyclone DDS on loopback: every node of every participant is listed
and owns its endpoints (``ros_discovery_info`` is keyless, one sample per participant must
be kept), also on the first query after start; the history of a publisher whose vendor
does not announce it is reported as unknown, as rmw does.
"""
import os
import subprocess
import sys
import time

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime.dds import TopicEndpointTypeEnum
from fdi_monitor.runtime.dds.graph import NODE_NAME_UNKNOWN, qos_profile_from_dds

pytestmark = pytest.mark.usefixtures("dds_backend")

LISTENERS = ("graph_a", "graph_b", "graph_c")


def _start_listeners(topic):
    env = dict(os.environ, FDI_MONITOR_BACKEND="dds")
    return [subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.smoke", "listener",
                              "--ros-args", "-p", "expected:=0", "-p", "timeout:=0.0",
                              "-p", f"topic:={topic}", "-r", f"__node:={name}"],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            for name in LISTENERS]


def _stop(procs):
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.communicate(timeout=60)


def test_three_participants_all_nodes_and_owners_listed():
    topic = f"graph/t_{os.getpid()}"
    procs = _start_listeners(topic)
    try:
        runtime.init(["test_runtime_graph"])
        node = runtime.create_node("graph_watcher")
        want = {(name, "/") for name in LISTENERS} | {("graph_watcher", "/")}

        def all_seen():
            subs = node.get_subscriptions_info_by_topic(topic)
            return (want <= set(node.get_node_names_and_namespaces()) and len(subs) == 3
                    and all(s.node_name != NODE_NAME_UNKNOWN for s in subs))

        assert runtime.spin_until(all_seen, node, 40.0), (
            node.get_node_names_and_namespaces(),
            [(s.node_name, s.endpoint_type) for s in node.get_subscriptions_info_by_topic(topic)])
        subs = node.get_subscriptions_info_by_topic(topic)
        assert sorted(s.node_name for s in subs) == list(LISTENERS)
        assert all(s.endpoint_type == TopicEndpointTypeEnum.SUBSCRIPTION for s in subs)
        # a fresh participant: its first query, made after discovery had time to run,
        # already lists every remote node (the graph readers exist from the start)
        runtime.shutdown()
        runtime.init(["test_runtime_graph_again"])
        fresh = runtime.create_node("graph_second")
        time.sleep(3.0)
        assert want - {("graph_watcher", "/")} <= set(fresh.get_node_names_and_namespaces())
        # a participant that leaves takes its nodes with it
        procs[0].terminate()
        procs[0].communicate(timeout=60)
        assert runtime.spin_until(
            lambda: ("graph_a", "/") not in fresh.get_node_names_and_namespaces(), fresh, 20.0)
        assert {("graph_b", "/"), ("graph_c", "/")} <= set(fresh.get_node_names_and_namespaces())
    finally:
        _stop(procs)
    for proc in procs:
        assert proc.returncode == 0


def test_history_not_announced_is_unknown():
    from cyclonedds.core import Policy, Qos

    # what Cyclone's discovery gives for a Fast DDS publisher: no History policy
    profile = qos_profile_from_dds(Qos(Policy.Reliability.Reliable(0), Policy.Durability.Volatile))
    assert (profile.history, profile.depth) == ("unknown", 0)
    assert profile.reliability == "reliable" and profile.durability == "volatile"
    assert qos_profile_from_dds(Qos(Policy.History.KeepLast(7))).depth == 7
    assert qos_profile_from_dds(Qos(Policy.History.KeepAll)).history == "keep_all"
    with pytest.raises(ValueError, match="unknown"):
        runtime.qos.to_dds_qos(runtime.QoSProfile(history="unknown", depth=0))
