"""The backend-free pipeline: field mapping with units, the input guard, status records,
the STALE tracker and the observer core (no middleware involved)."""
import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from fdi_monitor.pipeline import status as dg
from fdi_monitor.pipeline.core import ObserverCore
from fdi_monitor.pipeline.guard import InputGuard
from fdi_monitor.pipeline.mapping import (RPM_PER_RAD_S, FieldError, StreamMapping, compile_path,
                                          set_path, unit_factor)
from fdi_monitor.pipeline.stale import StaleTracker
from _small_monitor import small_monitor


def _vec(x, y, z):
    return NS(header=NS(stamp=NS(sec=0, nanosec=0)), vector=NS(x=x, y=y, z=z))


def test_unit_factor_rpm_and_errors():
    assert unit_factor("rad/s", "rpm") == pytest.approx(60 / (2 * math.pi))
    assert unit_factor("A", "A") == 1.0
    assert unit_factor("N·m", "Nm") == 1.0
    with pytest.raises(ValueError, match="different quantities"):
        unit_factor("rad/s", "A")
    with pytest.raises(ValueError, match="unknown"):
        unit_factor("furlong", "rpm")


def test_field_paths_get_and_set():
    msg = NS(position=[1.0, 2.0], wrench=NS(torque=NS(z=3.0)))
    assert compile_path("position[1]")(msg) == 2.0
    assert compile_path("wrench.torque.z")(msg) == 3.0
    with pytest.raises(FieldError, match="out of range"):
        compile_path("position[5]")(msg)
    with pytest.raises(FieldError, match="no field"):
        compile_path("velocity[0]")(msg)
    with pytest.raises(FieldError, match="bad component"):
        compile_path("position[x]")
    set_path(msg, "position[3]", 7.0)
    assert msg.position == [1.0, 2.0, 0.0, 7.0]
    set_path(msg, "wrench.torque.z", -1.0)
    assert msg.wrench.torque.z == -1.0


def test_stream_mapping_converts_and_reports():
    m = StreamMapping(["vector.x", "vector.y", "vector.z"], ["rad/s", "A", "A"], ["rpm", "A", "A"],
                      names=["speed", "i_rd", "i_rq"])
    ex = m.extract(_vec(10.0, 2.0, 3.0))
    assert ex.problem is None
    np.testing.assert_allclose(ex.values, [10 * RPM_PER_RAD_S, 2, 3])
    np.testing.assert_allclose(m.to_topic(ex.values), [10, 2, 3])
    bad = m.extract(_vec(float("nan"), 2.0, float("inf")))
    assert bad.problem == "non_finite" and bad.bad_channels == (0, 2)
    assert "speed" in bad.detail and "i_rq" in bad.detail
    assert m.extract(NS(vector=NS(x=1.0, y=2.0))).problem == "missing_field"
    assert m.extract(_vec("a", 1.0, 2.0)).problem == "not_a_number"
    short = StreamMapping(["data[0]", "data[3]"]).extract(NS(data=[1.0, 2.0]))
    assert short.problem == "wrong_length"
    with pytest.raises(ValueError, match="scales"):
        StreamMapping(["a", "b"], scales=[1.0])


def test_guard_counts_every_problem_kind():
    g = InputGuard(sample_time=1e-3, max_gap_samples=10)
    ms = 1_000_000
    v = g.check(0)
    assert v.accepted and v.reset
    assert g.check(1 * ms).accepted
    dup = g.check(1 * ms)
    assert not dup.accepted and dup.kind == "duplicate"
    ooo = g.check(0)
    assert not ooo.accepted and ooo.kind == "out_of_order"
    nan = g.check(2 * ms, "non_finite", "non-finite value in speed", (0,))
    assert not nan.accepted and nan.channels == (0,)
    # one missing sample after the rejected one: accepted, a gap of 1 is reported
    gap = g.check(4 * ms)
    assert gap.accepted and gap.kind == "gap" and gap.missing == 1 and not gap.reset
    # a long gap re-initialises
    far = g.check(100 * ms)
    assert far.accepted and far.reset and far.kind == "reinitialised" and far.missing == 95
    assert not g.check(None, "malformed", "truncated CDR").accepted
    assert g.counts["duplicate"] == 1 and g.counts["out_of_order"] == 1
    assert g.counts["non_finite"] == 1 and g.counts["malformed"] == 1
    assert g.counts["gap"] == 2 and g.counts["missing_samples"] == 96
    assert g.counts["reinitialised"] == 1
    assert g.counts["received"] == 8 and g.counts["accepted"] == 4 and g.counts["rejected"] == 4
    # a long run of rejected samples also re-initialises when valid input returns
    for k in range(101, 120):
        g.check(k * ms, "non_finite", "x")
    assert g.check(120 * ms).reset


