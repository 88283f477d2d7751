"""Cross-vendor interoperability, real OS processes on loopback: the project's nodes on the
Cyclone DDS backend and on real rclpy (ROS 2 Jazzy, Fast DDS) in one ROS graph.

* rclpy (this process, a plain ``rclpy`` node on Fast DDS) receives every sample a DDS-backend
  simulator publishes, and rclpy's graph API lists the DDS-backend node, its topics, their
  types and the type hashes rosidl computes;
* simulator → observer → recorder with the backends mixed both ways; the observer accepts
  every sample, and every message the recorder wrote decodes with
  ``rclpy.serialization.deserialize_message`` into the rosidl class with the values rosbags
  decodes from the same bytes.

Skipped where rclpy is not installed (the ROS 2 run of ``make test`` requires it).
"""
import dataclasses
import math
import re
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from _processes import REPO, Proc, backend_env  # noqa: E402

from fdi_monitor.runtime._typeinfo import TYPE_INFO  # noqa: E402

ENTRY = [sys.executable, "-m", "fdi_monitor.nodes.entry"]
PARAMS = ["--ros-args", "--params-file", str(REPO / "config" / "dfim_nodes.yaml")]
SIM_TOPICS = {"/dfim/measurement", "/dfim/input", "/dfim/truth/output", "/dfim/truth/fault"}


@pytest.fixture
def rclpy_node():
    """A plain rclpy node (not the runtime's adapter), in its own context."""
    context = rclpy.context.Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node("cross_vendor_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=context)


def _spin_until(executor, predicate, timeout_s):
    end = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return predicate()


def _stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_rclpy_receives_dds_simulator_and_sees_its_graph(rclpy_node):
    from geometry_msgs.msg import Vector3Stamped

    node, executor = rclpy_node
    reliable = rclpy.qos.QoSProfile(depth=0, history=rclpy.qos.HistoryPolicy.KEEP_ALL,
                                    reliability=rclpy.qos.ReliabilityPolicy.RELIABLE)
    got = {"/dfim/measurement": [], "/dfim/input": []}
    for topic, sink in got.items():
        node.create_subscription(Vector3Stamped, topic, sink.append, reliable)
    n = 3000
    sim = Proc([*ENTRY, "dfim_simulator", *PARAMS, "-p", f"duration_s:={n / 1000}",
                "-p", "wait_for_subscribers:=1", "-p", "wait_timeout_s:=120.0"],
               env=backend_env("dds"), cwd=REPO)
    try:
        # rclpy's graph: the DDS-backend node, its topics, types and rosidl's type hashes
        def sees_simulator():
            names = node.get_node_names_and_namespaces()
            return ("dfim_simulator", "/") in names and all(
                node.get_publishers_info_by_topic(t) for t in SIM_TOPICS)

        assert _spin_until(executor, sees_simulator, 120), sim.output
        types = dict(node.get_topic_names_and_types())
        for topic in SIM_TOPICS:
            assert types[topic] == ["geometry_msgs/msg/Vector3Stamped"], topic
            [info] = node.get_publishers_info_by_topic(topic)
            assert (info.node_name, info.node_namespace) == ("dfim_simulator", "/")
            assert info.topic_type == "geometry_msgs/msg/Vector3Stamped"
            assert str(info.topic_type_hash) == TYPE_INFO[info.topic_type]["hash"]
            assert info.qos_profile.reliability == rclpy.qos.ReliabilityPolicy.RELIABLE
        assert _spin_until(executor, lambda: all(len(v) >= n for v in got.values()), 180), \
            ({t: len(v) for t, v in got.items()}, sim.output)
        assert sim.wait(120) == 0, sim.output
    finally:
        sim.kill()
    for topic, msgs in got.items():
        stamps = [_stamp_ns(m) for m in msgs]
        assert len(msgs) == n and stamps == sorted(set(stamps)), topic   # all, in order, once
        assert all(m.header.frame_id == "dfim" for m in msgs)
        assert all(math.isfinite(m.vector.x) for m in msgs)


def _wait_until_written(bag_dir, quiet_s=4.0, limit_s=240.0):
    """Until the bag's files stopped growing for ``quiet_s`` (the recorder closes a chunk at
    least every second while it still has messages to write)."""
    def size():
        return sum(f.stat().st_size for f in bag_dir.rglob("*") if f.is_file())

    end = time.monotonic() + limit_s
    last, since = size(), time.monotonic()
    while time.monotonic() < end:
        time.sleep(0.5)
        now = size()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
    raise AssertionError(f"{bag_dir} still growing after {limit_s} s")


def _summary(text):
    found = re.search(r"(\d+) samples received, (\d+) accepted, (\d+) rejected", text)
    assert found, text
    return [int(g) for g in found.groups()]


def _plain(value):
    """Field values of a rosidl message or a rosbags message as plain Python values."""
    if hasattr(value, "get_fields_and_field_types"):           # rosidl
        # a `byte` field is bytes of length 1 in rosidl's Python classes, an int in rosbags'
        return {name: ord(getattr(value, name)) if kind == "octet" else _plain(getattr(value, name))
                for name, kind in value.get_fields_and_field_types().items()}
    if dataclasses.is_dataclass(value):                        # rosbags
        # its dataclasses also list __msgtype__ and the constants (upper case in ROS)
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not f.name.startswith("__") and not f.name.isupper()}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _check_bag(bag_dir, expected_topics):
    """Every recorded message: rclpy's decoding equals rosbags' decoding; counts per topic."""
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from fdi_monitor.runtime.rclpy_backend import get_message_class

    store = get_typestore(Stores.ROS2_JAZZY)
    counts = {}
    with Reader(bag_dir) as reader:
        for connection, _timestamp, raw in reader.messages():
            theirs = deserialize_message(raw, get_message_class(connection.msgtype))
            reference = store.deserialize_cdr(raw, connection.msgtype)
            assert _plain(theirs) == _plain(reference), connection.topic
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert expected_topics <= set(counts), counts
    return counts


