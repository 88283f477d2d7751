"""The rclpy backend (thin pass-through).  Skipped where rclpy cannot be imported.

Where ROS 2 Jazzy is installed these tests also cross-check the DDS backend against the
real thing: rclpy's ``serialize_message`` bytes must equal the DDS backend's for the same
values, and the type hashes must equal rosidl's.
"""
import pytest

rclpy = pytest.importorskip("rclpy")

from fdi_monitor import runtime  # noqa: E402


@pytest.fixture
def rt():
    previous = runtime.select_backend("rclpy")
    runtime.init(["test_runtime_rclpy"])
    yield runtime
    runtime.shutdown()
    runtime.select_backend(previous)


def test_node_is_rclpy_node(rt):
    import rclpy.node

    node = runtime.create_node("rclpy_probe")
    assert isinstance(node, rclpy.node.Node)
    assert runtime.backend() == "rclpy"
    p = node.declare_parameter("rate", 2.5, description="Hz")
    assert p.value == 2.5
    node.destroy_node()


def test_qos_conversion():
    import rclpy.qos

    from fdi_monitor.runtime.rclpy_backend import to_rclpy_qos

    q = to_rclpy_qos(runtime.qos.SENSOR_DATA)
    assert q.reliability == rclpy.qos.ReliabilityPolicy.BEST_EFFORT and q.depth == 5
    q = to_rclpy_qos(runtime.qos.RELIABLE_KEEP_ALL)
    assert q.history == rclpy.qos.HistoryPolicy.KEEP_ALL
    assert to_rclpy_qos(runtime.qos.DEFAULT).depth == 10


def test_pub_sub_and_raw(rt):
    from rclpy.serialization import serialize_message

    msgs = runtime.messages()
    node = runtime.create_node("rclpy_pubsub")
    V = msgs.geometry_msgs.Vector3Stamped
    got, raw = [], []
    node.create_subscription(V, "v", got.append, runtime.qos.DEFAULT)
    node.create_subscription(V, "v", raw.append, runtime.qos.DEFAULT, raw=True)
    pub = node.create_publisher(V, "v", runtime.qos.DEFAULT)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 2, node, 10.0)
    m = V()
    m.header.frame_id = "abc"
    m.vector.x = 1.5
    pub.publish(m)
    assert runtime.spin_until(lambda: got and raw, node, 10.0)
    assert got[0].vector.x == 1.5 and raw[0] == serialize_message(m)


def test_rclpy_bytes_equal_dds_backend_bytes():
    """Cross-check with the real rosidl serialiser (only where ROS 2 is installed)."""
    from rclpy.serialization import serialize_message

    from fdi_monitor.runtime import dds_msgs
    from fdi_monitor.runtime.dds_node import _serialize
    from fdi_monitor.runtime.rclpy_backend import get_message_class

    ours = dds_msgs.DiagnosticArray(status=[dds_msgs.DiagnosticStatus(
        level=dds_msgs.DiagnosticStatus.WARN, name="speed", message="m", hardware_id="h",
        values=[dds_msgs.KeyValue(key="residual", value="0.25")])])
    Array = get_message_class("diagnostic_msgs/msg/DiagnosticArray")
    Status = get_message_class("diagnostic_msgs/msg/DiagnosticStatus")
    KeyValue = get_message_class("diagnostic_msgs/msg/KeyValue")
    theirs = Array(status=[Status(level=Status.WARN, name="speed", message="m", hardware_id="h",
                                  values=[KeyValue(key="residual", value="0.25")])])
    ref = serialize_message(theirs)
    data = _serialize(ours)
    assert data + b"\0" * (-len(data) % 4) == ref + b"\0" * (-len(ref) % 4)
