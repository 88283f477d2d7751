"""Fault-triggered snapshot logic (fdi_monitor.bag.snapshot): window contents, ERROR
transitions, the per-hour cap, merging, the byte cap, and the written snapshot bag."""
from __future__ import annotations

import pytest

from fdi_monitor.bag import BagReader, QosProfile, SnapshotBuffer, SnapshotConfig, write_snapshot
from fdi_monitor.bag.cdr import serialize
from fdi_monitor.bag.schema import jazzy_typestore

T = jazzy_typestore().types
NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def diag(levels: dict[str, int]) -> bytes:
    DS = T["diagnostic_msgs/msg/DiagnosticStatus"]
    return serialize(T["diagnostic_msgs/msg/DiagnosticArray"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, 0), ""),
        [DS(level=v, name=k, message=f"{k}={v}", hardware_id="", values=[])
         for k, v in levels.items()]))


def stream(buf: SnapshotBuffer, seconds: float, rate_hz: float, error_at: dict[float, dict],
           t0: int = T0):
    """Feed /meas at rate_hz and /diagnostics at 10 Hz; levels change per `error_at`
    ({time_s: {name: level}}).  Returns (completed snapshots, all /meas times)."""
    done, meas = [], []
    levels = {"speed": 0, "i_rd": 0}
    n = int(seconds * rate_hz)
    diag_every = int(rate_hz / 10)
    for k in range(n):
        t = t0 + int(k * NS / rate_hz)
        data = k.to_bytes(8, "little")
        done += buf.add("/meas", t, data)
        meas.append(t)
        if k % diag_every == 0:
            ts = k / rate_hz
            for when, change in error_at.items():
                if abs(ts - when) < 0.5 / rate_hz:
                    levels.update(change)
            d = diag(levels)
            done += buf.add("/diagnostics", t, d)
            buf.on_diagnostics(t, d)
    done += buf.poll(t0 + int(seconds * NS) + 10 * NS)
    return done, meas


def test_window_contains_exactly_n_before_to_m_after():
    cfg = SnapshotConfig(pre_s=2.0, post_s=1.5, max_per_hour=5)
    buf = SnapshotBuffer(cfg)
    done, meas = stream(buf, 10.0, 200.0, {4.0: {"speed": 2}})
    assert len(done) == 1
    snap = done[0]
    t_err = T0 + 4 * NS
    assert snap.trigger_ns == t_err and snap.triggers == ["speed"]
    assert snap.window_start_ns == t_err - 2 * NS and snap.window_end_ns == t_err + int(1.5 * NS)
    got = [m.log_time for m in snap.messages if m.topic == "/meas"]
    want = [t for t in meas if t_err - 2 * NS <= t <= t_err + int(1.5 * NS)]
    assert got == want                      # every message of the window, in order, once
    assert len(want) == int(3.5 * 200) + 1
    # the ERROR diagnostics message itself is in the snapshot
    assert any(m.topic == "/diagnostics" and m.log_time == t_err for m in snap.messages)
    assert buf.stats["triggered"] == 1


def test_only_transitions_to_error_trigger_and_merge_inside_window():
    buf = SnapshotBuffer(SnapshotConfig(pre_s=1.0, post_s=2.0, max_per_hour=10))
    # speed ERROR at 3 s stays ERROR (no new trigger), i_rd ERROR at 4 s is inside the
    # window [2, 5] -> merged; speed back to OK at 6 s then ERROR at 8 s -> a second one.
    done, _ = stream(buf, 12.0, 100.0, {3.0: {"speed": 2}, 4.0: {"i_rd": 2},
                                         6.0: {"speed": 0}, 8.0: {"speed": 2}})
    assert [s.trigger_ns for s in done] == [T0 + 3 * NS, T0 + 8 * NS]
    assert done[0].triggers == ["speed", "i_rd"]
    assert buf.stats["merged"] == 1 and buf.stats["triggered"] == 2
    # WARN does not trigger
    buf2 = SnapshotBuffer(SnapshotConfig(pre_s=1.0, post_s=1.0))
    done2, _ = stream(buf2, 5.0, 100.0, {2.0: {"speed": 1}})
    assert done2 == []


def test_cap_per_hour():
    buf = SnapshotBuffer(SnapshotConfig(pre_s=0.5, post_s=0.5, max_per_hour=2))
    changes = {}
    for k in range(5):          # 5 ERROR transitions, 10 s apart
        changes[2.0 + 10 * k] = {"speed": 2}
        changes[7.0 + 10 * k] = {"speed": 0}
    done, _ = stream(buf, 60.0, 50.0, changes)
    assert len(done) == 2
    assert buf.stats["suppressed"] == 3
    # the first snapshot (2 s) leaves the sliding hour at 3602 s: one more is allowed then
    assert buf.trigger(T0 + 3601 * NS, "speed") is None
    assert buf.trigger(T0 + 3603 * NS, "speed") is not None


def test_byte_cap_and_config_checks():
    buf = SnapshotBuffer(SnapshotConfig(pre_s=100.0, post_s=0.0, max_buffer_bytes=8 * 100))
    for k in range(1000):
        buf.add("/meas", T0 + k * 1000, k.to_bytes(8, "little"))
    assert buf.buffered == 100
    assert buf.stats["evicted_by_size"] == 900
    with pytest.raises(ValueError, match="pre_s"):
        SnapshotConfig(pre_s=-1)
    with pytest.raises(ValueError, match="max_per_hour"):
        SnapshotConfig(max_per_hour=0)
    with pytest.raises(ValueError, match="SnapshotConfig"):
        SnapshotBuffer({"pre_s": 1})
    assert buf.stats["diagnostics_undecodable"] == 0
    buf.on_diagnostics(T0, b"\x00\x01\x00\x00\x01")
    assert buf.stats["diagnostics_undecodable"] == 1


def test_written_snapshot_bag(tmp_path):
    buf = SnapshotBuffer(SnapshotConfig(pre_s=1.0, post_s=1.0))
    done, _ = stream(buf, 5.0, 100.0, {2.0: {"speed": 2}})
    (snap,) = done
    topics = {"/meas": ("std_msgs/msg/UInt64", [QosProfile()]),
              "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray",
                               [QosProfile(durability="transient_local", depth=1)])}
    path = write_snapshot(snap, tmp_path, topics)
    assert path.parent == tmp_path and path.name.startswith("snapshot_")
    assert path.name.endswith("_speed")
    r = BagReader(path)
    assert [(m.topic, m.timestamp, m.data) for m in r.messages()] == \
        [(m.topic, m.log_time, m.data) for m in sorted(snap.messages, key=lambda m: m.log_time)]
    custom = r.metadata["custom_data"]
    assert custom["fdi_monitor.snapshot.trigger_ns"] == str(T0 + 2 * NS)
    assert custom["fdi_monitor.snapshot.triggers"] == "speed"
