"""Graph queries with rclpy's shape on the DDS backend: ``get_publishers_info_by_topic`` /
``get_subscriptions_info_by_topic`` return the node, type, type hash, GID and QoS of every
endpoint seen by DDS discovery (real Cyclone DDS on loopback, this process and another)."""
import os
import subprocess
import sys

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime.dds import TopicEndpointTypeEnum


@pytest.fixture
def rt():
    previous = runtime.select_backend("dds")
    runtime.init(["test_runtime_endpoints"])
    yield runtime
    runtime.shutdown()
    runtime.select_backend(previous)


def _until(node, predicate, timeout=10.0):
    assert runtime.spin_until(predicate, [node], timeout)


def test_publishers_and_subscriptions_info_in_this_process(rt):
    V = runtime.messages().geometry_msgs.Vector3Stamped
    owner = runtime.create_node("owner", namespace="/grp")
    asker = runtime.create_node("asker", namespace="/grp")
    q1 = runtime.qos.QoSProfile(durability="transient_local", depth=7, deadline=0.5)
    q2 = runtime.qos.RELIABLE_KEEP_ALL.with_(reliability="best_effort", lifespan=2.0,
                                             liveliness_lease=3.0)
    topic = f"info_{os.getpid()}"
    p1 = owner.create_publisher(V, topic, q1)
    p2 = owner.create_publisher(V, topic, q2)
    s1 = owner.create_subscription(V, topic, lambda m: None, runtime.qos.SENSOR_DATA)
    _until(asker, lambda: len(asker.get_publishers_info_by_topic(topic)) == 2
           and len(asker.get_subscriptions_info_by_topic(topic)) == 1)
    # a relative name resolves in the asking node's namespace, as in rcl
    pubs = asker.get_publishers_info_by_topic(topic)
    assert [i.endpoint_gid for i in pubs] == sorted([p1.gid, p2.gid])
    by_gid = {bytes(i.endpoint_gid): i for i in pubs}
    for pub, qos in ((p1, q1), (p2, q2)):
        info = by_gid[bytes(pub.gid)]
        assert (info.node_name, info.node_namespace) == ("owner", "/grp")
        assert info.topic_type == "geometry_msgs/msg/Vector3Stamped"
        assert info.topic_type_hash == V.__type_hash__
        assert info.endpoint_type == TopicEndpointTypeEnum.PUBLISHER
        assert len(info.endpoint_gid) == 16
        assert info.qos_profile == qos
    (sub,) = asker.get_subscriptions_info_by_topic(f"/grp/{topic}")
    assert sub.endpoint_gid == s1.gid and sub.endpoint_type == TopicEndpointTypeEnum.SUBSCRIPTION
    assert sub.qos_profile == runtime.qos.SENSOR_DATA
    # no_mangle: the DDS names as they are
    (raw,) = asker.get_subscriptions_info_by_topic(f"rt/grp/{topic}", no_mangle=True)
    assert raw.topic_type == "geometry_msgs::msg::dds_::Vector3Stamped_"
    assert asker.get_publishers_info_by_topic(f"/other/{topic}") == []
    # a destroyed publisher disappears
    owner.destroy_publisher(p2)
    _until(asker, lambda: [i.endpoint_gid for i in asker.get_publishers_info_by_topic(topic)]
           == [p1.gid])
    with pytest.raises(ValueError, match="topic_name"):
        asker.get_publishers_info_by_topic("")


def test_endpoint_no_node_announced_is_unknown(rt):
    """A plain DDS writer (no node on ros_discovery_info) gets rmw_dds_common's names."""
    from cyclonedds.pub import DataWriter

    from fdi_monitor.runtime import qos as qos_mod

    node = runtime.create_node("asker")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    topic = f"/plain_{os.getpid()}"
    writer = DataWriter(node.context.participant, node.context.topic("rt" + topic, V),
                        qos_mod.to_dds_qos(runtime.qos.DEFAULT))
    _until(node, lambda: len(node.get_publishers_info_by_topic(topic)) == 1)
    (info,) = node.get_publishers_info_by_topic(topic)
    assert (info.node_name, info.node_namespace) == ("_NODE_NAME_UNKNOWN_",
                                                     "_NODE_NAMESPACE_UNKNOWN_")
    assert info.endpoint_gid == list(writer.get_guid().bytes)
    assert info.topic_type_hash == ""          # no typehash in its USER_DATA
    writer.__del__()


def test_publisher_of_another_process(rt):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", FDI_MONITOR_BACKEND="dds",
               PYTHONUNBUFFERED="1")
    topic = f"/remote_{os.getpid()}"
    # count 0 = unlimited, but it publishes nothing until a subscriber matches: only the graph
    proc = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.smoke", "talker",
                             "--ros-args", "-p", "count:=0", "-p", f"topic:={topic}",
                             "-p", "qos:=transient_local", "-r", "__ns:=/far"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        node = runtime.create_node("asker")
        _until(node, lambda: any(i.node_name == "smoke_talker"
                                 for i in node.get_publishers_info_by_topic(topic)), 30.0)
        (info,) = node.get_publishers_info_by_topic(topic)
        assert info.node_namespace == "/far"
        assert info.qos_profile == runtime.qos.TRANSIENT_LOCAL
        assert info.topic_type_hash == runtime.messages().geometry_msgs.Vector3Stamped.__type_hash__
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out


class _PublicOnly:
    """The node seen through its public API only (what node code may use)."""

    def __init__(self, node):
        self._node = node

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._node, name)


def test_recorder_offered_qos_uses_the_public_query(rt):
    from fdi_monitor.nodes.recorder import offered_qos

    node = runtime.create_node("rec_probe")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    topic = f"/offered_{os.getpid()}"
    node.create_publisher(V, topic, runtime.qos.TRANSIENT_LOCAL)
    node.create_publisher(V, topic, runtime.qos.SENSOR_DATA)
    view = _PublicOnly(node)
    _until(node, lambda: len(offered_qos(view, topic)) == 2)
    got = sorted((q.reliability, q.durability, q.history, q.depth) for q in offered_qos(view, topic))
    assert got == [("best_effort", "volatile", "keep_last", 5),
                   ("reliable", "transient_local", "keep_last", 1)]
