"""Fault profiles: values, windows, sums, spec parsing and its error messages."""
import math

import numpy as np
import pytest

from fdi_monitor import faults as F


def test_step_window_is_half_open():
    step = F.Step(2.0, start=1.0, end=3.0)
    assert step([0.999, 1.0, 2.0, 2.999, 3.0]).tolist() == [0, 2, 2, 2, 0]
    right = F.Step(2.0, start=1.0, end=3.0, closed="right")
    assert right([1.0, 1.001, 3.0, 3.001]).tolist() == [0, 2, 2, 0]


def test_sinusoid_b10_default_and_eq31_form():
    s = F.Sinusoid(20.0, frequency_hz=0.05, start=5.0)
    t = np.array([4.0, 5.0, 10.0])
    assert s(t).tolist() == pytest.approx([0.0, 0.0, 20.0])  # quarter period after onset
    z = F.Sinusoid(0.2, angular_frequency=0.523, phase=-1.57, time_origin=0.0, start=40.0,
                   closed="right")
    assert z(41.0) == pytest.approx(0.2 * math.sin(0.523 * 41.0 - 1.57))
    assert z(40.0) == 0.0
    with pytest.raises(ValueError, match="exactly one"):
        F.Sinusoid(1.0)


def test_ramp_hold_and_drift_limit():
    r = F.Ramp(0.5, start=0.0, end=2.0, hold=True)
    assert r([1.0, 2.0, 5.0]).tolist() == pytest.approx([0.5, 1.0, 1.0])
    d = F.Drift(0.1, start=1.0, limit=0.3)
    assert d([0.5, 2.0, 10.0]).tolist() == pytest.approx([0.0, 0.1, 0.3])
    assert F.Drift(-0.1, start=0.0, limit=0.3)(10.0) == pytest.approx(-0.3)


def test_intermittent_duty():
    p = F.Intermittent(1.0, period=1.0, duty=0.25, start=0.0)
    t = np.arange(0, 2, 0.125)
    assert p(t).sum() == pytest.approx(4.0)  # 2 samples on in each of 2 periods


def test_sum_and_piecewise():
    total = F.Step(1.0, start=0.0) + F.Ramp(1.0, start=1.0)
    assert isinstance(total, F.SumProfile)
    assert total([0.5, 2.0]).tolist() == pytest.approx([1.0, 2.0])
    pw = F.Piecewise((F.Segment(0, 1, F.Constant(3.0)), F.Segment(1, 2, F.Ramp(2.0, start=1.0))))
    assert pw([0.5, 1.5, 2.5]).tolist() == pytest.approx([3.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="overlap"):
        F.Piecewise((F.Segment(0, 2, F.Constant(1)), F.Segment(1, 3, F.Constant(1))))


def test_spec_round_trip_equals_original():
    spec = [{"type": "step", "amplitude": 1.5, "start": 2, "end": "inf"},
            {"type": "sinusoid", "amplitude": 0.3, "frequency_hz": 0.2, "start": 1},
            {"type": "piecewise", "segments": [
                {"start": 0, "end": 5, "profile": {"type": "ramp", "slope": 0.1}}]}]
    prof = F.profile_from_spec(spec)
    again = F.profile_from_spec(prof.to_spec())
    t = np.linspace(0, 10, 101)
    np.testing.assert_array_equal(prof(t), again(t))


@pytest.mark.parametrize("spec, message", [
    ({"type": "stepp", "amplitude": 1}, "`type` = 'stepp'"),
    ({"type": "step", "amplitude": 1, "amplitud": 2}, r"unknown field\(s\) \['amplitud'\]"),
    ({"type": "step", "amplitude": "big"}, "`amplitude` = 'big'"),
    ({"type": "step", "amplitude": 1, "start": 5, "end": 1}, "`end` = 1.0 must be greater"),
    ({"type": "intermittent", "amplitude": 1, "period": 0}, "`period` = 0"),
])
def test_bad_specs_name_the_field(spec, message):
    with pytest.raises(ValueError, match=message):
        F.profile_from_spec(spec, where="faults.speed")


def test_scenario_evaluates_per_channel_and_rejects_unknown_channel():
    sc = F.scenario_from_spec({"i_rq": {"type": "step", "amplitude": 2, "start": 1}},
                              ["speed", "i_rd", "i_rq"])
    out = sc.evaluate([0.0, 1.0])
    assert out.shape == (2, 3)
    assert out[:, 2].tolist() == [0.0, 2.0] and not out[:, :2].any()
    with pytest.raises(ValueError, match="unknown channel 'omega'"):
        F.scenario_from_spec({"omega": {"type": "zero"}}, ["speed"])