@pytest.mark.parametrize("simulator_backend, observer_backend, recorder_backend", [
    ("rclpy", "dds", "rclpy"),
    ("dds", "rclpy", "dds"),
])
def test_mixed_backends_simulator_observer_recorder(tmp_path, simulator_backend,
                                                    observer_backend, recorder_backend):
    n = 3000
    bag = tmp_path / "bag"
    recorder = Proc([*ENTRY, "recorder", *PARAMS, "-p", f"output:={bag}",
                     "-p", "topic_regex:=/dfim/.*|/diagnostics"],
                    env=backend_env(recorder_backend), cwd=tmp_path)
    observer = Proc([*ENTRY, "dfim_observer", *PARAMS], env=backend_env(observer_backend),
                    cwd=tmp_path)
    sim = None
    try:
        assert observer.wait_for(lambda line: "inputs /dfim/measurement" in line, 300), \
            observer.output
        sim = Proc([*ENTRY, "dfim_simulator", *PARAMS, "-p", f"duration_s:={n / 1000}",
                    "-p", "wait_for_subscribers:=2", "-p", "wait_for_truth_subscribers:=1",
                    "-p", "wait_timeout_s:=120.0"], env=backend_env(simulator_backend),
                   cwd=tmp_path)
        assert sim.wait(300) == 0, sim.output
        assert observer.wait_for(lambda line: "STALE: no input for" in line, 180), \
            observer.output
        assert observer.interrupt(60) == 0, observer.output
        _wait_until_written(bag)              # the recorder has caught up with its readers
        assert recorder.interrupt(60) == 0, recorder.output
    finally:
        for proc in (sim, observer, recorder):
            if proc is not None:
                proc.kill()
    assert f"published {n} samples" in sim.output, sim.output
    assert _summary(observer.output) == [n, n, 0], observer.output
    for proc in (sim, observer, recorder):
        assert "Traceback" not in proc.output, proc.output
    counts = _check_bag(bag, SIM_TOPICS | {"/diagnostics"})
    assert all(counts[t] == n for t in SIM_TOPICS), counts
