"""PlausibilityCheck: range and rate rejection with a reason, hold of the last accepted value,
a persistent implausible value as that sensor's fault, a persistent step accepted, batch ==
per sample; in the monitor: an absurd value leaves the state finite and a later fault is still
detected; a stuck-out-of-range sensor is reported on its channel."""
import numpy as np
import pytest

from fdi_monitor.envelope import ValidityGuard
from fdi_monitor.plausibility import IMPLAUSIBLE, PlausibilityCheck

TS = 1e-3


def _check(persist=5):
    # u in [0, 10], y0 in [-100, 100], y1 in [-5, 5]; rates 1e3/s, 1e5/s, 1e3/s (1 A per sample)
    return PlausibilityCheck(("f",), ("speed", "i"), [0.0, -100.0, -5.0], [10.0, 100.0, 5.0],
                             [1e3, 1e5, 1e3], TS, persist=persist)


def test_absurd_value_is_rejected_with_a_reason_and_held():
    c = _check()
    assert c.check([1.0], [10.0, 1.0]).ok
    v = c.check([1.0], [1e200, 1.0])
    assert not v.ok and v.kind == IMPLAUSIBLE and v.rejected == ("y[speed]",)
    assert v.detail == "y[speed] = 1e+200 outside [-100, 100]"
    assert v.y.tolist() == [10.0, 1.0] and v.faulty == ()
    v = c.check([1.0], [np.nan, 1.0])
    assert not v.ok and "y[speed] = nan outside" in v.detail and v.y[0] == 10.0
    assert c.check([1.0], [10.5, 1.0]).ok      # back to normal


def test_rate_spike_is_rejected_and_a_step_that_stays_is_accepted():
    c = _check(persist=5)
    c.check([1.0], [0.0, 0.0])
    v = c.check([1.0], [0.0, 3.0])              # 3 A in one sample, the bound is 1 A
    assert not v.ok and "y[i] = 3 changed by 3 in 1 sample(s)" in v.detail and v.y[1] == 0.0
    v = c.check([1.0], [0.0, 0.0])              # spike gone: accepted again
    assert v.ok
    # a new level that stays (each sample consistent with the previous one) is accepted after
    # 5 samples, before the rate bound over the elapsed time (1 A per sample) would allow it
    oks = [c.check([1.0], [0.0, 4.5]).ok for _ in range(7)]
    assert oks == [False, False, False, False, True, True, True]
    # the bound grows with the time since the last accepted value: a 2.5 A step is a ramp of
    # 1 A per sample seen at its third sample
    c.check([1.0], [0.0, 2.0])
    oks = [c.check([1.0], [0.0, 4.5 + s]).ok for s in (2.5, -2.5, 2.5)]
    assert oks == [False, True, False]


def test_persistent_out_of_range_output_is_that_sensors_fault_and_an_input_never_is():
    c = _check(persist=4)
    c.check([1.0], [0.0, 0.0])
    faulty = [c.check([1.0], [0.0, 50.0]).faulty for _ in range(6)]
    assert faulty == [(), (), (), (1,), (1,), (1,)]
    assert c.check([1.0], [0.0, 0.0]).faulty == ()      # plausible again: no longer reported
    faults_u = [c.check([50.0], [0.0, 0.0]).faulty for _ in range(6)]
    assert all(f == () for f in faults_u)


def test_batch_equals_per_sample_on_a_sequence_with_every_kind_of_bad_value():
    rng = np.random.default_rng(0)
    K = 400
    U = rng.uniform(0, 10, (K, 1))
    Y = np.column_stack([np.cumsum(rng.normal(0, 1, K)), np.sin(np.arange(K) / 50.0)])
    Y[50, 0] = 1e300
    Y[60:80, 1] = 40.0          # stuck out of range
    Y[100, 1] += 2.0            # spike
    Y[200:260, 1] += 1.5        # step that stays
    U[300, 0] = -np.inf
    seq, bat = _check(), _check()
    b = bat.batch(U, Y)
    for k in range(K):
        v = seq.check(U[k], Y[k])
        assert v.ok == b.ok[k] and v.detail == b.detail[k]
        assert np.array_equal(v.u, b.u[k]) and np.array_equal(v.y, b.y[k])
        assert sorted(v.faulty) == np.flatnonzero(b.faulty[k]).tolist()
    assert not b.ok[[50, 60, 100, 200, 300]].any() and b.faulty[70:80, 1].all()
    # and the vectorised fast path (nothing rejected) leaves the same state as the loop
    clean_U, clean_Y = np.full((50, 1), 1.0), np.zeros((50, 2))
    a, c = _check(), _check()
    a.batch(clean_U, clean_Y)
    for k in range(50):
        c.check(clean_U[k], clean_Y[k])
    assert a.get_state() == c.get_state()


