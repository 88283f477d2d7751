"""The rclpy backend (thin pass-through).  Skipped where rclpy cannot be imported (the
ROS 2 run of ``make test`` installs it and makes a missing rclpy an error).

These tests also cross-check the DDS backend against the real thing: what one encodes the
other decodes to the same values.  Bytes are not compared: rclpy (Fast DDS's serialiser)
leaves CDR alignment padding uninitialised.
"""
import os
import signal
import subprocess
import sys
import textwrap
import time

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
    assert got[0].vector.x == 1.5
    assert runtime.deserialize_message(raw[0], V) == m
    assert runtime.deserialize_message(serialize_message(m), V) == m


def test_rclpy_bytes_equal_dds_backend_bytes():
    """Cross-check with the real rosidl serialiser (only where ROS 2 is installed)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from fdi_monitor.runtime import dds_msgs
    from fdi_monitor.runtime.dds import serialize as _serialize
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
    assert len(data) + (-len(data) % 4) == len(ref) + (-len(ref) % 4)
    assert deserialize_message(data, Array) == theirs          # ours, decoded by rosidl
    assert type(ours).deserialize(ref) == ours                  # rosidl's, decoded by ours



# ------------------------------------------------------------------ argument errors
@pytest.mark.parametrize("ros_args, match", [
    (["-p", "x"], r"-p 'x': expected 'name:=value'"),
    (["--params-file", "/no/such/params.yaml"], r"--params-file '/no/such/params.yaml': no such"),
    (["-r"], r"-r: missing value"),
])
def test_malformed_ros_args_raise_ros_args_error(rclpy_backend, ros_args, match):
    """One line naming the argument, as on the DDS backend (rclpy alone: RCLError)."""
    with pytest.raises(runtime.RosArgsError, match=match) as info:
        runtime.init(["probe", "--ros-args", *ros_args])
    assert "\n" not in str(info.value)
    assert not runtime.ok()
    runtime.init(["probe"])                      # a failed init leaves nothing behind


def test_int_for_double_parameter_is_a_parameter_error(rclpy_backend):
    """ROS 2's static parameter typing rejects 2 for a double; one clear line says so."""
    runtime.init(["probe", "--ros-args", "-p", "stale_timeout_s:=2"])
    node = runtime.create_node("param_probe")
    with pytest.raises(runtime.ParameterError,
                       match=r"'stale_timeout_s' of node '/param_probe': value 2 has type "
                             r"INTEGER, expected DOUBLE \(write 2.0"):
        node.declare_parameter("stale_timeout_s", 1.0)
    assert node.declare_parameter("other", 1.0).value == 1.0


# ------------------------------------------------------------------ backend-neutral helpers
@pytest.mark.parametrize("name", ["rclpy", "dds"])
def test_wait_for_acknowledgments_and_codec_on_both_backends(name):
    """``runtime.wait_for_acknowledgments``: every sample written before it returns True is
    with the reliable subscription (nothing lost by a publisher that exits next)."""
    previous = runtime.select_backend(name)
    try:
        runtime.init(["probe"])
        assert runtime.describe_backend().startswith(
            "backend: rclpy (rmw_" if name == "rclpy" else "backend: Cyclone DDS")
        node = runtime.create_node(f"ack_probe_{name}")
        V = runtime.messages().geometry_msgs.Vector3Stamped
        got = []
        node.create_subscription(V, "acked", got.append, runtime.qos.RELIABLE_KEEP_ALL)
        pub = node.create_publisher(V, "acked", runtime.qos.RELIABLE_KEEP_ALL)
        assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, node, 10.0)
        for k in range(200):
            m = V()
            m.vector.x = float(k)
            pub.publish(m)
        assert runtime.wait_for_acknowledgments(pub, 10.0)
        assert runtime.spin_until(lambda: len(got) == 200, node, 10.0)
        assert [g.vector.x for g in got] == [float(k) for k in range(200)]
        data = runtime.serialize_message(got[-1])
        assert runtime.deserialize_message(data, V) == got[-1]
        with pytest.raises(ValueError, match="timeout_s"):
            runtime.wait_for_acknowledgments(pub, -1.0)
    finally:
        runtime.shutdown()
        runtime.select_backend(previous)


