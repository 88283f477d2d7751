"""The observer node's fast lane (``ObserverNode._lane_raw``) against the generic path.

Two in-process nodes of the same preset, one with the fast lane and one without, get the
same long sequence of raw CDR messages — normal samples, faults, NaN/Inf, values whose sum
overflows, short and long gaps, duplicate and out-of-order stamps on either stream, unpaired
and malformed messages, a frame_id change, runs of one topic (a backlog), STALE periods —
and must publish the same bytes on the same topics after every single message, and end in
the same state.
"""
import math
import struct

import numpy as np
import pytest

from fdi_monitor.nodes import fastcdr

U_TYPE = {"dfim": "geometry_msgs/msg/Vector3Stamped", "satellite": "geometry_msgs/msg/WrenchStamped"}
Y_TYPE = {"dfim": "geometry_msgs/msg/Vector3Stamped", "satellite": "sensor_msgs/msg/Imu"}
TS_NS = {"dfim": 1_000_000, "satellite": 2_000_000}


def _header(sec, nanosec, frame):
    raw = struct.pack("<I", len(frame) + 1) + frame + b"\x00"
    pos = 8 + len(raw)
    return b"\x00\x01\x00\x00" + struct.pack("<iI", sec, nanosec) + raw + b"\x00" * ((-pos) % 8)


def _msg(plant, stream, t_ns, vals, frame=b""):
    """Raw CDR of stream 0 (measurement) or 1 (input) carrying ``vals`` in its mapped fields."""
    sec, ns = divmod(t_ns, 1_000_000_000)
    h = _header(sec, ns, frame)
    if plant == "dfim":
        v = list(vals) + [0.0] * (3 - len(vals))
        return h + struct.pack("<3d", *v)
    if stream == 1:
        return h + struct.pack("<6d", 0.5, -0.5, 0.25, *vals)     # force (unmapped), torque
    d = [0.0] * 37
    d[3] = 1.0
    d[13:16] = vals
    d[0] = float("nan")             # an unmapped field: never looked at
    return h + struct.pack("<37d", *d)


