"""Offline replay of hand-made bags: bad input in a bag is counted and reported exactly as the
live node would, a wrong message type on an input topic is rejected, and the replay's outputs
and /diagnostics equal what the live code path (decode, ObserverApp, the monitor's step, one
sample at a time) produces — for recordings paired in bulk, message by message and mixed,
single-topic observers and a mistyped field; the output bag decodes identically with rosbags."""
import math

import numpy as np
import pytest

from fdi_monitor.bag import BagWriter
from fdi_monitor.bag import BagReader
from fdi_monitor.pipeline import OUTPUT_KEYS, ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline import status as dg
from fdi_monitor.replay import decode, read_inputs, read_observer_outputs, replay_bag
from fdi_monitor.runtime import dds_msgs

TS = 2_000_000
IMU = "sensor_msgs/msg/Imu"
WRENCH = "geometry_msgs/msg/WrenchStamped"


def _imu(k, w):
    m = dds_msgs.get_message_class(IMU)()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS, 1_000_000_000)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w
    return m.serialize()


def _torque(k):
    m = dds_msgs.get_message_class(WRENCH)()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS, 1_000_000_000)
    m.wrench.torque.x = -0.005
    return m.serialize()


def _write_bag(path, wrong_type=False):
    """A satellite input bag with NaN, duplicate, out-of-order, gap and malformed messages."""
    w = BagWriter(path)
    cy = w.add_topic("/satellite/imu", WRENCH if wrong_type else IMU)
    cu = w.add_topic("/satellite/torque_command", WRENCH)
    rng = np.random.default_rng(0)
    t = 0
    items = []
    ks = list(range(400)) + [399, 250] + list(range(400, 500)) + list(range(900, 1200))
    for i, k in enumerate(ks):
        wv = tuple(0.01 * rng.standard_normal(3))
        if k == 100:
            wv = (wv[0], math.inf, wv[2])
        items.append((cu, _torque(k)))
        items.append((cy, _torque(k) if wrong_type else _imu(k, wv)))
        if k == 450:
            items.append((cy, b"\x00\x01\x00\x00\x00\x00"))      # truncated
    for cid, data in items:
        t += 1000
        w.write(cid, t, data)
    w.close()
    return len(ks)


def _live_path(bag, preset="satellite", params=None):
    """The messages of ``bag`` in the order they were received, through the live node's path
    (message → decode with the DDS classes → app → the monitor's step, one sample at a time)."""
    app = ObserverApp(ObserverConfig.from_params(preset_parameters(preset) | (params or {})),
                      node_name=f"{preset}_observer")
    streams = {app.config.input_topic: 1, app.config.measurement_topic: 0}
    live = []
    for rec in BagReader(bag).records():
        if rec.topic not in streams:
            continue
        stream = streams[rec.topic]
        try:
            msg = decode(rec.type, rec.data)
        except Exception as exc:  # noqa: BLE001 - as the node: any decoding failure
            samples = [app.malformed(stream, app.expected_types[stream], exc)]
        else:
            samples = app.samples_from_message(stream, msg)
        live += [app.core.offer(*smp) for smp in samples]
    return app, live


def _assert_replay_is_live(app, live, out, preset="satellite"):
    live_diag = [(o.stamp_ns, [(r.name, r.level, r.message, r.values) for r in o.statuses])
                 for o in live if o.statuses is not None]
    got = read_observer_outputs(out, preset)
    replay_diag = [(st, [(r.name, r.level, r.message, r.values) for r in rs]) for st, rs in got["diagnostics"]]
    assert replay_diag == live_diag
    for key in OUTPUT_KEYS:
        values = np.array([app.outputs_of(o)[key] for o in live if o.step is not None]).reshape(-1, 3)
        np.testing.assert_array_equal(got[key][1], values)
        np.testing.assert_array_equal(got[key][0], [o.stamp_ns for o in live if o.step is not None])
    return replay_diag


def test_replay_counts_bad_input_like_the_live_path(tmp_path):
    _write_bag(tmp_path / "in")
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite")
    c = res.counts
    assert c["non_finite"] == 1 and c["malformed"] == 1 and c["reinitialised"] == 1
    assert c["duplicate"] == 2 and c["out_of_order"] == 2   # one each per topic
    assert c["missing_samples"] == 400   # 500..899
    assert res.t_ns.size == c["accepted"] == 799
    app, live = _live_path(tmp_path / "in")
    replay_diag = _assert_replay_is_live(app, live, tmp_path / "out")
    assert app.core.guard.counts == c
    kinds = {r[2] for _, rs in replay_diag for r in rs if r[1] >= dg.WARN}
    for kind in ("non_finite", "duplicate", "out_of_order", "malformed", "reinitialised"):
        assert any(f"input problem: {kind}" in m for m in kinds), kind