def test_guard_rejects_bad_arguments():
    with pytest.raises(ValueError, match="sample_time"):
        InputGuard(0.0)
    with pytest.raises(ValueError, match="max_gap_samples"):
        InputGuard(1e-3, -1)


def test_stale_tracker_with_injected_clock():
    now = [100.0]
    st = StaleTracker(0.5, clock=lambda: now[0])
    assert not st.is_stale() and not st.ever_received
    now[0] += 0.6
    assert st.is_stale()
    st.note(2_000_000_000)
    assert not st.is_stale()
    now[0] += 0.25
    assert not st.is_stale()
    assert st.stale_stamp_ns() == 2_250_000_000
    now[0] += 0.5
    assert st.is_stale()
    recs = dg.stale_records([dg.StatusRecord("obs: speed", "dfim", dg.ERROR, "fault", [("a", "1")])],
                            st.silent_for(), st.timeout_s, st.ever_received)
    assert recs[0].level == dg.STALE and "no input for 0.750" in recs[0].message
    assert recs[0].value("a") == "1" and recs[0].value("silent_for_s") == "0.75"
    with pytest.raises(ValueError, match="timeout_s"):
        StaleTracker(0)


def test_diagnostic_records_roundtrip_through_runtime_messages():
    from fdi_monitor import runtime

    msgs = runtime.messages()
    recs = [dg.StatusRecord("obs: speed", "dfim", dg.ERROR, "fault detected",
                            [("threshold [rad/s]", dg.format_value(0.25)), ("detected", "true")]),
            dg.StatusRecord("obs: i_rd", "dfim", dg.OK, "OK", [])]
    arr = dg.to_msg(recs, 12_000_000_500, msgs)
    stamp, back = dg.from_msg(runtime.deserialize_message(runtime.serialize_message(arr), type(arr)))
    assert stamp == 12_000_000_500
    assert [(r.name, r.level, r.message, r.values) for r in back] == \
        [(r.name, r.level, r.message, r.values) for r in recs]


# ---------------------------------------------------------------- core with a real monitor

TS = 1e-3
MS = 1_000_000