def _values(plant, k, rng):
    """(u, y) topic values of sample k: quiet stretches and fault-like excursions."""
    phase = (k // 700) % 4
    if plant == "dfim":
        u = [45.0 + (5.0 if phase == 2 else 0.0)]
        off = [0.0, 0.0, 0.0] if phase in (0, 2) else ([3.0, 0.0, 0.0] if phase == 1 else [0.0, 0.0, 1.5])
        y = [10.0 + 0.1 * math.sin(k * 1e-3) + off[0] + 0.01 * rng.normal(),
             1.0 + off[1] + 0.01 * rng.normal(), -12.0 + off[2] + 0.01 * rng.normal()]
        return u, y
    tq = [1e-3, -2e-3, 5e-4] if phase != 1 else [0.05, -2e-3, 5e-4]
    w = [1e-4 * rng.normal() + 0.01 * math.sin(k * 1e-3), 1e-4 * rng.normal(),
         1e-4 * rng.normal() + (0.02 if phase == 3 else 0.0)]
    return tq, w


def _sequence(plant, K=6000, seed=3):
    """[(stream, bytes) | ("stale", seconds)] with every kind of event."""
    rng = np.random.default_rng(seed)
    ts = TS_NS[plant]
    out = []
    frame = b""
    backlog = []
    for k in range(1, K):
        t = k * ts
        u, y = _values(plant, k, rng)
        if 400 <= k < 410 or 3000 <= k < 3100:       # a short gap, a long gap (re-initialisation)
            continue
        if k == 1500:
            frame = b"base_link"                     # another frame_id from here on
        if k % 997 == 0:
            out.append(("stale", 2.5))               # silence past the stale timeout
        if k in (520, 521):
            y = [float("nan")] + y[1:]               # non-finite measurement
        if k == 830:
            u = [float("inf")] + u[1:]               # non-finite input
        if k == 1234:
            y = [1e308, 1e308] + y[2:]               # finite, but the sum overflows
        msg_u, msg_y = _msg(plant, 1, t, u, frame), _msg(plant, 0, t, y, frame)
        if 2000 <= k < 2040:                         # a backlog: runs of one topic, then the other
            backlog.append((msg_u, msg_y))
            if len(backlog) == 20:
                out += [(1, a) for a, _ in backlog] + [(0, b) for _, b in backlog]
                backlog = []
            continue
        if k == 610:
            out.append((0, msg_y))                   # measurement without its input: unpaired
            continue
        if k == 611:
            out.append((1, msg_u))                   # input without its measurement
            continue
        if k == 700:
            out.append((1, msg_u[:20]))              # truncated: malformed
        if k == 701:
            out.append((0, b"\x01\x00" + msg_y[2:]))     # wrong encapsulation
        if k == 1702:
            bad = bytearray(msg_u)
            bad[16] = 0xFF                           # frame_id not UTF-8 (frame non-empty)
            out.append((1, bytes(bad)))
        order = ((0, msg_y), (1, msg_u)) if k % 3 == 0 else ((1, msg_u), (0, msg_y))
        out += list(order)
        if k == 900:
            out.append((0, msg_y))                   # duplicate measurement
        if k == 901:
            out.append((1, msg_u))                   # duplicate input
        if k == 1100:
            out.append((1, _msg(plant, 1, t - 5 * ts, u, frame)))   # out of order
        if k == 1101:
            out += [(1, _msg(plant, 1, t - 3 * ts, u, frame)), (0, _msg(plant, 0, t - 3 * ts, y, frame))]
    return out


class _Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def _node(plant, name, fast, published):
    from fdi_monitor.nodes.observer_node import ObserverNode

    node = ObserverNode(plant, node_name=name, fast_lane=fast)
    for topic, pub in [("diag", node.diag_pub)] + list(node.pub.items()):
        pub.publish = (lambda data, topic=topic: published.append((topic, bytes(data))))
    node.stale._clock = clock = _Clock()
    return node, clock


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("period", ["0.0", "0.1"])
@pytest.mark.parametrize("plant", ["dfim", "satellite"])
def test_fast_lane_publishes_the_generic_bytes(dds_backend, plant, period):
    from fdi_monitor import runtime

    runtime.init(["test", "--ros-args", "-p", f"diagnostics_period_s:={period}"])
    pub_fast, pub_gen = [], []
    fast, clock_f = _node(plant, f"{plant}_observer", True, pub_fast)
    gen, clock_g = _node(plant, f"{plant}_observer", False, pub_gen)
    assert fast._lane is not None and gen._lane is None
    lane_hits = [0]
    lane = fast._lane

    def counting(stream, data):
        done = lane(stream, data)
        lane_hits[0] += done
        return done

    fast._lane = counting
    types = (Y_TYPE[plant], U_TYPE[plant])
    n_msgs = 0
    for stream, data in _sequence(plant):
        if stream == "stale":
            for node, clock in ((fast, clock_f), (gen, clock_g)):
                clock.t += data
                node._check_stale()
                clock.t += 0.001
        else:
            n_msgs += 1
            for node, clock in ((fast, clock_f), (gen, clock_g)):
                node._on_raw(stream, data, types[stream])
                clock.t += 0.0005
        # sample for sample: the same messages on the same topics, byte for byte
        assert pub_fast == pub_gen, (n_msgs, stream)
        pub_fast.clear()
        pub_gen.clear()
    # the lane carried most messages (not those within warn_hold_s of a problem), the generic
    # path all the others
    assert lane_hits[0] > 0.5 * n_msgs
    cf, cg = fast.app.core, gen.app.core
    assert cf.guard.counts == cg.guard.counts
    c = cf.guard.counts
    assert c["non_finite"] >= 3 and c["malformed"] == 3 and c["duplicate"] >= 2
    assert c["out_of_order"] >= 1 and c["unpaired"] >= 2 and c["reinitialised"] == 1 and c["gap"] >= 2
    assert fast.summary() == gen.summary()
    # the state the next samples and the STALE reports are made from
    assert cf._last_signature == cg._last_signature
    assert (cf._last_pub_ns, cf._last_stamp) == (cg._last_pub_ns, cg._last_stamp)
    assert (cf.guard._last_rx, cf.guard._last_acc) == (cg.guard._last_rx, cg.guard._last_acc)
    assert cf._view() == cg._view()
    stamp = cf._last_stamp + 123
    assert cf._compose(stamp).to_cdr(stamp) == cg._compose(stamp).to_cdr(stamp)
    ra, rb = cf.last_statuses, cg.last_statuses
    assert [(r.name, r.level, r.message, r.values) for r in ra] == \
        [(r.name, r.level, r.message, r.values) for r in rb]
    for f in ("x_hat", "y_hat", "residual", "fault_signal", "fault_estimate", "evaluation",
              "threshold", "detected", "level", "validities"):
        a, b = getattr(cf._last_step, f), getattr(cg._last_step, f)
        assert a.dtype == b.dtype and np.array_equal(a, b), f
    assert cf._last_step.isolated == cg._last_step.isolated
    assert fast.app.sync._pending == [{}, {}] or \
        [sorted(p) for p in fast.app.sync._pending] == [sorted(p) for p in gen.app.sync._pending]
    assert fast.app.sync._latest == gen.app.sync._latest
    # every detection state of the run was met by the lane too (more than one)
    assert len(cf._flat_codes) >= 2


def test_flat_selector_reads_what_decode_flat_reads():
    for type_name, n in fastcdr._NDOUBLES.items():
        vals = [float(i) + 0.5 for i in range(n)]
        for frame in (b"", b"a", b"abcd", b"map_frame_1"):
            data = _header(12, 345, frame) + struct.pack(f"<{n}d", *vals)
            slen = len(frame) + 1
            for idx in ((0,), tuple(range(n))[-3:], (2, 0, 1)[: min(3, n)]):
                st, sel = fastcdr.flat_selector(slen, n, idx)
                r = st.unpack_from(data)
                got = list(r[5:]) if sel is None else [r[5 + i] for i in sel]
                sec, ns, fr, d = fastcdr.decode_flat(type_name, data)
                assert (r[0], r[1], r[2], r[3], r[4]) == (b"\x00\x01", sec, ns, slen, fr.encode())
                assert got == [d[i] for i in idx]
                with pytest.raises(struct.error):
                    st.unpack_from(data[:-1])