def test_limits_from_data_are_ten_times_the_span_and_can_be_overridden():
    rng = np.random.default_rng(1)
    u = rng.uniform(40, 50, (1000, 1))
    y = np.column_stack([rng.uniform(0, 200, 1000), rng.uniform(-1, 1, 1000)])
    c = PlausibilityCheck.from_data(u, y, ("f",), ("speed", "i"), TS)
    span = y[:, 0].max() - y[:, 0].min()
    assert np.isclose(c.high[1] - c.low[1], 10 * span)
    assert np.isclose(c.max_rate[1], 10 * np.abs(np.diff(y[:, 0])).max() / TS)
    c2 = c.with_overrides({"speed": {"range": [-10, 10]}, "i": {"max_rate": 5.0}})
    assert c2.low[1] == -10 and c2.high[1] == 10 and c2.max_rate[2] == 5.0 and c2.max_rate[1] == c.max_rate[1]
    with pytest.raises(ValueError, match="'torque'"):
        c.with_overrides({"torque": {"range": [0, 1]}})
    with pytest.raises(ValueError, match="persist"):
        PlausibilityCheck(("f",), ("y",), [0, 0], [1, 1], [1, 1], TS, persist=0)
    with pytest.raises(ValueError, match="high"):
        PlausibilityCheck(("f",), ("y",), [0, 1], [1, 1], [1, 1], TS)


# -- in the monitor ------------------------------------------------------------------------
def _monitor(plausibility):
    from test_envelope import _monitor as envelope_test_monitor

    return envelope_test_monitor(None if plausibility is None else ValidityGuard(None, None, plausibility, 2))


def _plaus(persist=20):
    from test_envelope import _record

    _, u, y = _record(0, K=20000)
    return PlausibilityCheck.from_data(u, y, ("u",), ("a", "b"), TS, persist=persist)


def test_monitor_stays_finite_after_an_absurd_value_and_still_detects_a_later_fault():
    from test_envelope import _record

    t, u, y = _record(4, K=6000)
    y[4000:, 1] += 3.0 * (1 - np.exp(-(t[4000:] - t[4000]) / 0.002))   # a fault on b
    clean = _monitor(None)
    clean.reset(u[0], y[0])
    ref = clean.run_batch(t, u, y)
    y[1000, 0] = 1e200                                                   # absurd values before it
    y[1001, 1] = 1e150
    mon = _monitor(_plaus())
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    assert np.isfinite(b.x_hat).all() and np.abs(b.x_hat).max() < 1e3
    assert not b.plausible[1000] and b.implausible_detail[1000].startswith("y[a] = 1e+200 outside")
    assert not b.plausible[1001] and b.plausible[1002:3999].all()
    assert not (b.level[1001:3999] == 2).any()
    assert b.detected[4000:4300, 1].any()
    # the held values cost next to nothing: the same state as without the absurd samples
    assert np.allclose(b.x_hat[2000:], ref.x_hat[2000:], atol=1e-6)
    assert np.array_equal(b.detected[2000:], ref.detected[2000:])
    mon.reset(u[0], y[0])
    for k in range(len(t)):
        s = mon.step(t[k], u[k], y[k])
        assert s.plausible == b.plausible[k] and s.implausible_detail == b.implausible_detail[k]
        assert np.array_equal(s.level, b.level[k]) and np.array_equal(s.x_hat, b.x_hat[k])


def test_monitor_reports_a_sensor_stuck_beyond_its_range_as_that_channels_fault():
    from test_envelope import _record

    t, u, y = _record(6, K=3000)
    y[1000:, 0] = 1e6              # the sensor of a delivers an impossible constant
    mon = _monitor(_plaus(persist=20))
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    assert not b.implausible_channels[:1019].any()
    assert b.implausible_channels[1019:, 0].all() and not b.implausible_channels[:, 1].any()
    assert (b.level[1019:, 0] == 2).all() and b.detected[1019:, 0].all() and b.isolated[1019:, 0].all()
    assert not b.isolated[:, 1].any()
    s = b[2000]
    assert s.implausible_channels == [0] and s.isolated == [0]
