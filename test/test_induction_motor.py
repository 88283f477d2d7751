"""The section 6 induction-motor bench (dfim_fdi.induction_motor): steady state at 600 rpm,
slip growing with load, the series stator resistor changing the current, sensors, faults."""
import math

import numpy as np
import pytest

from dfim_fdi.excitation import SignalSpec
from dfim_fdi.induction_motor import (COUNTS_PER_REV, ImParameters, ImScenario, ImSimulator,
                                      steady_state)

RPM = 60.0 / (2.0 * math.pi)


def _constant_scenario(load=0.0, r_ext=0.0, f=20.0):
    return ImScenario(frequency=SignalSpec("constant", value=f), load=SignalSpec("constant", value=load),
                      r_ext=SignalSpec("constant", value=r_ext))


def test_steady_state_near_600_rpm_at_20_hz_and_is_a_fixed_point():
    run = ImSimulator(scenario=_constant_scenario(load=0.0), seed=3).run(2.0)
    speed_rpm = run.y_true[:, 0] * RPM
    assert 590.0 < speed_rpm.mean() < 600.0            # no-load slip below 2 %
    assert np.ptp(run.y_true[:, 0]) < 1e-6              # steady state stays put
    # the encoder speed is the true speed quantised to 2π/(4096 W T_s)
    q = ImParameters().speed_resolution
    assert abs(run.y[:, 0].mean() - run.y_true[:, 0].mean()) < q
    steps = np.unique(np.round(run.y[:, 0] / q, 6))
    assert np.allclose(steps, np.round(steps))


def test_slip_grows_with_load():
    p = ImParameters()
    sync = 2 * math.pi * 20.0 / p.N_p
    slips = [1 - steady_state(p, 20.0, load)[4] / sync for load in (0.0, 1.0, 2.5, 5.0)]
    assert all(b > a for a, b in zip(slips, slips[1:]))
    assert slips[0] < 0.02 and 0.03 < slips[-1] < 0.15
    # the simulated run agrees with the steady-state solver
    run = ImSimulator(scenario=_constant_scenario(load=5.0), seed=0).run(1.0)
    assert abs(run.y_true[-1, 0] - (1 - slips[-1]) * sync) < 1e-6


def test_rated_point_at_50_hz_is_that_of_a_1_kw_motor():
    p = ImParameters()
    # load level such that T_L = 6.7 N·m (1 kW at ~1 430 rpm) at the resulting speed: iterate
    level = 2.8
    for _ in range(20):
        x = steady_state(p, 50.0, level)
        torque = level * x[4] / (2 * math.pi * 10.0)
        level *= 6.7 / torque
    rpm = x[4] * RPM
    assert 1380 < rpm < 1470
    assert 900 < 6.7 * x[4] < 1100                      # ~1 kW shaft power


def test_series_stator_resistor_changes_the_current():
    a = ImSimulator(scenario=_constant_scenario(load=4.0, r_ext=0.0), seed=0).run(1.0)
    b = ImSimulator(scenario=_constant_scenario(load=4.0, r_ext=3.0), seed=0).run(1.0)
    ia, ib = a.y_true[:, 1].mean(), b.y_true[:, 1].mean()
    assert abs(ia - ib) > 0.02                          # well above the Hall noise mean error
    assert b.y_true[:, 0].mean() < a.y_true[:, 0].mean()  # less flux, more slip


def test_hall_noise_and_injected_faults():
    faults = {"speed": {"type": "step", "amplitude": 5.0, "start": 1.0, "end": 1.5},
              "i_s": {"type": "step", "amplitude": 0.5, "start": 0.2, "end": 0.4}}
    run = ImSimulator(faults=faults, seed=2).run(2.0)
    t = run.t
    err = run.y - run.y_true
    on_s = (t >= 1.0) & (t < 1.5)
    on_i = (t >= 0.2) & (t < 0.4)
    assert np.allclose(run.faults[on_s, 0], 5.0) and np.all(run.faults[~on_s, 0] == 0)
    assert abs(err[on_s, 0].mean() - 5.0) < 0.2
    assert abs(err[on_i, 1].mean() - 0.5) < 0.02
    assert 0.01 < err[~on_i, 1].std() < 0.06            # Hall noise σ = 0.03 A per phase
    # same seed, same numbers; another seed, another realisation
    again = ImSimulator(faults=faults, seed=2).run(2.0)
    assert np.array_equal(again.y, run.y)
    other = ImSimulator(faults=faults, seed=5).run(2.0)
    assert not np.array_equal(other.u, run.u)


