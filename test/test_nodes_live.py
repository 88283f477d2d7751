"""The observer node as its own OS process over DDS (loopback): bad input of every kind is
counted and reported as WARN with its reason, never crashes the node nor yields an
estimate for a rejected sample; silence turns every channel STALE."""
import math
import subprocess
import sys
import time

import pytest

from fdi_monitor import runtime
from fdi_monitor.pipeline import status as dg
from fdi_monitor.replay import decode

TS_NS = 2_000_000  # satellite: 500 Hz

WRONG_TYPE_PUBLISHER = """
import time
from fdi_monitor import runtime
runtime.init([])
node = runtime.create_node("wrong_type_publisher")
pub = node.create_publisher(runtime.messages().geometry_msgs.Vector3Stamped, "/satellite/imu", 10)
runtime.spin_until(lambda: False, [node], timeout_sec=20)
runtime.shutdown()
"""


@pytest.fixture(scope="module")
def observer_process():
    proc = subprocess.Popen(
        [sys.executable, "-m", "fdi_monitor.nodes.entry", "satellite_observer", "--ros-args",
         "-p", "stale_timeout_s:=0.6", "-p", "warn_hold_s:=0.05", "-p", "max_gap_samples:=50"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield proc
    proc.send_signal(2)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _imu(msgs, k, w):
    m = msgs.sensor_msgs.Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS_NS, 1_000_000_000)
    m.header.frame_id = "satellite"
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w
    return m


def _torque(msgs, k, tq):
    m = msgs.geometry_msgs.WrenchStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS_NS, 1_000_000_000)
    m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = tq
    return m


def test_bad_input_and_stale_over_dds(observer_process):
    runtime.init([])
    try:
        msgs = runtime.messages()
        node = runtime.create_node("bad_input_tester")
        q = runtime.qos.RELIABLE_KEEP_ALL
        pub_y = node.create_publisher(msgs.sensor_msgs.Imu, "/satellite/imu", q)
        pub_u = node.create_publisher(msgs.geometry_msgs.WrenchStamped, "/satellite/torque_command", q)
        diags, faults = [], []
        node.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics",
                                 lambda m: diags.append(dg.from_msg(m)), q)
        node.create_subscription(msgs.geometry_msgs.Vector3Stamped, "/satellite/observer/fault_estimate",
                                 lambda d: faults.append(decode("geometry_msgs/msg/Vector3Stamped", d)), q,
                                 raw=True)
        # the observer is up and talking to us: it reports STALE ("no input received yet")
        assert runtime.spin_until(lambda: any(r.level == dg.STALE for _, rs in diags for r in rs)
                                  and pub_y.get_subscription_count() > 0
                                  and pub_u.get_subscription_count() > 0, [node], timeout_sec=60)
        time.sleep(0.3)
        runtime.spin_once(node, timeout_sec=0.1)

        def send(k, w=(0.01, -0.01, 0.005), tq=(0.0, 0.0, 0.0)):
            pub_u.publish(_torque(msgs, k, tq))
            pub_y.publish(_imu(msgs, k, w))

        sent = []
        for k in range(300):
            send(k); sent.append(k)
        send(300, w=(0.01, math.nan, 0.005))              # NaN on channel y
        for k in range(301, 320):
            send(k); sent.append(k)
        send(319)                                          # duplicate stamp
        send(310)                                          # out of order
        for k in range(320, 400):
            send(k); sent.append(k)
        # well-formed CDR (DDS accepts it) whose frame_id is not UTF-8: the observer cannot
        # decode it; an undecodable message has no usable stamp
        bad = _imu(msgs, 400, (0.0, 0.0, 0.0))
        bad.header.frame_id = "ab"
        raw = bytearray(runtime.serialize_message(bad))
        i = raw.index(b"ab\x00")
        raw[i:i + 2] = b"\xff\xfe"
        pub_y.publish(bytes(raw))                          # malformed
        for k in range(1000, 1100):                        # a gap of 600 samples
            send(k); sent.append(k)
        # wait until the observer went STALE after our last message ("no input for …"; the
        # "no input received yet" statuses before the first message do not count)
        def stale_after_data():
            return [rs for st, rs in diags
                    if rs and all(r.level == dg.STALE and "no input for" in r.message for r in rs)]
        assert runtime.spin_until(lambda: bool(stale_after_data()), [node], timeout_sec=30)
        # STALE only once the silence exceeded the 0.6 s timeout, as the status itself says
        assert all(float(r.value("silent_for_s")) > 0.6 for rs in stale_after_data() for r in rs)
        # a publisher of the wrong type on the input topic (another process: DDS allows one
        # type per topic and participant) is seen in the graph and reported
        wrong = subprocess.Popen([sys.executable, "-c", WRONG_TYPE_PUBLISHER])
        try:
            assert runtime.spin_until(
                lambda: any("input problem: wrong_type" in r.message for _, rs in diags for r in rs),
                [node], timeout_sec=30)
        finally:
            wrong.terminate()
            wrong.wait(timeout=20)
    finally:
        runtime.shutdown()
    assert observer_process.poll() is None, "observer crashed:\n" + observer_process.stdout.read()

    # no estimate for any rejected sample, one per accepted one, in order
    stamps = [f.header.stamp.sec * 1_000_000_000 + f.header.stamp.nanosec for f in faults]
    normal = [(st, rs) for st, rs in diags if not any(r.level == dg.STALE for r in rs)]
    assert stamps == [k * TS_NS for k in sent]
    normal = [(st, rs) for st, rs in diags if not any(r.level == dg.STALE for r in rs)]
    msgs_by_kind = {}
    for st, rs in normal:
        for r in rs:
            for kind in ("non_finite", "duplicate", "out_of_order", "malformed", "reinitialised"):
                if f"input problem: {kind}" in r.message:
                    assert r.level >= dg.WARN
                    msgs_by_kind.setdefault(kind, set()).add(r.name.split(": ")[-1])
    # NaN on y warns channel y only; the stamp problems and malformed bytes warn all channels
    assert msgs_by_kind["non_finite"] == {"y"}
    # malformed bytes are judged by the node itself only on the DDS backend, which hands it raw
    # payloads; under rclpy the middleware deserialises first, and the sample is rejected for
    # what the node then finds in it (still counted among the rejected below)
    dds = runtime.backend() == "dds"
    for kind in ("duplicate", "out_of_order", "reinitialised") + (("malformed",) if dds else ()):
        assert msgs_by_kind[kind] == {"x", "y", "z"}, kind
    # the STALE statuses carry the final counters
    last = [rs for st, rs in diags if rs and all(r.level == dg.STALE for r in rs)][-1][0]
    assert int(last.value("accepted")) == len(sent)
    # NaN pair, two duplicate and two out-of-order messages (one per topic), malformed bytes
    assert int(last.value("rejected")) == 6
    assert int(last.value("reinitialised")) == 1
    assert int(last.value("missing_samples")) >= 600
    stale = [rs for st, rs in diags if rs and all(r.level == dg.STALE for r in rs)][-1]
    assert stale[0].value("accepted") == str(len(sent))
    assert {r.name.split(": ")[-1] for r in stale} == {"x", "y", "z"}
    assert all("no input for" in r.message for r in stale)
