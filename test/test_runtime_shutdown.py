"""Shutdown never loses a sample: every sample taken from DDS reaches its callback, and after
a requested shutdown (signal or ``request_shutdown``) the samples the readers already hold
are delivered before the readers are destroyed (DDS backend, real Cyclone DDS on loopback).

Determinism: the publisher is in this process and ``wait_for_acknowledgments`` returns only
once the reliable reader holds every sample, so the reader's content is known exactly when
spinning starts; the shutdown is triggered from inside the first callback.
"""
import os
import signal
import subprocess
import sys

import pytest

from fdi_monitor import runtime


@pytest.fixture
def rt():
    previous = runtime.select_backend("dds")
    runtime.init(["test_runtime_shutdown"])
    yield runtime
    runtime.shutdown()
    runtime.select_backend(previous)


def _burst(node, topic, n, callback):
    """Subscription + publisher on ``topic``; ``n`` samples (stamp.sec = index) held by the
    reader when this returns."""
    V = runtime.messages().geometry_msgs.Vector3Stamped
    sub = node.create_subscription(V, topic, callback, runtime.qos.RELIABLE_KEEP_ALL)
    pub = node.create_publisher(V, topic, runtime.qos.RELIABLE_KEEP_ALL)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, [node], 10.0)
    for i in range(n):
        msg = V()
        msg.header.stamp.sec = i
        pub.publish(msg)
    assert pub.wait_for_acknowledgments(10.0)
    return sub, pub


def test_sigint_inside_a_batch_delivers_the_batch_and_the_rest_at_shutdown(rt):
    """SIGINT arrives while the first sample of a batch is processed: the batch already
    taken is delivered in full, and runtime.shutdown() delivers what the reader still
    holds (the whole burst, in order)."""
    node = runtime.create_node("sigint_sub")
    got = []

    def on_msg(msg):
        got.append(msg.header.stamp.sec)
        if len(got) == 1:
            os.kill(os.getpid(), signal.SIGINT)   # the runtime's handler runs right here

    n = 300    # more than one take batch
    _burst(node, f"shutdown/sigint_{os.getpid()}", n, on_msg)
    runtime.spin(node)                     # returns because of the SIGINT
    assert node.context.signal_received == signal.SIGINT
    assert got == list(range(len(got)))
    assert 1 < len(got) < n, f"spin delivered {len(got)}: the taken batch must be delivered"
    runtime.shutdown()
    assert got == list(range(n))


def test_request_shutdown_drains_every_subscription(rt):
    node = runtime.create_node("drain_sub")
    first, second = [], []

    def on_first(msg):
        first.append(msg.header.stamp.sec)
        runtime.request_shutdown()

    _burst(node, f"shutdown/a_{os.getpid()}", 70, on_first)
    _burst(node, f"shutdown/b_{os.getpid()}", 90, lambda m: second.append(m.header.stamp.sec))
    runtime.spin(node)
    assert len(second) < 90                 # the shutdown came before b was served in full
    runtime.shutdown()
    assert first == list(range(70)) and second == list(range(90))


def test_drain_is_bounded_and_only_after_a_requested_shutdown(rt):
    node = runtime.create_node("bounded_sub")
    got = []
    _burst(node, f"shutdown/c_{os.getpid()}", 20, lambda m: got.append(m.header.stamp.sec))
    executor = runtime._get_backend().executor()
    executor.add_node(node)
    assert executor.drain(0.0) == 0 and got == []          # no time: nothing delivered
    with pytest.raises(ValueError, match="drain_timeout_sec"):
        runtime.shutdown(drain_timeout_sec=-1.0)
    runtime.shutdown()                     # no shutdown was requested: no callback runs
    assert got == []


def test_drain_timeout_zero_at_shutdown_delivers_nothing_more(rt):
    node = runtime.create_node("nodrain_sub")
    got = []

    def on_msg(msg):
        got.append(msg.header.stamp.sec)
        runtime.request_shutdown()

    _burst(node, f"shutdown/d_{os.getpid()}", 200, on_msg)
    runtime.spin(node)
    delivered = len(got)
    runtime.shutdown(drain_timeout_sec=0.0)
    assert got == list(range(delivered)) and delivered < 200


