"""QoS: named profiles, DDS request/offer matching on real endpoints, discovery QoS."""
import time

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime import qos

# These tests exercise the DDS backend itself, whatever backend the host would pick.
pytestmark = pytest.mark.usefixtures("dds_backend")



@pytest.fixture
def node():
    runtime.init(["test_runtime_qos"])
    n = runtime.create_node("qos_probe")
    yield n
    runtime.shutdown()


def test_named_profiles_are_the_ros_ones():
    assert (qos.DEFAULT.reliability, qos.DEFAULT.history, qos.DEFAULT.depth,
            qos.DEFAULT.durability) == ("reliable", "keep_last", 10, "volatile")
    assert (qos.SENSOR_DATA.reliability, qos.SENSOR_DATA.depth) == ("best_effort", 5)
    assert (qos.RELIABLE_KEEP_ALL.reliability, qos.RELIABLE_KEEP_ALL.history) == ("reliable", "keep_all")
    assert qos.profile("Sensor_Data") is qos.SENSOR_DATA
    assert qos.as_profile(7) == qos.QoSProfile(depth=7)
    with pytest.raises(ValueError, match="unknown QoS profile 'nope'"):
        qos.profile("nope")
    with pytest.raises(ValueError, match="reliability='sometimes'"):
        qos.QoSProfile(reliability="sometimes")
    with pytest.raises(ValueError, match="depth=0"):
        qos.QoSProfile(depth=0)


def _matched(node, writer_qos, reader_qos, topic):
    Vector3 = runtime.messages().geometry_msgs.Vector3
    got = []
    sub = node.create_subscription(Vector3, topic, got.append, reader_qos)
    pub = node.create_publisher(Vector3, topic, writer_qos)
    # discovery of local endpoints is immediate; give it a generous window anyway
    runtime.spin_until(lambda: pub.get_subscription_count() > 0, node, 1.0)
    matched = pub.get_subscription_count() == 1 and sub.get_publisher_count() == 1
    pub.publish(Vector3(x=1.0))
    runtime.spin_until(lambda: got, node, 0.5 if not matched else 5.0)
    return matched, len(got)


@pytest.mark.parametrize("writer,reader,expected", [
    (qos.SENSOR_DATA, qos.DEFAULT, False),             # best effort writer, reliable reader
    (qos.DEFAULT, qos.SENSOR_DATA, True),              # reliable writer, best effort reader
    (qos.DEFAULT, qos.DEFAULT, True),
    (qos.RELIABLE_KEEP_ALL, qos.RELIABLE_KEEP_ALL, True),
    (qos.DEFAULT, qos.TRANSIENT_LOCAL, False),         # volatile writer, transient-local reader
    (qos.TRANSIENT_LOCAL, qos.DEFAULT, True),
])
def test_dds_matching_follows_request_offer(node, writer, reader, expected):
    topic = f"qos_{writer.reliability}_{writer.durability}_{reader.reliability}_{reader.durability}_{writer.history}"
    matched, received = _matched(node, writer, reader, topic)
    assert matched is expected
    assert received == (1 if expected else 0)
    assert qos.compatible(writer, reader) is expected   # the pure rule agrees with DDS


def test_transient_local_delivers_to_late_joiner(node):
    Vector3 = runtime.messages().geometry_msgs.Vector3
    pub = node.create_publisher(Vector3, "latched", qos.TRANSIENT_LOCAL)
    pub.publish(Vector3(x=42.0))
    got = []
    node.create_subscription(Vector3, "latched", got.append, qos.TRANSIENT_LOCAL)
    assert runtime.spin_until(lambda: got, node, 5.0)
    assert got[0].x == 42.0


def test_endpoint_qos_seen_in_discovery(node):
    """USER_DATA typehash, XCDR1, reliability/history/durability as rmw_cyclonedds sets them."""
    from cyclonedds.core import Policy

    msgs = runtime.messages()
    cls = msgs.diagnostic_msgs.DiagnosticArray
    node.create_publisher(cls, "/diagnostics", qos.RELIABLE_KEEP_ALL)
    node.create_subscription(msgs.geometry_msgs.Vector3Stamped, "sensed", lambda m: None, qos.SENSOR_DATA)
    deadline = time.monotonic() + 5.0
    eps = {}
    while time.monotonic() < deadline and len(eps) < 2:
        eps = {t: (ty, q) for t, ty, q, _k in node.context.graph.endpoints("both")
               if t in ("rt/diagnostics", "rt/sensed")}
        time.sleep(0.01)
    type_name, q = eps["rt/diagnostics"]
    assert type_name == "diagnostic_msgs::msg::dds_::DiagnosticArray_"
    assert q[Policy.Userdata].data == f"typehash={cls.__type_hash__};".encode()
    assert q[Policy.Reliability] == Policy.Reliability.Reliable(max_blocking_time=2**63 - 1)
    assert q[Policy.History] == Policy.History.KeepAll
    assert q[Policy.Durability] == Policy.Durability.Volatile
    assert q[Policy.DataRepresentation].use_cdrv0_representation
    assert not q[Policy.DataRepresentation].use_xcdrv2_representation
    type_name, q = eps["rt/sensed"]
    assert type_name == "geometry_msgs::msg::dds_::Vector3Stamped_"
    assert q[Policy.Reliability] == Policy.Reliability.BestEffort
    assert q[Policy.History] == Policy.History.KeepLast(5)
    assert q[Policy.Userdata].data == \
        f"typehash={msgs.geometry_msgs.Vector3Stamped.__type_hash__};".encode()
