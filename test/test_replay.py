"""Offline replay of hand-made bags: bad input in a bag is counted and reported exactly as the
live node would, a wrong message type on an input topic is rejected, and the replay's
/diagnostics equal what the live code path (ObserverApp.handle, monitor step) produces."""
import math

import numpy as np
import pytest

from fdi_monitor.bag import BagWriter
from fdi_monitor.bag import BagReader
from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline import status as dg
from fdi_monitor.replay import decode, read_observer_outputs, replay_bag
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


def test_replay_counts_bad_input_like_the_live_path(tmp_path):
    _write_bag(tmp_path / "in")
    res = replay_bag(tmp_path / "in", tmp_path / "out", preset="satellite")
    c = res.counts
    assert c["non_finite"] == 1 and c["malformed"] == 1 and c["reinitialised"] == 1
    assert c["duplicate"] == 2 and c["out_of_order"] == 2   # one each per topic
    assert c["missing_samples"] == 400   # 500..899
    assert res.t_ns.size == c["accepted"] == 799
    # the same messages, in the order they were received, through the live node's path
    # (message → decode → app → the monitor's step, one sample at a time) give the same
    # outputs and statuses
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("satellite")), node_name="satellite_observer")
    streams = {"/satellite/imu": 0, "/satellite/torque_command": 1}
    live = []
    for rec in BagReader(tmp_path / "in").records():
        stream = streams[rec.topic]
        try:
            msg = decode(rec.type, rec.data)
        except Exception as exc:  # noqa: BLE001 - as the node: any decoding failure
            samples = [app.malformed(stream, app.expected_types[stream], exc)]
        else:
            samples = app.samples_from_message(stream, msg)
        live += [app.core.offer(*smp) for smp in samples]
    live_diag = [(o.stamp_ns, [(r.name, r.level, r.message, r.values) for r in o.statuses])
                 for o in live if o.statuses is not None]
    out = read_observer_outputs(tmp_path / "out", "satellite")
    replay_diag = [(st, [(r.name, r.level, r.message, r.values) for r in rs]) for st, rs in out["diagnostics"]]
    assert replay_diag == live_diag
    live_f = np.array([app.outputs_of(o)["fault"] for o in live if o.step is not None])
    np.testing.assert_array_equal(out["fault"][1], live_f)
    kinds = {r[2] for _, rs in replay_diag for r in rs if r[1] >= dg.WARN}
    for kind in ("non_finite", "duplicate", "out_of_order", "malformed", "reinitialised"):
        assert any(f"input problem: {kind}" in m for m in kinds), kind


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