def _stream(K=3000, seed=0):
    rng = np.random.default_rng(seed)
    mon, mm = small_monitor()
    u = np.repeat(rng.uniform(0.5, 3.5, size=K // 500 + 1), 500)[:K, None]
    V = mm.validity.validities(u, np.zeros((K, 2)))
    f = np.zeros((K, 2))
    f[1200:2200, 0] = 5.0
    y, _ = mm.simulate(u, V, f=f)
    return u, y + 0.02 * rng.normal(size=y.shape)


def _bad_sequence(u, y):
    """(t_ns, u, y, problem, detail, bad) with every kind of bad input sprinkled in."""
    K = len(u)
    seq = []
    for k in range(K):
        if 400 <= k < 420:           # a short gap: samples never arrive
            continue
        if 2500 <= k < 2600:         # a long gap: re-initialisation
            continue
        yk = y[k].copy()
        if k == 300:
            seq.append((k * MS, None, None, "non_finite", "non-finite value in b", (1,)))
            continue
        seq.append((k * MS, u[k], yk, None, "", ()))
        if k == 500:
            seq.append((k * MS, u[k], yk, None, "", ()))           # duplicate
        if k == 600:
            seq.append(((k - 5) * MS, u[k], yk, None, "", ()))     # out of order
        if k == 700:
            seq.append((None, None, None, "wrong_length", "field 'data[3]' out of range", ()))
    return seq


def _core(mon):
    return ObserverCore(mon, ("a", "b"), TS, node_name="obs", hardware_id="test",
                        max_gap_samples=50, warn_hold_s=0.2, diagnostics_period_s=0.05)


def test_core_live_path_equals_batch_path_with_bad_input():
    u, y = _stream()
    seq = _bad_sequence(u, y)
    live = _core(small_monitor()[0])
    out_live = [live.offer(t, uu, yy, p, d, b) for t, uu, yy, p, d, b in seq]
    batch = _core(small_monitor()[0])
    U = np.array([s[1] if s[1] is not None else [0.0] for s in seq])
    Y = np.array([s[2] if s[2] is not None else [0.0, 0.0] for s in seq])
    out_batch = batch.process_batch([s[0] for s in seq], U, Y, [(s[3], s[4], s[5]) for s in seq])
    assert len(out_live) == len(out_batch) == len(seq)
    n_steps = 0
    for a, b in zip(out_live, out_batch):
        assert a.verdict == b.verdict
        assert (a.step is None) == (b.step is None)
        if a.step is not None:
            n_steps += 1
            np.testing.assert_array_equal(np.asarray(a.step.fault_estimate), np.asarray(b.step.fault_estimate))
            np.testing.assert_array_equal(np.asarray(a.step.detected), np.asarray(b.step.detected))
        assert (a.statuses is None) == (b.statuses is None)
        if a.statuses is not None:
            assert [(s.level, s.message, s.values) for s in a.statuses] == \
                [(s.level, s.message, s.values) for s in b.statuses]
    assert live.guard.counts == batch.guard.counts
    c = live.guard.counts
    assert c["non_finite"] == 1 and c["duplicate"] == 1 and c["out_of_order"] == 1
    assert c["wrong_length"] == 1 and c["reinitialised"] == 1 and c["gap"] >= 2
    assert n_steps == c["accepted"]
    # the fault on channel a (1.2 s - 2.2 s) is detected, b never flags from it
    detected = np.array([np.asarray(o.step.detected) for o in out_live if o.step is not None])
    assert detected[:, 0].any() and not detected[:, 1].any()


def test_output_values_are_the_monitor_outputs_in_topic_units():
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters

    p = preset_parameters("satellite")
    app = ObserverApp(ObserverConfig.from_params(p), node_name="sat")
    rng = np.random.default_rng(3)
    n_out = 0
    for k in range(1, 400):
        o = app.core.offer(k * 2 * MS, rng.normal(size=3) * 0.01, rng.normal(size=3) * 1e-3)
        values = app.outputs_of(o)
        if values is None:
            continue
        n_out += 1
        assert list(values) == ["estimate", "residual", "fault", "evaluation"]
        np.testing.assert_array_equal(values["fault"], np.asarray(o.step.fault_estimate) * app.fault_to_topic)
        np.testing.assert_array_equal(values["estimate"], np.asarray(o.step.y_hat) * app.y_to_topic)
    assert n_out == 399


def test_core_reports_each_problem_as_warn_with_reason():
    u, y = _stream(K=1200)
    core = _core(small_monitor()[0])
    for k in range(200):
        core.offer(k * MS, u[k], y[k])
    ok = core.last_statuses
    assert [s.level for s in ok] == [dg.OK, dg.OK]
    o = core.offer(200 * MS, None, None, "non_finite", "non-finite value in b", (1,))
    assert o.step is None and o.statuses is not None   # published at once, no estimate
    lv = {s.name: (s.level, s.message) for s in o.statuses}
    assert lv["obs: a"][0] == dg.OK
    assert lv["obs: b"][0] == dg.WARN and "non_finite" in lv["obs: b"][1]
    assert o.statuses[1].value("rejected") == "1"
    o = core.offer(200 * MS, u[200], y[200])      # duplicate of the rejected stamp
    assert o.step is None and all(s.level == dg.WARN and "duplicate" in s.message for s in o.statuses)
    # the WARN expires warn_hold_s (0.2 s) of stamp time after the last problem
    for k in range(201, 500):
        core.offer(k * MS, u[k], y[k])
    assert [s.level for s in core.last_statuses] == [dg.OK, dg.OK]
    # a long gap re-initialises and says so
    o = core.offer(900 * MS, u[900], y[900])
    assert o.verdict.reset and all("reinitialised" in s.message for s in o.statuses)