def _write_clean_bag(path):
    """A satellite input bag whose stamps pair one to one (the replay pairs it in bulk), with
    a NaN, a gap, a truncated message and one whose frame_id is not UTF-8 (the DDS classes
    refuse it; the column layout alone would not)."""
    w = BagWriter(path)
    cy = w.add_topic("/satellite/imu", IMU)
    cu = w.add_topic("/satellite/torque_command", WRENCH)
    rng = np.random.default_rng(1)
    t = 0
    for k in list(range(300)) + list(range(320, 900)):
        wv = tuple(0.01 * rng.standard_normal(3))
        if k == 100:
            wv = (math.nan, wv[1], wv[2])
        items = [(cu, _torque(k)), (cy, _imu(k, wv))]
        if k == 450:
            items.append((cy, b"\x00\x01\x00\x00\x00\x00"))      # truncated
        if k == 600:
            bad = bytearray(_imu(k, wv))
            bad[12:16] = (3).to_bytes(4, "little")           # frame_id of 2 bytes + NUL
            bad[16:19] = b"\xff\xfe\x00"                     # not UTF-8
            items.append((cy, bytes(bad)))
        for cid, data in items:
            t += 1000
            w.write(cid, t, data)
    w.close()


def test_clean_recording_is_paired_in_bulk_like_the_live_path(tmp_path):
    _write_clean_bag(tmp_path / "in")
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("satellite")), node_name="satellite_observer")
    inputs = read_inputs(app, tmp_path / "in")
    assert inputs.vectorised
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite")
    c = res.counts
    assert c["non_finite"] == 1 and c["malformed"] == 2 and c["gap"] == 1
    live_app, live = _live_path(tmp_path / "in")
    _assert_replay_is_live(live_app, live, tmp_path / "out")
    assert live_app.core.guard.counts == c
    texts = {m for _, rs in res.diagnostics for r in rs for m in [r.value("last_input_problem") or ""]}
    assert any("UnicodeDecodeError" in m or "utf-8" in m for m in texts), texts


def test_output_bag_decodes_identically_with_rosbags(tmp_path):
    from rosbags.typesys import Stores, get_typestore

    _write_clean_bag(tmp_path / "in")
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite")
    store = get_typestore(Stores.ROS2_JAZZY)
    cls = dds_msgs.get_message_class("geometry_msgs/msg/Vector3Stamped")
    by_topic = {t: k for k, t in res.topics.items()}
    rows = {k: [] for k in OUTPUT_KEYS}
    n_diag = 0
    for rec in BagReader(tmp_path / "out").records():
        key = by_topic[rec.topic]
        if key == "diagnostics":
            m = store.deserialize_cdr(bytes(rec.data), "diagnostic_msgs/msg/DiagnosticArray")
            assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == rec.log_time
            n_diag += 1
            continue
        m = store.deserialize_cdr(bytes(rec.data), "geometry_msgs/msg/Vector3Stamped")
        rows[key].append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, rec.log_time,
                          m.header.frame_id, m.vector.x, m.vector.y, m.vector.z))
        # the bytes the message classes write for the same message
        ref = cls()
        ref.header.stamp.sec, ref.header.stamp.nanosec = m.header.stamp.sec, m.header.stamp.nanosec
        ref.header.frame_id = m.header.frame_id
        ref.vector.x, ref.vector.y, ref.vector.z = m.vector.x, m.vector.y, m.vector.z
        assert ref.serialize() == bytes(rec.data)
    assert n_diag == len(res.diagnostics)
    for key in OUTPUT_KEYS:
        got = np.array(rows[key], dtype=object)
        np.testing.assert_array_equal(got[:, 0].astype(np.int64), res.t_ns)
        np.testing.assert_array_equal(got[:, 1].astype(np.int64), res.t_ns)
        assert set(got[:, 2]) == {"satellite"}
        np.testing.assert_array_equal(got[:, 3:].astype(float), res.outputs[key])


def test_replay_rejects_a_wrong_type_topic(tmp_path):
    n = _write_bag(tmp_path / "in", wrong_type=True)
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite")
    assert res.counts["wrong_type"] == n + 1 and res.counts["accepted"] == 0
    assert res.t_ns.size == 0


def test_replay_names_a_missing_topic(tmp_path):
    w = BagWriter(tmp_path / "in")
    cid = w.add_topic("/other", "geometry_msgs/msg/Vector3Stamped")
    m = dds_msgs.get_message_class("geometry_msgs/msg/Vector3Stamped")()
    w.write(cid, 1, m.serialize())
    w.close()
    with pytest.raises(ValueError, match="/satellite/imu"):
        replay_bag(tmp_path / "in", None, preset="satellite")


