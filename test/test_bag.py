"""Bag layer (fdi_monitor.bag): written bags are read identically by rosbags, mcap and our
reader; metadata.yaml is what rosbag2 Jazzy reads; torn files are read up to their last
complete chunk and can be recovered.  No DDS here."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from fdi_monitor.bag import (BagReader, BagWriter, MessageSchema, QosProfile, load_metadata,
                             recover_bag, scan_mcap)
from fdi_monitor.bag.cdr import (CdrError, decode_diagnostic_levels, deserialize,
                                 header_stamp_ns, serialize)
from fdi_monitor.bag.qos import parse_qos_profiles, qos_profiles_yaml
from fdi_monitor.bag.schema import jazzy_typestore, normalize_type_name, schema_from_typestore

from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.rosbag2.storage_mcap import McapReader as RosbagsMcapReader

TS = jazzy_typestore()
T = TS.types


def _vector_stamped(i: int, rng: np.random.Generator) -> bytes:
    msg = T["geometry_msgs/msg/Vector3Stamped"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](i // 1000, (i % 1000) * 10**6),
                                 "dfim"),
        T["geometry_msgs/msg/Vector3"](*rng.normal(size=3)))
    return serialize(msg)


def _diag(levels: dict[str, int], sec: int = 0) -> bytes:
    DS, KV = T["diagnostic_msgs/msg/DiagnosticStatus"], T["diagnostic_msgs/msg/KeyValue"]
    msg = T["diagnostic_msgs/msg/DiagnosticArray"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, 0), ""),
        [DS(level=lvl, name=name, message=f"{name} level {lvl}", hardware_id="dfim",
            values=[KV("residual", "0.5"), KV("threshold", "1.0")])
         for name, lvl in levels.items()])
    return serialize(msg)


def _write_sample(path: Path, compression: str, n: int = 3000, chunk_size: int = 8192,
                  seed: int = 0) -> list[tuple[str, str, int, bytes]]:
    """Write a 3-topic bag; return what was written as (topic, type, log_time, data)."""
    rng = np.random.default_rng(seed)
    written = []
    with BagWriter(path, compression=compression, chunk_size=chunk_size,
                   max_chunk_age_s=None) as w:
        c_meas = w.add_topic("/dfim/measurements", "geometry_msgs/msg/Vector3Stamped",
                             [QosProfile(history="keep_last", depth=100)])
        c_diag = w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray",
                             [QosProfile(durability="transient_local", depth=1)])
        c_str = w.add_topic("/log", "std_msgs/msg/String",
                            [QosProfile(reliability="best_effort", depth=5)])
        t0 = 1_700_000_000_000_000_000
        for i in range(n):
            t = t0 + i * 1_000_000
            data = _vector_stamped(i, rng)
            w.write(c_meas, t, data, publish_time_ns=t - 1000)
            written.append(("/dfim/measurements", "geometry_msgs/msg/Vector3Stamped", t, data))
            if i % 50 == 0:
                d = _diag({"speed": 2 if i % 500 == 0 else 0, "i_rd": 0}, i // 1000)
                w.write(c_diag, t, d)
                written.append(("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", t, d))
            if i % 333 == 0:
                s = serialize(T["std_msgs/msg/String"](f"message {i} " + "x" * (i % 17)))
                w.write(c_str, t + 1, s)
                written.append(("/log", "std_msgs/msg/String", t + 1, s))
    return written


def _key(items):
    return sorted((a, b, c, bytes(d)) for a, b, c, d in items)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_bag_directory_identical_in_rosbags_mcap_and_ours(tmp_path, compression):
    bag = tmp_path / "bag"
    written = _write_sample(bag, compression)
    # rosbags (rosbag2 directory reader: metadata.yaml + mcap storage)
    with RosbagsReader(bag) as r:
        via_rosbags = [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in r.messages()]
        conns = {c.topic: c for c in r.connections}
        assert r.message_count == len(written)
    # mcap package
    from mcap.reader import make_reader

    with open(bag / "bag_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        via_mcap = [(ch.topic, s.name, m.log_time, bytes(m.data))
                    for s, ch, m in reader.iter_messages()]
        summary = reader.get_summary()
    ours = BagReader(bag)
    via_ours = [tuple(m) for m in ours.messages()]
    assert not ours.truncated
    assert _key(via_rosbags) == _key(written)
    assert via_mcap == via_rosbags          # same (log-time) order, same bytes
    assert via_ours == via_rosbags
    # chunk compression, never whole-file compression
    assert {ci.compression for ci in summary.chunk_indexes} == \
        {"" if compression == "none" else compression}
    assert len(summary.chunk_indexes) > 5
    with open(bag / "bag_0.mcap", "rb") as f:
        assert f.read(8) == b"\x89MCAP0\r\n"
    # schemas are ros2msg with the full dependency text, channels carry QoS + hash
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg"
        assert s.data.decode() == TS.generate_msgdef(s.name, ros_version=2)[0]
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert ch.metadata["topic_type_hash"] == TS.hash_rihs01(
            summary.schemas[ch.schema_id].name)
    assert conns["/diagnostics"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    assert conns["/log"].ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
    assert conns["/dfim/measurements"].digest == TS.hash_rihs01("geometry_msgs/msg/Vector3Stamped")
    # the bytes decode to what was written
    first = deserialize(via_ours[0][3], via_ours[0][1])
    assert first.header.frame_id == "dfim"
    # publish_time is kept
    rec = next(ours.records(topics=["/dfim/measurements"]))
    assert rec.publish_time == rec.log_time - 1000


def test_metadata_yaml_is_rosbag2_jazzy(tmp_path):
    bag = tmp_path / "meta_bag"
    written = _write_sample(bag, "zstd", n=500)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["meta_bag_0.mcap"]
    assert info["message_count"] == len(written)
    times = [w[2] for w in written]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["ros_distro"] == "jazzy"
    assert info["files"][0]["message_count"] == len(written)
    by_topic = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert sum(t["message_count"] for t in by_topic.values()) == len(written)
    tm = by_topic["/diagnostics"]["topic_metadata"]
    assert set(tm) == {"name", "type", "serialization_format", "offered_qos_profiles",
                       "type_description_hash"}
    assert tm["type"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert tm["serialization_format"] == "cdr"
    assert tm["type_description_hash"] == TS.hash_rihs01(tm["type"])
    (q,) = tm["offered_qos_profiles"]
    assert q["history"] == "keep_last" and q["depth"] == 1
    assert q["durability"] == "transient_local" and q["reliability"] == "reliable"
    assert q["deadline"] == {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE
    assert set(q) == {"history", "depth", "reliability", "durability", "deadline", "lifespan",
                      "liveliness", "liveliness_lease_duration",
                      "avoid_ros_namespace_conventions"}
    # rosbags' parser of rosbag2 metadata agrees on the counts and QoS
    with RosbagsReader(bag) as r:
        assert r.message_count == len(written)
        assert r.start_time == min(times)
        counts = {c.topic: c.msgcount for c in r.connections}
        assert counts == {k: v["message_count"] for k, v in by_topic.items()}
    # our loader and the rosbag2 record inside the mcap
    assert load_metadata(bag / "metadata.yaml")["message_count"] == len(written)
    scan = scan_mcap(bag / "meta_bag_0.mcap")
    inner = yaml.safe_load(scan.metadata["rosbag2"]["serialized_metadata"])
    assert inner["message_count"] == len(written)
    assert scan.metadata["rosbag2"]["ROS_DISTRO"] == "jazzy"


def test_bare_mcap_file(tmp_path):
    path = tmp_path / "bare.mcap"
    written = _write_sample(path, "lz4", n=800)
    assert not (tmp_path / "metadata.yaml").exists()
    storage = RosbagsMcapReader(path)
    storage.open()
    try:
        via_rosbags = [(c.topic, c.msgtype, t, bytes(d))
                       for c, t, d in storage.messages(storage.connections)]
    finally:
        storage.close()
    ours = [tuple(m) for m in BagReader(path).messages()]
    assert ours == via_rosbags
    assert _key(ours) == _key(written)


def test_qos_yaml_roundtrip_and_v8_spelling():
    profiles = [QosProfile(), QosProfile(history="keep_all", depth=0, reliability="best_effort",
                                         durability="transient_local", deadline_ns=1_500_000_000)]
    text = qos_profiles_yaml(profiles)
    assert "keep_all" in text and "best_effort" in text
    assert parse_qos_profiles(text) == profiles
    # bag version 8 (Iron) wrote rmw enum integers; both spellings parse the same
    assert parse_qos_profiles(qos_profiles_yaml(profiles, version=8)) == profiles
    assert parse_qos_profiles("") == []
    with pytest.raises(ValueError, match="reliability"):
        QosProfile(reliability="sometimes")
    with pytest.raises(ValueError, match="depth"):
        QosProfile(depth=-1)


def test_schema_and_type_names():
    assert normalize_type_name("std_msgs/String") == "std_msgs/msg/String"
    assert normalize_type_name("sensor_msgs::msg::dds_::Imu_") == "sensor_msgs/msg/Imu"
    with pytest.raises(ValueError, match="expected 'pkg/msg/Type'"):
        normalize_type_name("nonsense")
    s = schema_from_typestore("sensor_msgs/msg/Imu")
    assert s.definition.startswith("# This is a message to hold data from an IMU") or \
        "geometry_msgs/Quaternion orientation" in s.definition
    assert "MSG: std_msgs/Header" in s.definition
    with pytest.raises(ValueError, match="type_hash"):
        MessageSchema("std_msgs/msg/String", "string data", "RIHS01_xyz")


def test_writer_argument_checks(tmp_path):
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "a", compression="gzip")
    with pytest.raises(ValueError, match="chunk_size"):
        BagWriter(tmp_path / "b", chunk_size=10)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "x").write_text("occupied")
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "c")
    w = BagWriter(tmp_path / "d")
    cid = w.add_topic("/a", "std_msgs/msg/String")
    assert w.add_topic("/a", "std_msgs/msg/String") == cid
    with pytest.raises(ValueError, match="already recorded with type"):
        w.add_topic("/a", "std_msgs/msg/Header")
    with pytest.raises(ValueError, match="absolute topic name"):
        w.add_topic("a", "std_msgs/msg/String")
    with pytest.raises(Exception, match="not a registered channel"):
        w.write(7, 1, b"")
    w.close()
    with pytest.raises(Exception, match="after close"):
        w.write(cid, 1, b"")


def test_cdr_decoders_match_rosbags():
    data = _diag({"speed": 2, "i_rd": 1, "i_rq": 0}, sec=42)
    stamp, statuses = decode_diagnostic_levels(data)
    assert stamp == 42 * 10**9
    assert [(s.name, s.level) for s in statuses] == [("speed", 2), ("i_rd", 1), ("i_rq", 0)]
    assert statuses[0].message == "speed level 2"
    rng = np.random.default_rng(1)
    assert header_stamp_ns(_vector_stamped(1234, rng)) == 1 * 10**9 + 234 * 10**6
    with pytest.raises(CdrError):
        decode_diagnostic_levels(data[:-7])
    with pytest.raises(CdrError):
        decode_diagnostic_levels(b"\x00\x01\x00\x00" + b"\xff" * 8)


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_truncated_file_readable_up_to_last_complete_chunk(tmp_path, compression):
    bag = tmp_path / "torn"
    written = _write_sample(bag, compression, n=2000, chunk_size=4096)
    mcap_path = bag / "torn_0.mcap"
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        # messages per chunk, in file order
        per_chunk = []
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            from mcap.data_stream import ReadDataStream
            from mcap.records import Chunk, Message
            chunk = Chunk.read(ReadDataStream(f))
            from mcap.reader import breakup_chunk

            per_chunk.append([m for m in breakup_chunk(chunk) if isinstance(m, Message)])
    data = mcap_path.read_bytes()
    ordered = [(summary.channels[m.channel_id].topic, m.log_time, bytes(m.data))
               for msgs in per_chunk for m in msgs]
    assert sorted(ordered) == sorted((a, c, d) for a, b, c, d in written)
    rng = np.random.default_rng(3)
    cis = summary.chunk_indexes
    cuts = [(cis[k].chunk_start_offset + int(rng.integers(1, cis[k].chunk_length)), k)
            for k in rng.choice(len(cis), size=4, replace=False)]
    cuts.append((cis[3].chunk_start_offset + cis[3].chunk_length, 4))  # exactly at a chunk end
    for cut, n_complete in cuts:
        (bag / "metadata.yaml").unlink(missing_ok=True)
        mcap_path.write_bytes(data[:cut])
        r = BagReader(bag)
        assert r.truncated
        got = [(m.topic, m.timestamp, m.data) for m in r.messages()]
        expect = [(summary.channels[m.channel_id].topic, m.log_time, bytes(m.data))
                  for msgs in per_chunk[:n_complete] for m in msgs]
        assert got == expect, f"cut at {cut}"
        assert set(r.topics) <= {"/dfim/measurements", "/diagnostics", "/log"}
        # rosbags needs a footer: after recovery it reads the same messages
        report = recover_bag(bag)
        assert report.messages == len(expect)
        assert (bag / "torn_0.mcap.truncated").exists()
        with RosbagsReader(bag) as rb:
            assert sorted((c.topic, t, bytes(d)) for c, t, d in rb.messages()) == sorted(expect)
            if expect:
                q = {c.topic: c.ext.offered_qos_profiles for c in rb.connections}
                assert all(q[t] for t in q)
        (bag / "torn_0.mcap.truncated").unlink()
    # a missing file is an error naming the path
    with pytest.raises(FileNotFoundError, match="no such file or directory"):
        BagReader(tmp_path / "nothing_here")


_KILL_WRITER = textwrap.dedent("""
    import sys, time
    from fdi_monitor.bag import BagWriter
    w = BagWriter(sys.argv[1], compression="zstd", chunk_size=4096, max_chunk_age_s=None)
    c = w.add_topic("/count", "std_msgs/msg/UInt32")
    i = 0
    while True:
        for _ in range(200):
            w.write(c, 1_000_000_000 + i, b"\\x00\\x01\\x00\\x00" + i.to_bytes(4, "little"))
            i += 1
        w.flush()                      # this chunk is now in the kernel
        print(i, flush=True)