def test_listener_process_sigint_after_burst_counts_everything(rt):
    """A listener process gets a burst; SIGINT as soon as its reader acknowledged all of it:
    the summary it prints after shutdown counts every sample."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", FDI_MONITOR_BACKEND="dds",
               PYTHONUNBUFFERED="1")
    topic = f"shutdown/proc_{os.getpid()}"
    proc = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.smoke", "listener",
                             "--ros-args", "-p", "expected:=0", "-p", "timeout:=0.0",
                             "-p", f"topic:={topic}"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        node = runtime.create_node("burst_pub")
        V = runtime.messages().geometry_msgs.Vector3Stamped
        pub = node.create_publisher(V, topic, runtime.qos.RELIABLE_KEEP_ALL)
        assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, [node], 30.0)
        from fdi_monitor.nodes.smoke import expected_values

        n = 1500
        for i in range(n):
            x, y, z, frame = expected_values(i)
            msg = V()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = frame
            msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
            pub.publish(msg)
        assert pub.wait_for_acknowledgments(20.0)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out[-2000:]
    assert f"SMOKE OK: received {n}/-" in out, out[-2000:]


def test_publish_after_shutdown_is_a_clear_error(rt):
    """A publisher kept past ``runtime.shutdown()`` never writes on a deleted writer: it
    raises ``RuntimeShutdown`` naming the topic."""
    from fdi_monitor.runtime.dds import RuntimeShutdown

    node = runtime.create_node("late_pub")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    pub = node.create_publisher(V, "shutdown/late", runtime.qos.DEFAULT)
    pub.publish(V())
    runtime.shutdown()
    with pytest.raises(RuntimeShutdown, match="/shutdown/late"):
        pub.publish(V())


def test_node_processes_end_cleanly_on_sigterm(rt):
    """Simulator, observer and recorder processes on the DDS backend: SIGTERM while data
    flows ends each with exit 0 and nothing on stderr but their own log lines."""
    sig = signal.SIGTERM
    import tempfile
    from pathlib import Path

    bin_dir = Path(sys.executable).parent
    env = dict(os.environ, FDI_MONITOR_BACKEND="dds", PYTHONUNBUFFERED="1")
    node = runtime.create_node("signal_watch")
    got = []
    node.create_subscription(runtime.messages().geometry_msgs.Vector3Stamped, "/dfim/observer/residual",
                             got.append, runtime.qos.RELIABLE_KEEP_ALL)
    with tempfile.TemporaryDirectory() as tmp:
        cmds = {"observer": [str(bin_dir / "dfim_observer")],
                "recorder": [str(bin_dir / "recorder"), "--ros-args", "-p", f"output:={tmp}/bag",
                             "-p", "topics:=[/dfim/measurement]"],
                "simulator": [str(bin_dir / "dfim_simulator"), "--ros-args",
                              "-p", "start_delay_s:=0.5", "-p", "wait_for_subscribers:=2"]}
        procs = {name: subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True)
                 for name, cmd in cmds.items()}
        try:
            assert runtime.spin_until(lambda: len(got) >= 200, node, 60.0), len(got)
        finally:
            results = {}
            for name in ("simulator", "observer", "recorder"):
                procs[name].send_signal(sig)
                out, err = procs[name].communicate(timeout=60)
                results[name] = (procs[name].returncode, err)
    for name, (code, err) in results.items():
        assert code == 0, (name, err[-2000:])
        assert "Traceback" not in err and "context" not in err, (name, err[-2000:])
        assert all(line.startswith("[") for line in err.splitlines() if line.strip()), \
            (name, err[-2000:])


def test_wait_for_all_acked_is_rclpys_name(rt):
    """``Publisher.wait_for_all_acked(Duration)`` (rclpy's name) waits as
    ``wait_for_acknowledgments(seconds)`` does."""
    node = runtime.create_node("acked")
    _sub, pub = _burst(node, f"shutdown/acked_{os.getpid()}", 50, lambda _m: None)
    assert pub.wait_for_all_acked(runtime.Duration(seconds=5))
    assert pub.wait_for_all_acked()
