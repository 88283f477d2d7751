"""Columns from bags (fdi_monitor.bag.columns) and the codec generated from the bags'
message definitions (fdi_monitor.bag.codec): every value equals what rosbags' own
deserialiser gives, for bulk-decoded layouts, several string lengths, fields behind a
sequence, bags written by other writers and torn bags; the encoder writes the bytes the
type's serialiser writes; mistakes are one-line BagErrors."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from mcap.writer import IndexType, Writer as McapWriter

from fdi_monitor.bag import (BagError, BagReader, BagTruncatedWarning, BagWriter, QosProfile,
                             encode_columns, read_columns, read_topic_columns)
from fdi_monitor.bag.cdr import serialize
from fdi_monitor.bag.codec import codec_for_type
from fdi_monitor.bag.schema import jazzy_typestore, schema_from_typestore

TS = jazzy_typestore()
T = TS.types
NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def _header(k: int, frame: str):
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](k // 1000, (k % 1000) * 10**6 + 7),
                                    frame)


def _vec(k: int, frame: str, rng) -> bytes:
    return serialize(T["geometry_msgs/msg/Vector3Stamped"](
        _header(k, frame), T["geometry_msgs/msg/Vector3"](*rng.normal(size=3))))


def _imu(k: int, rng) -> bytes:
    V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    return serialize(T["sensor_msgs/msg/Imu"](
        _header(k, "imu_link"), Q(*rng.normal(size=4)), rng.normal(size=9), V(*rng.normal(size=3)),
        rng.normal(size=9), V(*rng.normal(size=3)), rng.normal(size=9)))


def _camera_info(k: int, rng) -> bytes:
    return serialize(T["sensor_msgs/msg/CameraInfo"](
        _header(k, "cam"), 480 + k % 3, 640, "plumb_bob" if k % 2 else "equidistant",
        rng.normal(size=k % 6), rng.normal(size=9), rng.normal(size=9), rng.normal(size=12),
        k % 4, 2, T["sensor_msgs/msg/RegionOfInterest"](k, 2 * k, 10, 20, bool(k % 2))))


def _write(path, n=3000, chunk_size=16384):
    rng = np.random.default_rng(0)
    written = {"/vec": [], "/imu": [], "/cam": []}
    frames = ["dfim", "", "a_much_longer_frame_id", "dfim"]
    with BagWriter(path, chunk_size=chunk_size, max_chunk_age_s=None) as w:
        cv = w.add_topic("/vec", "geometry_msgs/msg/Vector3Stamped", [QosProfile()])
        ci = w.add_topic("/imu", "sensor_msgs/msg/Imu", [QosProfile()])
        cc = w.add_topic("/cam", "sensor_msgs/msg/CameraInfo", [QosProfile()])
        for k in range(n):
            t = T0 + k * 1_000_000
            d = _vec(k, frames[(k // 700) % 4], rng)
            w.write(cv, t, d)
            written["/vec"].append((t, d))
            if k % 3 == 0:
                d = _imu(k, rng)
                w.write(ci, t + 5, d)
                written["/imu"].append((t + 5, d))
            if k % 50 == 0:
                d = _camera_info(k, rng)
                w.write(cc, t + 9, d)
                written["/cam"].append((t + 9, d))
    return written


def _ref(items, typename, fields):
    rows, stamps = [], []
    for _, d in items:
        m = TS.deserialize_cdr(d, typename)
        vals = []
        for f in fields:
            v = m
            for part in f.split("."):
                v = v[int(part)] if part.isdigit() else getattr(v, part)
            vals.append(float(v))
        rows.append(vals)
        stamps.append(m.header.stamp.sec * NS + m.header.stamp.nanosec)
    return np.array(rows, dtype=float).reshape(len(items), len(fields)), np.array(stamps)


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("cols") / "bag"
    return path, _write(path)


def test_columns_equal_rosbags_decoding(sample_bag):
    bag, written = sample_bag
    cases = {"/vec": ("geometry_msgs/msg/Vector3Stamped", ("vector.x", "vector.z", "vector.y")),
             "/imu": ("sensor_msgs/msg/Imu", ("angular_velocity.z", "orientation.w",
                                              "orientation_covariance.4",
                                              "linear_acceleration_covariance.8")),
             # fields behind the sequence `d`: decoded message by message
             "/cam": ("sensor_msgs/msg/CameraInfo", ("height", "k.0", "p.11", "binning_x",
                                                     "roi.width", "roi.do_rectify"))}
    both = read_topic_columns(bag, {t: f for t, (_, f) in cases.items()})
    for topic, (typename, fields) in cases.items():
        cols = read_columns(bag, topic, fields)
        values, stamps = _ref(written[topic], typename, fields)
        for c in (cols, both[topic]):
            assert c.topic == topic and c.type_name == typename and c.fields == fields
            assert c.values.dtype == np.float64 and c.values.shape == (len(written[topic]), len(fields))
            assert c.stamp_ns.dtype == np.int64 and c.log_time_ns.dtype == np.int64
            np.testing.assert_array_equal(c.values, values)
            np.testing.assert_array_equal(c.stamp_ns, stamps)
            np.testing.assert_array_equal(c.log_time_ns, [t for t, _ in written[topic]])
            assert not c.truncated
    assert np.array_equal(both["/imu"].column("orientation.w"), both["/imu"].values[:, 1])


def test_several_frame_ids_are_several_layouts(sample_bag):
    """The four frame_id lengths of /vec give four layouts; each row was checked against
    its own (a wrong layout would shift the vector by the length difference)."""
    bag, written = sample_bag
    codec = codec_for_type("geometry_msgs/msg/Vector3Stamped")
    sizes = {codec.layout_of(d).size for _, d in written["/vec"]}
    assert len(sizes) == 3          # "", "dfim", long: two of them pad to the same size
    cols = read_columns(bag, "/vec", ["vector.x"])
    np.testing.assert_array_equal(cols.values[:, 0], _ref(written["/vec"], "geometry_msgs/msg/Vector3Stamped", ["vector.x"])[0][:, 0])


def test_bags_of_other_writers(tmp_path):
    """A bag without message indexes and an unchunked one (mcap writer options) are read
    by walking the records; the result is the same."""
    rng = np.random.default_rng(4)
    msgs = [(T0 + k * 1000, _vec(k, "x" * (k % 3), rng)) for k in range(500)]
    schema = schema_from_typestore("geometry_msgs/msg/Vector3Stamped")
    expect, stamps = _ref(msgs, schema.name, ["vector.x", "vector.y"])
    for name, kwargs in {"noindex": dict(index_types=IndexType.CHUNK),
                         "unchunked": dict(use_chunking=False)}.items():
        path = tmp_path / f"{name}.mcap"
        with open(path, "wb") as fh:
            w = McapWriter(fh, chunk_size=4096, **kwargs)
            w.start(profile="ros2")
            sid = w.register_schema(schema.name, "ros2msg", schema.definition.encode())
            cid = w.register_channel("/v", "cdr", sid)
            for t, d in msgs:
                w.add_message(cid, t, d, t)
            w.finish()
        cols = read_columns(path, "/v", ["vector.x", "vector.y"])
        np.testing.assert_array_equal(cols.values, expect)
        np.testing.assert_array_equal(cols.stamp_ns, stamps)


def test_rosbags_written_bag(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    rng = np.random.default_rng(5)
    msgs = [(T0 + k * 1000, _vec(k, "dfim", rng)) for k in range(800)]
    with Writer(tmp_path / "rb", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/v", "geometry_msgs/msg/Vector3Stamped", typestore=TS)
        for t, d in msgs:
            w.write(c, t, d)
    cols = read_columns(tmp_path / "rb", "/v", ["vector.z"])
    np.testing.assert_array_equal(cols.values,
                                  _ref(msgs, "geometry_msgs/msg/Vector3Stamped", ["vector.z"])[0])


def test_torn_bag_warns_and_reads_complete_chunks(tmp_path):
    bag = tmp_path / "torn"
    _write(bag, n=2000, chunk_size=4096)
    f = bag / "torn_0.mcap"
    data = f.read_bytes()
    f.write_bytes(data[:len(data) * 2 // 3])
    (bag / "metadata.yaml").unlink()
    with pytest.warns(BagTruncatedWarning) as rec:
        cols = read_columns(bag, "/vec", ["vector.x"])
    text = str(rec[0].message)
    assert "truncated" in text and f"bag-recover {bag}" in text
    assert f"/vec: {len(cols)} messages over" in text
    assert cols.truncated and 0 < len(cols) < 2000
    ref = [(r.log_time, r.data) for r in BagReader(bag).records(["/vec"])]
    np.testing.assert_array_equal(cols.log_time_ns, [t for t, _ in ref])
    np.testing.assert_array_equal(cols.values, _ref(ref, "geometry_msgs/msg/Vector3Stamped",
                                                    ["vector.x"])[0])


def test_mistakes_are_one_line_bag_errors(sample_bag, tmp_path):
    bag, _ = sample_bag
    cases = [
        (lambda: read_columns(bag, "/nope", ["vector.x"]), ["/nope", "/vec", "/imu", "/cam"]),
        (lambda: read_columns(bag, "/vec", ["vector.w"]),
         ["'vector.w'", "does not exist", "vector.x", "header.stamp.sec", "/vec"]),
        (lambda: read_columns(bag, "/vec", ["header.frame_id"]), ["is not numeric"]),
        (lambda: read_columns(bag, "/vec", ["vector"]), ["is a message"]),
        (lambda: read_columns(bag, "/cam", ["d"]), ["is a sequence"]),
        (lambda: read_columns(bag, "/imu", ["orientation_covariance"]), ["is an array"]),
    ]
    (tmp_path / "text.mcap").write_text("hello")
    (tmp_path / "empty_dir").mkdir()
    cases += [(lambda: read_columns(tmp_path / "text.mcap", "/v", ["x"]), ["not an MCAP file"]),
              (lambda: read_columns(tmp_path / "empty_dir", "/v", ["x"]), ["not a bag"]),
              (lambda: read_columns(tmp_path / "absent", "/v", ["x"]), ["no such file"])]
    for call, words in cases:
        with pytest.raises(BagError) as err:
            call()
        msg = str(err.value)
        assert "\n" not in msg, msg
        for w in words:
            assert w in msg, (w, msg)


@pytest.mark.parametrize("typename,fields", [
    ("geometry_msgs/msg/Vector3Stamped", ("vector.x", "vector.y", "vector.z")),
    ("sensor_msgs/msg/Imu", ("angular_velocity.x", "orientation.w", "orientation_covariance.0")),
    ("geometry_msgs/msg/TwistStamped", ("twist.angular.z",)),
])
@pytest.mark.parametrize("frame_id", ["", "dfim", "odom_frame"])
def test_encoder_writes_the_serialisers_bytes(typename, fields, frame_id):
    rng = np.random.default_rng(9)
    k = 50
    stamp = T0 + np.arange(k, dtype=np.int64) * 999_999
    values = rng.normal(size=(k, len(fields)))
    got = encode_columns(typename, frame_id, stamp, values, fields)
    assert len(got) == k
    for i, data in enumerate(got):
        msg = TS.deserialize_cdr(data, typename)
        assert msg.header.frame_id == frame_id
        assert msg.header.stamp.sec * NS + msg.header.stamp.nanosec == stamp[i]
        for j, f in enumerate(fields):
            v = msg
            for part in f.split("."):
                v = v[int(part)] if part.isdigit() else getattr(v, part)
            assert v == values[i, j]
        assert bytes(TS.serialize_cdr(msg, typename)) == data


def test_encoder_round_trip_through_a_bag_and_its_errors(tmp_path):
    stamp = T0 + np.arange(300, dtype=np.int64) * 1_000_000
    values = np.random.default_rng(2).normal(size=(300, 3))
    fields = ("vector.x", "vector.y", "vector.z")
    data = encode_columns("geometry_msgs/msg/Vector3Stamped", "f", stamp, values, fields)
    with BagWriter(tmp_path / "rt") as w:
        c = w.add_topic("/v", "geometry_msgs/msg/Vector3Stamped")
        for t, d in zip(stamp, data):
            w.write(c, int(t), d)
    cols = read_columns(tmp_path / "rt", "/v", fields)
    np.testing.assert_array_equal(cols.values, values)
    np.testing.assert_array_equal(cols.stamp_ns, stamp)
    with pytest.raises(ValueError, match="sequence"):
        encode_columns("diagnostic_msgs/msg/DiagnosticArray", "", stamp[:1], np.zeros((1, 0)), ())
    with pytest.raises(ValueError, match="header"):
        encode_columns("geometry_msgs/msg/Vector3", "", stamp[:1], np.zeros((1, 1)), ("x",))
    with pytest.raises(ValueError, match="shape"):
        encode_columns("geometry_msgs/msg/Vector3Stamped", "", stamp, values[:5], fields)
    with pytest.raises(ValueError, match="does not exist"):
        encode_columns("geometry_msgs/msg/Vector3Stamped", "", stamp, values, ("a", "b", "c"))


def test_no_warning_for_complete_bags(sample_bag):
    bag, _ = sample_bag
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_columns(bag, "/vec", ["vector.x"])


def test_many_layouts_fall_back_to_per_message_decoding(tmp_path):
    """More distinct frame_id lengths than layouts decoded in bulk: the rest are decoded
    one by one, and every value is still right."""
    rng = np.random.default_rng(11)
    msgs = [(T0 + k * 1000, _vec(k, "f" * (k % 90), rng)) for k in range(400)]
    with BagWriter(tmp_path / "many") as w:
        c = w.add_topic("/v", "geometry_msgs/msg/Vector3Stamped")
        for t, d in msgs:
            w.write(c, t, d)
    cols = read_columns(tmp_path / "many", "/v", ["vector.y"])
    values, stamps = _ref(msgs, "geometry_msgs/msg/Vector3Stamped", ["vector.y"])
    np.testing.assert_array_equal(cols.values, values)
    np.testing.assert_array_equal(cols.stamp_ns, stamps)


def test_undecodable_messages_raise_or_are_reported_with_their_bytes(tmp_path):
    rng = np.random.default_rng(3)
    good = [_vec(k, "dfim", rng) for k in range(50)]
    short = good[7][:30]                                   # ends inside the vector
    bad_text = bytearray(good[9])
    bad_text[16:20] = b"\xff\xfe\xfd\xfc"                   # frame_id bytes, not UTF-8
    no_header = b"\x00\x01"                                # no room for the encapsulation
    payloads = list(good)
    payloads[7], payloads[9], payloads[30] = short, bytes(bad_text), no_header
    with BagWriter(tmp_path / "b", max_chunk_age_s=None) as w:
        cid = w.add_topic("/vec", "geometry_msgs/msg/Vector3Stamped")
        for k, d in enumerate(payloads):
            w.write(cid, T0 + k, d)
    with pytest.raises(BagError, match="does not decode"):
        read_columns(tmp_path / "b", "/vec", ["vector.x"])
    c = read_columns(tmp_path / "b", "/vec", ["vector.x", "vector.z"], undecodable="report")
    assert sorted(c.undecodable) == [7, 9, 30]
    assert c.undecodable[7][1] == short and c.undecodable[30][1] == no_header
    assert "UTF-8" in c.undecodable[9][0]
    assert np.isnan(c.values[[7, 9, 30]]).all() and (c.stamp_ns[[7, 9, 30]] == 0).all()
    ok = np.setdiff1d(np.arange(50), [7, 9, 30])
    ref, stamps = _ref([(0, payloads[k]) for k in ok], "geometry_msgs/msg/Vector3Stamped", ["vector.x", "vector.z"])
    np.testing.assert_array_equal(c.values[ok], ref)
    np.testing.assert_array_equal(c.stamp_ns[ok], stamps)
    np.testing.assert_array_equal(c.log_time_ns, T0 + np.arange(50))
    with pytest.raises(ValueError, match="undecodable"):
        read_columns(tmp_path / "b", "/vec", ["vector.x"], undecodable="skip")


def test_read_payloads_gives_the_written_bytes_of_one_topic(sample_bag, tmp_path):
    from fdi_monitor.bag.columns import read_payloads

    path, written = sample_bag
    for topic in ("/cam", "/imu"):
        log_ns, payloads = read_payloads(path, topic)
        assert list(zip(log_ns.tolist(), payloads)) == written[topic]
    with pytest.raises(BagError, match="no topic /nope"):
        read_payloads(path, "/nope")