def test_default_scenario_spans_loads_and_resistances():
    run = ImSimulator(seed=4).run(60.0)
    assert run.load_level.min() < 1.5 and run.load_level.max() > 3.5
    assert np.ptp(run.r_ext) > 0.5
    assert 19.0 <= run.u.min() and run.u.max() <= 21.0
    assert COUNTS_PER_REV == 4096


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="R_s"):
        ImParameters(R_s=-1.0)
    with pytest.raises(ValueError, match="encoder_window"):
        ImParameters(encoder_window=0)
    with pytest.raises(ValueError, match="duration"):
        ImSimulator().run(0.0)
    with pytest.raises(ValueError, match="pull-out"):
        steady_state(ImParameters(), 20.0, 60.0)


def test_the_stream_gives_the_run_in_any_blocks():
    run = ImSimulator(seed=7).run(3.0)
    sim = ImSimulator(seed=7)
    parts = [sim.advance(n) for n in (1, 99, 400, 1000)]
    for key in ("y", "u", "y_true", "faults"):
        assert np.array_equal(np.concatenate([getattr(p, key) for p in parts]), getattr(run, key)), key
    assert np.array_equal(np.concatenate([p.t for p in parts]), run.t)
    sim.reset()
    assert np.array_equal(sim.advance(1500).y, run.y)
    with pytest.raises(ValueError, match="n_samples"):
        sim.advance(0)


def test_scenario_parameter_sets_load_and_resistor():
    assert ImScenario.from_parameter("bench") == ImScenario()
    sc = ImScenario.from_parameter("{load: {kind: constant, value: 2.5}, r_ext: {kind: constant, value: 1.0}}")
    assert sc.load == SignalSpec("constant", value=2.5) and sc.frequency == ImScenario().frequency
    run = ImSimulator(scenario=sc, seed=1).run(1.0)
    assert np.all(run.load_level == 2.5) and np.all(run.r_ext == 1.0)
    with pytest.raises(ValueError, match="scenario"):
        ImScenario.from_parameter("monitoring")
    with pytest.raises(ValueError, match="unknown key"):
        ImScenario.from_parameter("{torque: {kind: constant}}")
    with pytest.raises(ValueError, match="scenario"):
        ImScenario.from_parameter("{load: {kind: constant, bogus: 1}}")


def test_registered_plant_streams_the_bench_for_the_simulator_node():
    from dfim_fdi.registration import ImAdapter
    from fdi_monitor.pipeline.simulation import make_plant, preset_parameters

    params = dict(preset_parameters("im"), seed=5, duration_s=1.0,
                  faults="{i_s: {type: step, amplitude: 0.5, start: 0.2, end: 0.4}}")
    spec, plant = make_plant(params)
    assert spec.name == "im" and isinstance(plant, ImAdapter) and plant.sample_time == 0.002
    assert params["measurement_topic"] == "/im/measurement" and spec.measurement.fields == ("vector.x", "vector.y")
    blocks = [plant.next_block(100) for _ in range(5)]
    run = ImSimulator(seed=5, faults={"i_s": {"type": "step", "amplitude": 0.5, "start": 0.2, "end": 0.4}}).run(1.0)
    y = np.concatenate([b["y"] for b in blocks])
    u = np.concatenate([b["u"] for b in blocks])
    assert np.array_equal(y, run.y) and np.array_equal(u[:, 0], run.u[:, 0]) and np.array_equal(u[:, 1], run.voltage)
    assert np.concatenate([b["faults"] for b in blocks])[150, 1] == 0.5
    quiet = ImAdapter(seed=5, noise_std=[0.0, 0.0]).next_block(50)
    assert np.allclose(quiet["y"][:, 1], quiet["y_true"][:, 1], atol=1e-9)
    with pytest.raises(ValueError, match="noise_std"):
        ImAdapter(noise_std=[1.0, 0.03])
    with pytest.raises(ValueError, match="faults"):
        ImAdapter(faults="section6")
