"""Augmented Kalman bias observer and the per-channel observer mix.

A synthetic coupled ARX(2) plant with known coefficients and a sensor step: the observer's
bias estimate must converge to the step on its own channel (and stay near zero on the other),
reach 63 % of it within the designed τ_b, give identical numbers streamed and batched
(across a state round trip), and load from a monitor-style config; the mix must report each
channel from its chosen member.
"""
import numpy as np
import pytest

from fdi_monitor import observers
from fdi_monitor.observers.channel_mix import ChannelMixObserver
from fdi_monitor.observers.kalman_bias import (ArxModel, BiasKalmanObserver, bias_intensity_for_time_constant,
                                               identify_arx)

TS = 1e-3


def _plant(K=6000, seed=0, step_at=3000, step=(0.0, 0.5)):
    rng = np.random.default_rng(seed)
    A = np.array([[[1.2, 0.05], [0.0, 1.1]], [[-0.3, 0.0], [0.02, -0.2]]])
    B = np.array([[[0.1], [0.05]], [[0.05], [0.02]]])
    c = np.array([0.01, -0.02])
    U = np.repeat(rng.normal(size=(K // 100, 1)), 100, axis=0)
    Y = np.zeros((K, 2))
    for k in range(2, K):
        Y[k] = A[0] @ Y[k - 1] + A[1] @ Y[k - 2] + B[0] @ U[k - 1] + B[1] @ U[k - 2] + c + 0.002 * rng.normal(size=2)
    Ym = Y + 0.01 * rng.normal(size=(K, 2))
    Ym[step_at:] += step
    return U, Ym


def test_identified_filter_estimates_a_sensor_step_and_step_equals_batch():
    U, Y = _plant(step=(0.0, 0.0), seed=1)
    model = identify_arx(U, Y, 2, TS, (0.01, 0.01))
    qb = bias_intensity_for_time_constant(model, 0.05)
    U2, Y2 = _plant(seed=2)
    obs = BiasKalmanObserver(model, qb)
    obs.reset(U2[0], Y2[0])
    b = obs.run_batch(U2, Y2)
    est = b.fault_signal
    assert abs(est[5500:, 1].mean() - 0.5) < 0.05
    assert abs(est[5500:, 0].mean()) < 0.05
    rise = np.flatnonzero(est[3000:, 1] >= 0.63 * 0.5)[0] * TS
    assert rise < 0.1
    obs2 = BiasKalmanObserver(model, qb)
    obs2.reset(U2[0], Y2[0])
    rows = []
    for k in range(len(Y2)):
        if k == 2500:
            state = obs2.get_state()
            obs2 = BiasKalmanObserver(model, qb)
            obs2.set_state(state)
        rows.append(obs2.step(U2[k], Y2[k]))
    for name in ("x_hat", "y_hat", "f_hat", "residual", "fault_signal"):
        np.testing.assert_array_equal(np.stack([getattr(r, name) for r in rows]), getattr(b, name))


def test_config_mix_and_errors(tmp_path):
    U, Y = _plant(step=(0.0, 0.0), seed=3)
    model = identify_arx(U, Y, 2, TS, (0.01, 0.01), output_names=("a", "b"))
    model.save(tmp_path / "arx.yaml")
    again = ArxModel.load(tmp_path / "arx.yaml")
    np.testing.assert_array_equal(again.A, model.A)
    cfg = {"kind": "kalman_bias", "model": "arx.yaml", "bias_intensity": [1e-6, 1e-4]}
    kb = observers.create(cfg, tmp_path)
    kb2 = observers.create(dict(cfg, bias_intensity=[1e-4, 1e-6]), tmp_path)
    mix = observers.create({"kind": "channel_mix", "observers": [cfg, dict(cfg, bias_intensity=[1e-4, 1e-6])],
                            "source": [1, 0]}, tmp_path)
    assert isinstance(mix, ChannelMixObserver) and "kalman_bias" in observers.registered_kinds()
    U2, Y2 = _plant(seed=4)
    for o in (kb, kb2, mix):
        o.reset(U2[0], Y2[0])
    b1, b2, bm = kb.run_batch(U2, Y2), kb2.run_batch(U2, Y2), mix.run_batch(U2, Y2)
    np.testing.assert_array_equal(bm.fault_signal[:, 0], b2.fault_signal[:, 0])
    np.testing.assert_array_equal(bm.fault_signal[:, 1], b1.fault_signal[:, 1])
    mix.reset(U2[0], Y2[0])
    steps = [mix.step(U2[k], Y2[k]) for k in range(200)]
    np.testing.assert_array_equal(np.stack([s.fault_signal for s in steps]), bm.fault_signal[:200])
    with pytest.raises(ValueError, match="source"):
        ChannelMixObserver([kb, kb2], [0, 2])
    with pytest.raises(ValueError, match="bias_intensity"):
        BiasKalmanObserver(model, [1e-4])
    with pytest.raises(ValueError, match="unknown keys"):
        observers.create(dict(cfg, gains=1), tmp_path)


def _plant_with_disturbance(K=20000, seed=0, step_at=None, step=(0.0, 0.0)):
    """ARX(2) with a measured input u and an unmeasured PRBS-like input d (a load)."""
    rng = np.random.default_rng(seed)
    A = np.array([[[0.8, 0.05], [0.0, 0.7]], [[-0.3, 0.0], [0.02, -0.2]]])
    B = np.array([[[0.1], [0.05]], [[0.05], [0.02]]])
    D = np.array([[[1.0], [-0.5]], [[0.5], [0.25]]])
    U = np.repeat(rng.normal(size=(K // 100, 1)), 100, axis=0)
    W = np.repeat(rng.integers(0, 2, size=(K // 200, 1)).astype(float), 200, axis=0)
    Y = np.zeros((K, 2))
    for k in range(2, K):
        Y[k] = (A[0] @ Y[k - 1] + A[1] @ Y[k - 2] + B[0] @ U[k - 1] + B[1] @ U[k - 2]
                + D[0] @ W[k - 1] + D[1] @ W[k - 2] + 0.002 * rng.normal(size=2))
    Ym = Y + 0.001 * rng.normal(size=(K, 2))
    if step_at is not None:
        Ym[step_at:] += step
    return U, Ym, W


def test_unmeasured_input_state_removes_its_effect_from_the_bias_estimate(tmp_path):
    """A model identified with the disturbance recorded (``W``) and a Gauss–Markov state for it:
    on a record where the disturbance is not measured, the fault-free bias estimate spreads
    far less than that of the filter whose model lumps the disturbance into the equation error
    (same bias intensity); a constant sensor offset is still estimated in full (the filter's
    fixed point has zero innovation, so the decaying disturbance state returns to zero), step
    == batch, and the config checks name the missing keys."""
    U, Y, W = _plant_with_disturbance(seed=1)
    plain = identify_arx(U, Y, 2, TS, (0.001, 0.001))
    aware = identify_arx(U, Y, 2, TS, (0.001, 0.001), W=W, disturbance_names=("load",))
    assert aware.n_disturbances == 1 and plain.n_disturbances == 0
    # the disturbance's static gain (I − Σ A_i)⁻¹ Σ D_i is identified (true: from the plant's coefficients)
    dc_true = np.linalg.solve(np.eye(2) - np.array([[0.5, 0.05], [0.02, 0.5]]), [1.5, -0.25])
    dc = np.linalg.solve(np.eye(2) - aware.A.sum(axis=0), aware.D.sum(axis=0)).ravel()
    np.testing.assert_allclose(dc, dc_true, rtol=0.1)
    qb, qd, tau_d = [1e-3, 1e-3], [1.0], [1.0]
    U2, Y2, _ = _plant_with_disturbance(seed=2)
    spread = {}
    for name, obs in (("plain", BiasKalmanObserver(plain, qb)),
                      ("aware", BiasKalmanObserver(aware, qb, disturbance_intensity=qd, disturbance_time_constant=tau_d))):
        obs.reset(U2[0], Y2[0])
        spread[name] = np.abs(obs.run_batch(U2, Y2).fault_signal[2000:]).max(axis=0)
    assert np.all(spread["aware"] < 0.3 * spread["plain"]), spread
    # the approach to the fixed point is slow where the bias and the disturbance look alike at
    # low frequency (here: a faster bias and a shorter-lived disturbance)
    obs = BiasKalmanObserver(aware, [1e-2, 1e-2], disturbance_intensity=[0.1], disturbance_time_constant=[0.2])
    y0 = aware.steady_output(np.zeros(1))
    L = 30000
    Yc = np.tile(y0, (L, 1))
    Yc[1:, 0] += 0.5
    obs.reset(np.zeros(1), y0)
    b = obs.run_batch(np.zeros((L, 1)), Yc)
    assert abs(b.fault_signal[-1, 0] - 0.5) < 0.01 and abs(b.fault_signal[-1, 1]) < 0.01
    obs.reset(U2[0], Y2[0])
    ref = obs.run_batch(U2[:300], Y2[:300])
    obs.reset(U2[0], Y2[0])
    rows = [obs.step(U2[k], Y2[k]) for k in range(300)]
    np.testing.assert_array_equal(np.stack([r.fault_signal for r in rows]), ref.fault_signal)
    aware.save(tmp_path / "arx_d.yaml")
    assert ArxModel.load(tmp_path / "arx_d.yaml").disturbance_names == ("load",)
    cfg = {"kind": "kalman_bias", "model": "arx_d.yaml", "bias_intensity": qb}
    with pytest.raises(ValueError, match="disturbance_intensity"):
        observers.create(cfg, tmp_path)
    kb = observers.create(dict(cfg, disturbance_intensity=qd, disturbance_time_constant=tau_d), tmp_path)
    direct = BiasKalmanObserver(aware, qb, disturbance_intensity=qd, disturbance_time_constant=tau_d)
    for o in (kb, direct):
        o.reset(U2[0], Y2[0])
    np.testing.assert_array_equal(kb.run_batch(U2[:300], Y2[:300]).fault_signal,
                                  direct.run_batch(U2[:300], Y2[:300]).fault_signal)
    with pytest.raises(ValueError, match="disturbance_time_constant"):
        BiasKalmanObserver(aware, qb, disturbance_intensity=qd)
    with pytest.raises(ValueError, match="`W`"):
        identify_arx(U, Y, 2, TS, (0.001, 0.001), W=W[:-1])


def test_leak_compensation_removes_the_other_sensors_fault_from_the_channel():
    """``leak_compensation``: the leak a large step of sensor b causes in channel a's bias
    estimate is predicted by the filter's own dynamics and taken out (the compensated signal's
    largest excursion after the step is a fraction of the raw one); with sensor b's estimate
    inside its dead zone (fault-free) the fault signal is the raw bias estimate exactly; a
    step on a itself is still estimated in full; f_hat stays raw; step == batch across a
    state round trip; malformed configs are refused by name."""
    U, Y = _plant(step=(0.0, 0.0), seed=1)
    model = identify_arx(U, Y, 2, TS, (0.01, 0.01), output_names=("a", "b"))
    qb = bias_intensity_for_time_constant(model, 0.05)
    raw = BiasKalmanObserver(model, qb)
    U0, Y0 = _plant(step=(0.0, 0.0), seed=5)
    raw.reset(U0[0], Y0[0])
    dz_b = 1.2 * np.abs(raw.run_batch(U0, Y0).f_hat[:, 1]).max()
    lc = {"channels": ["a"], "dead_zone": [0.0, dz_b], "widen": 1.0, "hold_time": 0.05}
    comp = BiasKalmanObserver(model, qb, leak_compensation=lc)
    # fault-free: identical to the raw filter while b's estimate stays inside its dead zone
    comp.reset(U0[0], Y0[0])
    raw.reset(U0[0], Y0[0])
    fc, fr = comp.run_batch(U0, Y0), raw.run_batch(U0, Y0)
    np.testing.assert_array_equal(fc.fault_signal, fr.fault_signal)
    # a large step on b: the leak into a's fault signal shrinks
    U2, Y2 = _plant(seed=2, step=(0.0, 2.0))
    raw.reset(U2[0], Y2[0])
    comp.reset(U2[0], Y2[0])
    fr, fc = raw.run_batch(U2, Y2), comp.run_batch(U2, Y2)
    after = slice(3000, 3500)
    leak_raw = np.abs(fr.fault_signal[after, 0]).max()
    leak_comp = np.abs(fc.fault_signal[after, 0]).max()
    assert leak_raw > 0.05, leak_raw          # the uncompensated filter does leak here
    assert leak_comp < 0.5 * leak_raw, (leak_comp, leak_raw)
    np.testing.assert_array_equal(fc.f_hat, fr.f_hat)
    np.testing.assert_array_equal(fc.fault_signal[:, 1], fr.fault_signal[:, 1])
    # a step on the compensated channel itself
    U3, Y3 = _plant(seed=3, step=(0.5, 0.0))
    comp.reset(U3[0], Y3[0])
    assert abs(comp.run_batch(U3, Y3).fault_signal[5500:, 0].mean() - 0.5) < 0.05
    # streamed == batched across a state round trip
    comp.reset(U2[0], Y2[0])
    ref = comp.run_batch(U2[:3300], Y2[:3300]).fault_signal
    comp.reset(U2[0], Y2[0])
    rows = []
    for k in range(3300):
        if k == 3050:
            state = comp.get_state()
            comp = BiasKalmanObserver(model, qb, leak_compensation=lc)
            comp.set_state(state)
        rows.append(comp.step(U2[k], Y2[k]).fault_signal)
    np.testing.assert_array_equal(np.stack(rows), ref)
    with pytest.raises(ValueError, match="leak_state"):
        BiasKalmanObserver(model, qb, leak_compensation=lc).set_state({"state": state["state"]})
    for bad, what in ((dict(lc, channels=["c"]), "channels"), (dict(lc, channels=["a", "b"]), "source"),
                      (dict(lc, dead_zone=[0.0, -1.0]), "dead_zone"), (dict(lc, widen=-1), "widen"),
                      (dict(lc, hold_time=0), "hold_time"), ({"channels": ["a"]}, "keys")):
        with pytest.raises(ValueError, match=what):
            BiasKalmanObserver(model, qb, leak_compensation=bad)


def test_shipped_speed_kalman_monitor_detects_a_small_speed_step_without_cross_flags():
    """config/dfim_monitor_speed_kf.yaml: speed from the Kalman filter (with its load-torque state), currents from the
    multiobserver; quiet on a fresh fault-free record, a 1 rpm speed-sensor step flagged on
    its own channel only, a 3 A i_rd sensor step (the demo's) not on the speed channel (the
    cross-leak compensation; without it the same record flags speed), and the monitor's
    step loop equals its batch."""
    from pathlib import Path

    from dfim_fdi import monitor_design as md
    from fdi_monitor.monitor import load_monitor

    cfg = Path(__file__).resolve().parents[1] / "config"
    mon = load_monitor(cfg / "dfim_monitor_speed_kf.yaml")
    assert isinstance(mon.observer, ChannelMixObserver) and list(mon.observer.source) == [1, 0, 0]
    kf = mon.observer.observers[1]
    assert kf.model.n_disturbances == 1 and kf.model.disturbance_names == ("load_torque",)
    assert kf.leak_compensation is not None and kf.leak_compensation["channels"] == ["speed"]
    run = md.simulate({"seed": 907, "duration": 9.0,
                       "faults": {"i_rd": {"type": "step", "amplitude": 3.0, "start": 4.0, "end": 7.0}}})
    mon.reset(run["u"][0], run["y"][0])
    b = mon.run_batch(run["t"], run["u"], run["y"])
    later = run["t"] >= 1.0
    assert b.detected[later & (run["t"] > 4.0), 1].any() and not b.detected[later, 0].any()
    # the same monitor without the compensation flags speed on this record
    mon.observer.observers[1] = BiasKalmanObserver(kf.model, kf.bias_intensity, None, kf.disturbance_intensity,
                                                   kf.disturbance_time_constant)
    mon.reset(run["u"][0], run["y"][0])
    assert mon.run_batch(run["t"], run["u"], run["y"]).detected[later, 0].any()
    mon.observer.observers[1] = kf
    for faults, seed in ((None, 905), ({"speed": {"type": "step", "amplitude": 1.0, "start": 5.0}}, 906)):
        run = md.simulate({"seed": seed, "duration": 10.0, "faults": faults})
        mon.reset(run["u"][0], run["y"][0])
        b = mon.run_batch(run["t"], run["u"], run["y"])
        later = run["t"] >= 1.0
        if faults is None:
            assert not b.detected[later].any()
            mon.reset(run["u"][0], run["y"][0])
            steps = [mon.step(run["t"][k], run["u"][k], run["y"][k]) for k in range(1500)]
            np.testing.assert_array_equal(np.stack([s.fault_signal for s in steps]), b.fault_signal[:1500])
            np.testing.assert_array_equal(np.stack([s.detected for s in steps]), b.detected[:1500])
        else:
            assert not b.detected[later & (run["t"] < 5.0)].any()
            assert b.detected[(run["t"] >= 5.0) & (run["t"] < 5.5), 0].any()
            assert not b.detected[:, 1:].any()
