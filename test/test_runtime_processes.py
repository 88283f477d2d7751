"""Real OS processes over Cyclone DDS on loopback: smoke pipeline, graph, clean shutdown."""
import os
import signal
import subprocess
import sys
import time

import pytest

from fdi_monitor import runtime
from fdi_monitor.nodes.smoke import expected_values

# These tests exercise the DDS backend itself, whatever backend the host would pick.
pytestmark = pytest.mark.usefixtures("dds_backend")

SMOKE = [sys.executable, "-m", "fdi_monitor.nodes.smoke"]


def _env():
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"   # conftest sets it too; be explicit
    env["FDI_MONITOR_BACKEND"] = "dds"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def rt():
    runtime.init(["test_runtime_processes"])
    yield runtime
    runtime.shutdown()


def test_smoke_command_two_processes():
    # a topic of our own: another test session that happens to share the domain id
    # cannot mix its messages into this check
    out = subprocess.run([sys.executable, "-m", "fdi_monitor.cli", "smoke", "--count", "40",
                          "--rate", "200", "--timeout", "30", "--topic", f"smoke/cmd_{os.getpid()}"],
                         env=_env(), capture_output=True,
                         text=True, timeout=90)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "SMOKE OK: received 40/40 in order=yes" in out.stdout
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("recv ")]
    assert len(lines) == 40 and all(ln.endswith(" ok") for ln in lines)