def test_single_topic_observer_replays_like_the_live_path(tmp_path):
    # inputs and measurements in one message (here: the IMU's linear_acceleration as torques)
    single = {"input_topic": "/satellite/imu", "input_type": IMU,
              "input_fields": ["linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z"]}
    w = BagWriter(tmp_path / "in")
    cy = w.add_topic("/satellite/imu", IMU)
    rng = np.random.default_rng(2)
    cls = dds_msgs.get_message_class(IMU)
    t = 0
    for k in list(range(200)) + [199] + list(range(260, 500)):
        m = cls()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS, 1_000_000_000)
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = 0.01 * rng.standard_normal(3)
        m.linear_acceleration.x = math.inf if k == 50 else -0.005
        t += 1000
        w.write(cy, t, m.serialize())
        if k == 300:
            t += 1000
            w.write(cy, t, b"\x00\x01\x00\x00\x07")
    w.close()
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite", params=single)
    c = res.counts
    assert c["non_finite"] == 1 and c["malformed"] == 1 and c["duplicate"] == 1 and c["gap"] == 1
    app, live = _live_path(tmp_path / "in", params=single)
    assert app.single
    _assert_replay_is_live(app, live, tmp_path / "out")
    assert app.core.guard.counts == c


def test_a_mapped_field_the_type_lacks_is_counted_like_the_live_node(tmp_path):
    _write_clean_bag(tmp_path / "in")
    typo = {"measurement_fields": ["angular_velocity.x", "angular_velocity.q", "angular_velocity.z"]}
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite", params=typo)
    assert res.counts["missing_field"] > 800 and res.counts["accepted"] == 0
    app, live = _live_path(tmp_path / "in", params=typo)
    _assert_replay_is_live(app, live, tmp_path / "out")
    assert app.core.guard.counts == res.counts


@pytest.mark.parametrize("seed", range(6))
def test_stretches_paired_in_bulk_equal_pairing_message_by_message(tmp_path, seed):
    """Random recordings (lost, repeated, late and reordered messages, a restarted publisher,
    bursts of one stream, malformed bytes): the samples read_inputs makes of them equal those of
    the pairing message by message."""
    from fdi_monitor.replay import _pair_one_by_one, _read_streams

    rng = np.random.default_rng(seed)
    w = BagWriter(tmp_path / "in")
    cy = w.add_topic("/satellite/imu", IMU)
    cu = w.add_topic("/satellite/torque_command", WRENCH)
    events = []
    k = 0
    for _ in range(600):
        k += 1
        r = rng.random()
        if r < 0.02:
            k = max(0, k - int(rng.integers(1, 4)))            # repeated / out-of-order stamps
        elif r < 0.025:
            k = 0                                               # a restarted publisher
        elif r < 0.04:
            k += int(rng.integers(2, 30))                       # a gap
        wv = tuple(0.01 * rng.standard_normal(3))
        if rng.random() < 0.01:
            wv = (math.nan, wv[1], wv[2])
        pair = [(cu, _torque(k)), (cy, _imu(k, wv))]
        if rng.random() < 0.5:
            pair.reverse()
        if rng.random() < 0.02:
            pair = pair[:1]                                     # a lost message
        if rng.random() < 0.01:
            pair.append((cy, b"\x00\x01\x00\x00\x00"))          # malformed
        events += pair
    # bursts: one stream delivered ahead of the other for a while
    for start in rng.integers(0, len(events) - 60, size=3):
        block = events[start:start + 40]
        events[start:start + 40] = [e for e in block if e[0] == cu] + [e for e in block if e[0] == cy]
    for i, (cid, data) in enumerate(events):
        w.write(cid, 1000 * (i + 1), data)
    w.close()
    params = preset_parameters("satellite") | {"sync_window_s": 0.01}
    got = read_inputs(ObserverApp(ObserverConfig.from_params(params), node_name="satellite_observer"),
                      tmp_path / "in")
    app = ObserverApp(ObserverConfig.from_params(params), node_name="satellite_observer")
    ref = _pair_one_by_one(app, _read_streams(app, tmp_path / "in"))
    np.testing.assert_array_equal(got.has_stamp, ref.has_stamp)
    np.testing.assert_array_equal(got.t_ns[got.has_stamp], ref.t_ns[ref.has_stamp])
    ok = np.array([k not in ref.problems for k in range(len(ref))], bool)
    np.testing.assert_array_equal(got.U[ok], ref.U[ok])
    np.testing.assert_array_equal(got.Y[ok], ref.Y[ok])
    assert got.problems == ref.problems
    kinds = {p[0] for p in ref.problems.values()}
    assert {"duplicate", "out_of_order", "unpaired", "malformed"} <= kinds, kinds