# ------------------------------------------------------------------ signals
_PUBLISH_UNTIL_SIGNAL = textwrap.dedent("""
    import sys
    from fdi_monitor import runtime

    runtime.init(sys.argv)
    print(runtime.describe_backend(), flush=True)
    node = runtime.create_node("signal_probe")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    pub = node.create_publisher(V, "signal_probe", runtime.qos.RELIABLE_KEEP_ALL)
    node.create_timer(0.005, lambda: pub.publish(V()))
    print("ready", flush=True)
    n = 0
    while runtime.ok():                    # a simulator's loop: publish until asked to stop
        pub.publish(V())
        n += 1
        runtime.spin_once(node, 0.001)
    pub.publish(V())                       # still allowed: the context is valid until shutdown
    print("acknowledged", runtime.wait_for_acknowledgments(pub, 5.0), flush=True)
    node.get_logger().info(f"published {n}")
    runtime.shutdown()
    node.get_logger().info("after shutdown")
""")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_lets_the_process_finish_and_exit_0(signum):
    """SIGTERM/SIGINT under rclpy: the loop ends, the publisher still publishes and waits for
    acknowledgements, nothing logs to /rosout on an invalid context, exit code 0 (rclpy's own
    handlers shut the context down inside the signal: "publisher's context is invalid")."""
    env = dict(os.environ, FDI_MONITOR_BACKEND="rclpy")
    proc = subprocess.Popen([sys.executable, "-c", _PUBLISH_UNTIL_SIGNAL], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            restore_signals=True)   # SIGINT not ignored in the child
    try:
        assert proc.stdout.readline().startswith("backend: rclpy (rmw_")
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.0)
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert "acknowledged True" in out and "after shutdown" in out, out
    assert "Traceback" not in out and "context is invalid" not in out, out


_SLOW_READER = textwrap.dedent("""
    import sys, time
    from fdi_monitor import runtime

    runtime.init(sys.argv)
    node = runtime.create_node("slow_reader")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    got = []
    node.create_subscription(V, sys.argv[1], lambda m: got.append(m.vector.x),
                             runtime.qos.RELIABLE_KEEP_ALL)
    print("ready", flush=True)
    time.sleep(float(sys.argv[3]))          # not reading: the publisher's history fills up
    runtime.spin_until(lambda: len(got) >= int(sys.argv[2]), node, 120.0)
    print("received", len(got), "in order", got == [float(k) for k in range(len(got))], flush=True)
    runtime.shutdown()
""")


def test_reliable_publish_blocks_while_a_reader_is_slow(rclpy_backend):
    """A keep-all reliable publisher faster than its reader: publish waits (the runtime's
    reliable profiles have max_blocking_time = infinity) instead of rclpy's "Failed to
    publish: cannot publish data" after Fast DDS's 100 ms, and nothing is lost."""
    n, topic = 30_000, f"slow_reader_{os.getpid()}"
    runtime.init(["probe"])
    node = runtime.create_node("fast_writer")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    pub = node.create_publisher(V, topic, runtime.qos.RELIABLE_KEEP_ALL)
    reader = subprocess.Popen([sys.executable, "-c", _SLOW_READER, topic, str(n), "3.0"],
                              env=dict(os.environ, FDI_MONITOR_BACKEND="rclpy"), text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        assert reader.stdout.readline().strip() == "ready"
        assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, node, 30.0)
        m = V()
        for k in range(n):
            m.vector.x = float(k)
            pub.publish(m)
        assert runtime.wait_for_acknowledgments(pub, 60.0)
        out, _ = reader.communicate(timeout=120)
    finally:
        reader.kill()
    assert f"received {n} in order True" in out, out


def test_requested_shutdown_delivers_what_the_readers_hold(rclpy_backend):
    """After Ctrl-C / request_shutdown the samples already received are still delivered
    (as on the DDS backend), timers no longer fire; rclpy alone drops them."""
    runtime.init(["probe"])
    node = runtime.create_node("drain_probe")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    got, ticks = [], []
    node.create_subscription(V, "drained", got.append, runtime.qos.RELIABLE_KEEP_ALL)
    pub = node.create_publisher(V, "drained", runtime.qos.RELIABLE_KEEP_ALL)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, node, 10.0)
    for _ in range(500):
        pub.publish(V())
    assert runtime.wait_for_acknowledgments(pub, 10.0)   # all 500 are in the reader
    node.create_timer(0.001, lambda: ticks.append(1))
    runtime.request_shutdown()
    assert not runtime.ok()
    runtime.shutdown()
    assert len(got) == 500 and not ticks