""")


def test_sigkill_writer_leaves_readable_prefix(tmp_path):
    bag = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", _KILL_WRITER, str(bag)],
                            stdout=subprocess.PIPE, text=True)
    flushed = 0
    deadline = time.monotonic() + 30
    while flushed < 20_000 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        flushed = int(line)
    proc.kill()
    proc.wait()
    assert flushed >= 20_000
    assert not (bag / "metadata.yaml").exists()
    r = BagReader(bag)
    assert r.truncated
    values = [int.from_bytes(m.data[4:], "little") for m in r.messages()]
    # a gap-free prefix, at least everything that was flushed before the kill
    assert values == list(range(len(values)))
    assert len(values) >= flushed
    report = recover_bag(bag, tmp_path / "recovered")
    assert report.messages == len(values)
    with RosbagsReader(tmp_path / "recovered") as rb:
        assert rb.message_count == len(values)
    assert os.path.exists(tmp_path / "recovered" / "metadata.yaml")


_AGE_KILLED_WRITER = textwrap.dedent("""
    import os, signal, sys
    from fdi_monitor.bag import BagWriter
    n, age = int(sys.argv[2]), float(sys.argv[3])
    w = BagWriter(sys.argv[1], compression="zstd", max_chunk_age_s=age)
    c = w.add_topic("/count", "std_msgs/msg/UInt32")
    for i in range(n):                # 1 kHz of log time, chunks closed by age only
        w.write(c, 1_000_000_000 + i * 1_000_000,
                b"\\x00\\x01\\x00\\x00" + i.to_bytes(4, "little"))
    os.kill(os.getpid(), signal.SIGKILL)
""")


@pytest.mark.parametrize("n", [1234, 2999])
def test_sigkill_loses_at_most_max_chunk_age(tmp_path, n):
    """Chunks are closed by age through mcap's public ``Writer.flush``: killed after n
    messages at 1 kHz with a 0.25 s chunk age, the bag holds all but at most the last
    0.25 s (plus the message that closes a chunk)."""
    bag = tmp_path / "aged"
    proc = subprocess.run([sys.executable, "-c", _AGE_KILLED_WRITER, str(bag), str(n), "0.25"],
                          timeout=120)
    assert proc.returncode == -9
    r = BagReader(bag)
    assert r.truncated
    values = [int.from_bytes(m.data[4:], "little") for m in r.messages()]
    assert values == list(range(len(values)))
    lost = n - len(values)
    assert 0 <= lost <= 251, f"lost {lost} messages of {n} (1 ms apart), more than 0.25 s"
    assert "bag-recover" in r.truncation_message()
    assert f"{len(values)} messages over" in r.truncation_message()
