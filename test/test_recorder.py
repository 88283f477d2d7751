"""Recorder and player nodes across real processes over DDS (loopback): every message sent
is in the bag, SIGINT/SIGTERM finalise the bag, SIGKILL leaves a bag readable up to its last
complete chunk, snapshots hold the window around an ERROR, the player replays a bag
byte-for-byte.  (conftest.py keeps discovery on localhost and picks a private domain.)"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rosbags.rosbag2 import Reader as RosbagsReader

from fdi_monitor.bag import BagReader, BagWriter, QosProfile

pytestmark = pytest.mark.timeout(90)

# A publisher process: `mode topic n rate_hz [extra]`; waits for a subscriber, publishes,
# waits for acknowledgements, prints "done N".
_PUB = textwrap.dedent("""
    import sys, time
    from fdi_monitor import runtime
    mode, topic, n, rate = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    runtime.init(["pub"])
    M = runtime.messages()
    node = runtime.create_node("pub_" + mode)
    q = runtime.qos.RELIABLE_KEEP_ALL
    if mode == "vec":
        pub = node.create_publisher(M.geometry_msgs.Vector3Stamped, topic, q)
    elif mode == "str":
        pub = node.create_publisher(M.std_msgs.String, topic, q)
    elif mode == "snap":
        pub = node.create_publisher(M.geometry_msgs.Vector3Stamped, topic + "/data", q)
        dpub = node.create_publisher(M.diagnostic_msgs.DiagnosticArray, topic + "/diagnostics",
                                     q)
    wait = float(sys.argv[5]) if len(sys.argv) > 5 and mode != "snap" else 20.0
    end = time.monotonic() + wait
    pubs = [pub] + ([dpub] if mode == "snap" else [])
    while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < end:
        time.sleep(0.02)
    print("matched", flush=True)
    t0 = time.monotonic()
    for i in range(n):
        if rate > 0:
            delay = t0 + i / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        if mode == "str":
            pub.publish(M.std_msgs.String(data=f"msg {i}"))
            continue
        m = M.geometry_msgs.Vector3Stamped()
        m.header.stamp.sec, m.header.stamp.nanosec = i // 1000, (i % 1000) * 1000000
        m.header.frame_id = "rec_test"
        m.vector.x = float(i)
        pub.publish(m)
        if mode == "snap" and i % int(rate / 10) == 0:
            S = M.diagnostic_msgs.DiagnosticStatus
            level = S.ERROR if i >= n // 2 else S.OK
            dpub.publish(M.diagnostic_msgs.DiagnosticArray(status=[S(
                level=level, name="speed", message="fault" if i >= n // 2 else "ok")]))
    print("sent", n, flush=True)
    for p in pubs:
        runtime.wait_for_acknowledgments(p, 20.0)
    print("done", n, flush=True)
    runtime.shutdown()
""")


def _env():
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _recorder(tmp_path: Path, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "fdi_monitor.nodes.recorder", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _publisher(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _PUB, *map(str, args)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 40) -> str:
    out, _ = proc.communicate(timeout=timeout)
    return out


def _values(bag, topic):
    from fdi_monitor.bag.cdr import deserialize

    return [deserialize(m.data, m.type).vector.x for m in BagReader(bag).messages([topic])]


def test_every_message_sent_is_in_the_bag_and_sigint_finalises(tmp_path):
    rec = _recorder(tmp_path, "output:=bag", "topic_regex:=/cnt/.*",
                    "exclude_regex:=/cnt/ignored", "discovery_period:=0.2",
                    "compression:=lz4")
    pubs = [_publisher("vec", "/cnt/a", 6000, 0), _publisher("str", "/cnt/b", 2500, 0),
            _publisher("vec", "/cnt/ignored", 200, 0, 1.5)]
    outs = [_finish(p) for p in pubs]
    assert all(p.returncode == 0 for p in pubs), outs
    assert "done 6000" in outs[0] and "done 2500" in outs[1]
    rec.send_signal(signal.SIGINT)
    log = _finish(rec)
    assert rec.returncode == 0, log
    bag = tmp_path / "bag"
    assert (bag / "metadata.yaml").exists()
    # rosbags (needs the footer and metadata.yaml: proves the bag was finalised)
    with RosbagsReader(bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
        via_rosbags = [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in r.messages()]
    from mcap.reader import make_reader

    with open(bag / "bag_0.mcap", "rb") as f:
        via_mcap = [(ch.topic, s.name, m.log_time, bytes(m.data))
                    for s, ch, m in make_reader(f, validate_crcs=True).iter_messages()]
    assert via_mcap == via_rosbags == [tuple(m) for m in BagReader(bag).messages()]
    assert counts == {"/cnt/a": 6000, "/cnt/b": 2500}, log
    assert types == {"/cnt/a": "geometry_msgs/msg/Vector3Stamped",
                     "/cnt/b": "std_msgs/msg/String"}
    assert _values(bag, "/cnt/a") == [float(i) for i in range(6000)]
    from fdi_monitor.bag.cdr import deserialize
    from fdi_monitor.runtime import dds_msgs

    got_b = [deserialize(m.data, m.type).data for m in BagReader(bag).messages(["/cnt/b"])]
    assert got_b == [f"msg {i}" for i in range(2500)]
    # the recorded bytes are the publisher's CDR bytes, unchanged
    first = next(BagReader(bag).messages(["/cnt/a"]))
    ref = dds_msgs.Vector3Stamped()
    ref.header.frame_id = "rec_test"
    assert first.data == ref.serialize(use_version_2=False)
    # the offered QoS of the publishers is stored
    info = BagReader(bag).topics["/cnt/a"]
    assert info.offered_qos_profiles and info.offered_qos_profiles[0].reliability == "reliable"


def test_sigterm_finalises_and_snapshot_holds_the_error_window(tmp_path):
    rec = _recorder(tmp_path, "output:=run.mcap", "topic_regex:=/snap/.*",
                    "discovery_period:=0.2", "snapshot.enabled:=true", "snapshot.pre_s:=0.5",
                    "snapshot.post_s:=0.4", "snapshot.diagnostics_topic:=/snap/diagnostics",
                    "snapshot.directory:=snaps")
    pub = _publisher("snap", "/snap", 600, 200.0)   # 3 s; ERROR from 1.5 s on
    out = _finish(pub)
    assert pub.returncode == 0, out
    rec.send_signal(signal.SIGTERM)
    log = _finish(rec)
    assert rec.returncode == 0, log
    main = BagReader(tmp_path / "run.mcap")           # bare .mcap, complete
    assert not main.truncated
    assert main.topics["/snap/data"].message_count == 600
    snaps = sorted((tmp_path / "snaps").iterdir())
    assert len(snaps) == 1, log                       # one ERROR transition -> one snapshot
    snap = BagReader(snaps[0])
    custom = snap.metadata["custom_data"]
    t_err = int(custom["fdi_monitor.snapshot.trigger_ns"])
    lo, hi = t_err - 500_000_000, t_err + 400_000_000
    expect = [(m.topic, m.timestamp, m.data) for m in main.messages() if lo <= m.timestamp <= hi]
    got = [(m.topic, m.timestamp, m.data) for m in snap.messages()]
    assert got == expect
    assert any(t == "/snap/diagnostics" for t, *_ in got)
    assert any(t == "/snap/data" for t, *_ in got)
    assert len(got) < main.message_count            # a window, not the whole recording


def test_sigkill_leaves_bag_readable_up_to_last_complete_chunk(tmp_path):
    rec = _recorder(tmp_path, "output:=killed", "topics:=['/kill/a']",
                    "discovery_period:=0.2", "max_chunk_age:=0.2", "compression:=zstd")
    pub = _publisher("vec", "/kill/a", 4000, 1000.0)   # 4 s at 1 kHz
    for line in pub.stdout:
        if line.startswith("matched"):
            break
    time.sleep(2.0)                                    # let some chunks reach the file
    rec.kill()
    rec.wait(timeout=10)
    for line in pub.stdout:                            # the publisher carries on to the end;
        if line.startswith("sent"):                    # its killed reader will never ack
            break
    pub.kill()
    pub.wait(timeout=10)
    bag = tmp_path / "killed"
    assert not (bag / "metadata.yaml").exists()
    r = BagReader(bag)
    assert r.truncated
    values = _values(bag, "/kill/a")
    assert len(values) > 0
    assert values == [float(i) for i in range(len(values))]   # gap-free prefix
    # recovery (the documented command) makes it an ordinary bag again
    from fdi_monitor.cli import main as cli

    assert cli(["bag-recover", str(bag)]) == 0
    with RosbagsReader(bag) as rb:
        assert rb.message_count == len(values)
    assert not BagReader(bag).truncated


def _wire(data: bytes) -> bytes:
    """CDR as it travels: Cyclone pads serialised samples to a multiple of 4 bytes."""
    return data + b"\0" * (-len(data) % 4)


def test_player_replays_bytes_into_recorder(tmp_path):
    from fdi_monitor.runtime import dds_msgs

    src = tmp_path / "src"
    sent = []
    with BagWriter(src) as w:
        c = w.add_topic("/play/vec", dds_msgs.Vector3Stamped, [QosProfile(depth=10)])
        d = w.add_topic("/play/str", dds_msgs.String, [QosProfile()])
        t0 = 1_700_000_000_000_000_000
        for i in range(400):
            m = dds_msgs.Vector3Stamped()
            m.vector.y = float(i)
            data = _wire(m.serialize(use_version_2=False))
            w.write(c, t0 + i * 1_000_000, data)
            sent.append(("/play/vec", data))
            if i % 40 == 0:
                s = _wire(dds_msgs.String(data=f"s{i}").serialize(use_version_2=False))
                w.write(d, t0 + i * 1_000_000 + 1, s)
                sent.append(("/play/str", s))
    rec = _recorder(tmp_path, "output:=dst", "topic_regex:=/play/.*", "discovery_period:=0.2")
    player = subprocess.Popen(
        [sys.executable, "-m", "fdi_monitor.nodes.player", str(src), "--ros-args", "-p",
         "rate:=1.0", "-p", "wait_for_subscribers:=1", "-p", "wait_timeout:=20.0"],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out = _finish(player)
    assert player.returncode == 0, out
    rec.send_signal(signal.SIGINT)
    log = _finish(rec)
    assert rec.returncode == 0, log
    got = [(m.topic, m.data) for m in BagReader(tmp_path / "dst").messages()]
    assert sorted(got) == sorted(sent)
    assert [d for t, d in got if t == "/play/vec"] == [d for t, d in sent if t == "/play/vec"]


def test_bad_parameters_exit_2(tmp_path):
    rec = _recorder(tmp_path, "compression:=gzip")
    log = _finish(rec, timeout=30)
    assert rec.returncode == 2 and "compression" in log
    rec = _recorder(tmp_path, "topic_regex:=([")
    log = _finish(rec, timeout=30)
    assert rec.returncode == 2 and "topic_regex" in log
    # an existing output is never overwritten: one line naming it, exit 2
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("mine")
    rec = _recorder(tmp_path, "output:=taken")
    log = _finish(rec, timeout=30)
    assert rec.returncode == 2 and "taken" in log and "exists" in log, log
    assert "Traceback" not in log and (tmp_path / "taken" / "keep.txt").read_text() == "mine"
    # the player: a file that is not MCAP
    (tmp_path / "notes.mcap").write_text("hello")
    play = subprocess.run([sys.executable, "-m", "fdi_monitor.nodes.player",
                           str(tmp_path / "notes.mcap")], env=_env(), capture_output=True,
                          text=True, timeout=60)
    assert play.returncode == 2, play.stdout + play.stderr
    assert "not an MCAP file" in play.stderr and "Traceback" not in play.stderr


def test_player_schedule_and_topic_selection():
    from fdi_monitor.nodes.player import schedule
    from fdi_monitor.nodes.recorder import TopicSelector

    times = [1_000, 1_000 + 10**9, 1_000 + 3 * 10**9]
    assert schedule(times, 2.0, 50) == [50, 50 + 5 * 10**8, 50 + 15 * 10**8]
    assert schedule(times, 0.0, 7) == [7, 7, 7]            # as fast as possible
    assert schedule([], 1.0, 0) == []
    sel = TopicSelector(["/a", ""], r"/dfim/.*", r"/dfim/truth.*")
    assert [sel(t) for t in ("/a", "/b", "/dfim/y", "/dfim/truth/y")] == [True, False, True,
                                                                       False]
    assert TopicSelector().records_all and TopicSelector()("/anything")
    with pytest.raises(ValueError, match="absolute"):
        TopicSelector(["relative"])