def test_talker_process_to_this_process_values_in_order(rt):
    """Independent check of the talker: values, order and raw CDR bytes received here."""
    node = runtime.create_node("checker")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    got, raw = [], []
    topic = f"smoke/check_{os.getpid()}"
    node.create_subscription(V, topic, got.append, runtime.qos.RELIABLE_KEEP_ALL)
    node.create_subscription(V, topic, raw.append, runtime.qos.RELIABLE_KEEP_ALL, raw=True)
    talker = subprocess.Popen(SMOKE + ["talker", "--ros-args", "-p", "count:=50", "-p", "rate:=500.0",
                                       "-p", f"topic:={topic}",
                                       "-p", "wait_for_subscribers:=2"],
                              env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert runtime.spin_until(lambda: len(got) == 50 and len(raw) == 50, node, 30.0), \
            f"received {len(got)} / {len(raw)} of 50"
    finally:
        out, _ = talker.communicate(timeout=20)
    assert talker.returncode == 0, out
    for i, (msg, data) in enumerate(zip(got, raw)):
        x, y, z, frame = expected_values(i)
        assert (msg.vector.x, msg.vector.y, msg.vector.z, msg.header.frame_id) == (x, y, z, frame)
        assert V.deserialize(data) == msg
        assert data[:4] == b"\x00\x01\x00\x00"


def test_graph_and_sigterm_clean_shutdown(rt):
    """A listener process shows up on ros_discovery_info with its reader GID; SIGTERM and
    SIGINT both end it cleanly (exit 0, summary printed) and it leaves the graph."""
    node = runtime.create_node("observer")
    for sig in (signal.SIGTERM, signal.SIGINT):
        proc = subprocess.Popen(SMOKE + ["listener", "--ros-args", "-p", "expected:=0",
                                         "-p", "timeout:=0.0", "-r", "__node:=far_listener",
                                         "-r", "__ns:=/smoke_ns"],
                                env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            assert runtime.spin_until(
                lambda: ("far_listener", "/smoke_ns") in node.get_node_names_and_namespaces(),
                node, 20.0), node.get_node_names_and_namespaces()

            # the announced reader GID is the DDS GUID of its reader on rt/smoke_ns/smoke/vector;
            # ros_discovery_info and DDS endpoint discovery arrive independently, so wait until
            # both have been seen before comparing them
            def announced_and_discovered():
                infos = [n for p in node.context.graph.participant_infos() for n in p.node_entities_info_seq
                         if n.node_name == "far_listener"]
                readers = {bytes(k.bytes) for t, _ty, _q, k in node.context.graph.endpoints("sub")
                           if t == "rt/smoke_ns/smoke/vector"}
                return infos, readers

            runtime.spin_until(lambda: all(announced_and_discovered())
                               and announced_and_discovered()[0][0].reader_gid_seq, node, 20.0)
            infos, readers = announced_and_discovered()
            assert readers and {g.data for g in infos[0].reader_gid_seq} == readers
            assert all(len(g.data) == 16 for g in infos[0].reader_gid_seq)
        finally:
            proc.send_signal(sig)
            out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, out
        assert "SMOKE OK: received 0/-" in out
        assert runtime.spin_until(
            lambda: ("far_listener", "/smoke_ns") not in node.get_node_names_and_namespaces(),
            node, 20.0)


def test_bad_parameter_in_process_is_reported():
    out = subprocess.run(SMOKE + ["talker", "--ros-args", "-p", "rate:=5", "-p", "count:=1"],
                         env=_env(), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "parameter 'rate'" in out.stderr and "expected DOUBLE" in out.stderr
    out = subprocess.run(SMOKE + ["talker", "--ros-args", "-p", "cuont:=1"],
                         env=_env(), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "unknown parameter 'cuont'" in out.stderr


def test_several_nodes_in_one_process():
    """Talker and listener objects in one process, one executor (a component container)."""
    from fdi_monitor.nodes.smoke import Listener, Talker

    runtime.init(["container", "--ros-args", "-p", "smoke_talker:exit_when_done:=false",
                  "-p", f"topic:=smoke/container_{os.getpid()}"])   # global: both nodes declare it
    talker, listener = Talker(), Listener()
    runtime.spin_all([talker.node, listener.node])          # returns when the listener is done
    code, line = listener.summary()
    assert code == 0, line
    assert listener.received == 20
    names = talker.node.get_node_names_and_namespaces()
    assert ("smoke_talker", "/") in names and ("smoke_listener", "/") in names


def test_discovery_config_is_loopback_only():
    from fdi_monitor.runtime.dds import discovery_config_xml

    xml = discovery_config_xml("LOCALHOST")
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    assert '<NetworkInterface address="127.0.0.1"/>' in xml
    assert '<Peer address="127.0.0.1"/>' in xml
    assert discovery_config_xml("") == xml               # unset: loopback (stricter than Jazzy)
    assert discovery_config_xml("bogus") == xml          # unknown: LOCALHOST, as rcl
    subnet = discovery_config_xml("SUBNET")              # Cyclone default discovery (multicast)
    assert "Peer" not in subnet and "AllowMulticast" not in subnet
    assert all("<LeaseDuration>3s</LeaseDuration>" in x for x in (xml, subnet, discovery_config_xml("OFF")))
    assert "ros_discovery_off_" in discovery_config_xml("OFF")


def test_container_process_two_nodes_sigint(rt):
    """Two nodes in one process (run_nodes); Ctrl-C ends both cleanly and both leave the graph."""
    node = runtime.create_node("watcher")
    code = ("import sys\n"
            "from fdi_monitor import runtime\n"
            "from fdi_monitor.nodes.smoke import Listener, Talker\n"
            "sys.exit(runtime.run_nodes([lambda: Listener('c_listener').node,"
            " lambda: Talker('c_talker').node], sys.argv))\n")
    proc = subprocess.Popen([sys.executable, "-c", code, "--ros-args", "-p", "expected:=0",
                             "-p", "timeout:=0.0", "-p", "count:=0", "-p", "rate:=20.0",
                             "-p", f"topic:=smoke/c_{os.getpid()}"],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    both = {("c_listener", "/"), ("c_talker", "/")}
    try:
        assert runtime.spin_until(lambda: both <= set(node.get_node_names_and_namespaces()),
                                  node, 20.0)
        time.sleep(0.3)  # let a few messages flow
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert "recv 0 " in out and "MISMATCH" not in out
    assert runtime.spin_until(lambda: not (both & set(node.get_node_names_and_namespaces())),
                              node, 20.0)


def test_a_stalled_subscriber_loses_nothing(tmp_path):
    """A recorder stopped (SIGSTOP) for 2 s in the middle of a recording misses nothing.

    A writer drops a reader whose participant lease expired, as if it were dead, and reliable
    delivery resumes only from the rematch: with a 1 s lease this recording lost seconds
    without a trace.  The 3 s lease (``dds/context.py``) keeps a stalled reader matched."""
    env = _env()
    bag, log = tmp_path / "bag", tmp_path / "recorder.log"
    with open(log, "w") as out:
        rec = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.entry", "recorder", "--ros-args",
                                "-p", f"output:={bag}", "-p", "topics:=[/dfim/measurement]"],
                               env=env, stdout=out, stderr=subprocess.STDOUT)
    sim = None
    try:
        sim = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.entry", "dfim_simulator", "--ros-args",
                                "-p", "duration_s:=8.0"], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while "subscribed to /dfim/measurement" not in log.read_text():
            assert time.monotonic() < deadline and rec.poll() is None, log.read_text()
            time.sleep(0.1)
        time.sleep(1.0)                       # recording for a while, then the stall
        rec.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
        rec.send_signal(signal.SIGCONT)
        assert sim.wait(timeout=90) == 0
        time.sleep(1.0)
    finally:
        if sim is not None and sim.poll() is None:
            sim.kill()
        rec.send_signal(signal.SIGCONT)
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
    from fdi_monitor.bag import read_columns

    stamps = read_columns(bag, "/dfim/measurement", ["vector.x"]).stamp_ns
    steps = set((stamps[1:] - stamps[:-1]).tolist())
    assert steps == {1_000_000}, f"gaps in the recording: steps {sorted(steps)[-3:]} ns"
    assert stamps[-1] == 7_999_000_000 and len(stamps) > 3000   # to the last sample, recorded across the stall
