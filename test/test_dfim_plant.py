"""Physics and interface checks of the DFIM + V/Hz drive simulator (docs/method.md §2.1, §2.2)."""
import math

import numpy as np
import pytest

from dfim_fdi.excitation import Aprbs, Prbs9, lfsr9_bits
from dfim_fdi.plant import (DfimParameters, DfimSimulator, derivatives, equilibrium,
                            simulate_block_numpy)

CONST = {"kind": "constant"}


def _const_sim(speed=100.0, load=0.0, **kw):
    return DfimSimulator(scenario="constant", speed_ref={**CONST, "value": speed},
                         load={**CONST, "value": load}, **kw)


@pytest.mark.parametrize("speed,load", [(0.0, 0.0), (120.0, 2.0), (200.0, 5.0)])
def test_steady_state_synchronous_speed(speed, load):
    p = DfimParameters()
    run = _const_sim(speed, load).run(0.5)
    omega = run.state[:, 4]
    # docs/method.md §2.2: in steady state dδ/dt = 0  ⇔  N_p Ω = ω_s − 2π f_r
    np.testing.assert_allclose(p.N_p * omega, p.omega_s - 2 * math.pi * run.u, atol=1e-9)
    np.testing.assert_allclose(run.y_true[:, 0], speed, atol=1e-8)
    assert np.ptp(run.state, axis=0).max() < 1e-9          # warm start is an exact equilibrium


def test_torque_sign_and_load_current():
    p = DfimParameters()
    r0 = _const_sim(100.0, 0.0).run(0.05)
    r2 = _const_sim(100.0, 2.0).run(0.05)
    om = 100.0 * 2 * math.pi / 60
    # motor convention: T_em balances friction + load, positive for a braking load
    assert r2.T_em[-1] == pytest.approx(p.f_t * om + 2.0, abs=1e-9)
    assert r2.T_em[-1] > r0.T_em[-1] > 0
    # docs/method.md §2.2: the torque current i_rd moves by about −0.535 A per N·m; i_rq ≈ −13.4 A
    assert (r2.y_true[-1, 1] - r0.y_true[-1, 1]) / 2.0 == pytest.approx(-0.535, abs=0.01)
    assert r0.y_true[-1, 2] == pytest.approx(-13.4, abs=0.1)
    # a load step decelerates the machine before the PI recovers the speed
    sim = DfimSimulator(scenario="constant", load={"kind": "prbs9", "amplitude": 5.0, "clock": 0.2},
                        seed=4, initial_state=equilibrium(p, 100.0, 0.0))
    run = sim.run(3.0)
    k = np.flatnonzero(np.diff(run.load_torque) > 0)[0] + 1
    assert run.y_true[k + 20, 0] < run.y_true[k, 0]


def test_power_balance_instantaneous():
    """p_in = Σ R i² + dW/dt + T_em Ω with dW/dt = Σ i·dφ/dt (lossless magnetics)."""
    p = DfimParameters()
    pa = p.as_array()
    rng = np.random.default_rng(7)
    Linv = np.linalg.inv(np.array([[p.L_s, 0, p.M_sr, 0], [0, p.L_s, 0, p.M_sr],
                                   [p.M_sr, 0, p.L_r, 0], [0, p.M_sr, 0, p.L_r]]))
    for _ in range(20):
        x = np.concatenate([rng.normal(0, 1.0, 4), rng.uniform(-30, 30, 1), rng.uniform(-3, 3, 1)])
        fr, vr, tl = rng.uniform(40, 55), rng.uniform(250, 340), rng.uniform(0, 5)
        dx = np.empty(6)
        tem = derivatives(x, fr, vr, tl, pa, dx)
        i = Linv @ x[:4]
        v = np.array([p.V_sd, p.V_sq, vr * math.cos(x[5]), vr * math.sin(x[5])])
        p_in = v @ i
        losses = p.R_s * (i[0] ** 2 + i[1] ** 2) + p.R_r * (i[2] ** 2 + i[3] ** 2)
        dW = i @ dx[:4]
        assert p_in == pytest.approx(losses + dW + tem * x[4], rel=1e-10, abs=1e-6)
    # in steady state the magnetic energy is constant: input = copper losses + mechanical power
    run = _const_sim(150.0, 3.0).run(0.01)
    i = np.concatenate([run.i_s[-1], run.y_true[-1, 1:]])
    d = run.state[-1, 5]
    v = np.array([p.V_sd, p.V_sq, run.V_r[-1] * math.cos(d), run.V_r[-1] * math.sin(d)])
    losses = p.R_s * (i[0] ** 2 + i[1] ** 2) + p.R_r * (i[2] ** 2 + i[3] ** 2)
    assert v @ i == pytest.approx(losses + run.T_em[-1] * run.state[-1, 4], rel=1e-9)


def test_no_nan_120s_prbs_and_ranges():
    run = DfimSimulator(seed=0, scenario="identification").run(120.0)
    assert len(run) == 120_000
    for name in run.ARRAYS:
        assert np.all(np.isfinite(getattr(run, name))), name
    # docs/method.md §2.2 ranges under APRBS 0–200 rpm + PRBS load: synchronism kept
    assert -80 < run.y_true[:, 0].min() and run.y_true[:, 0].max() < 300
    assert np.abs(run.y_true[:, 1:]).max() < 60
    assert 35 < run.u.min() and run.u.max() < 60
    assert set(np.unique(run.load_torque)) == {0.0, 2.0}


def test_same_seed_identical_and_step_equals_run():
    faults = {"speed": {"type": "step", "amplitude": 5.0, "start": 0.3},
              "i_rq": {"type": "sinusoid", "amplitude": 1.0, "frequency_hz": 2.0, "start": 0.1}}
    a = DfimSimulator(seed=11, faults=faults).run(1.5)
    b = DfimSimulator(seed=11, faults=faults).run(1.5)
    for name in a.ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = DfimSimulator(seed=12, faults=faults).run(1.5)
    assert not np.array_equal(a.y, c.y)
    # streaming interface: same numbers as the batch run, and across block sizes
    sim = DfimSimulator(seed=11, faults=faults, block_size=700)
    samples = [sim.step() for _ in range(len(a))]
    np.testing.assert_array_equal(np.array([s.y for s in samples]), a.y)
    np.testing.assert_array_equal(np.array([s.u for s in samples]), a.u)
    np.testing.assert_array_equal(np.array([s.y_true for s in samples]), a.y_true)
    np.testing.assert_array_equal(np.array([s.t for s in samples]), a.t)
    sim.reset()
    assert sim.step().y.tolist() == a.y[0].tolist()
    # advance() continues the stream: run(1.0) + advance(500) == run(1.5)
    sim = DfimSimulator(seed=11, faults=faults)
    head, tail = sim.run(1.0), sim.advance(500)
    np.testing.assert_array_equal(np.vstack([head.y, tail.y]), a.y)
    np.testing.assert_array_equal(np.concatenate([head.t, tail.t]), a.t)


def test_sensor_faults_enter_measurement_and_controller():
    faults = {"speed": {"type": "step", "amplitude": 10.0, "start": 0.5}}
    clean = DfimSimulator(seed=5).run(1.5)
    faulty = DfimSimulator(seed=5, faults=faults).run(1.5)
    np.testing.assert_allclose(faulty.y - faulty.y_true - faulty.noise, faulty.faults, atol=1e-9)
    assert np.all(faulty.faults[faulty.t >= 0.5, 0] == 10.0)
    assert np.all(faulty.faults[faulty.t < 0.5] == 0.0)
    before = clean.t < 0.5
    np.testing.assert_array_equal(clean.y_true[before], faulty.y_true[before])
    # the controller sees the faulty speed: the true speed settles ~10 rpm low (docs/method.md §4.9)
    late = faulty.t > 1.3
    shift = np.mean(faulty.y_true[late, 0] - faulty.omega_ref[late])
    assert shift == pytest.approx(-10.0, abs=2.0)


def test_without_active_damping_synchronism_is_lost():
    """docs/method.md §2.2: the literal drive (K_ad = 0) hunts and loses synchronism under a load
    step; with K_ad = −0.2 Hz/A the same run stays synchronous."""
    load = {"kind": "prbs9", "amplitude": 2.0, "clock": 0.2}
    kw = dict(scenario="constant", speed_ref={**CONST, "value": 100.0}, load=load, seed=1)
    lost = DfimSimulator(active_damping=False, **kw).run(4.0)
    kept = DfimSimulator(**kw).run(4.0)
    assert np.abs(lost.y_true[:, 0] - 100.0).max() > 500.0     # runs away asynchronously
    assert np.abs(lost.y_true[:, 1:]).max() > 100.0            # with large rotor currents
    assert np.abs(kept.y_true[:, 0] - 100.0).max() < 10.0
    assert np.abs(kept.y_true[:, 1:]).max() < 20.0


def test_compiled_kernel_matches_numpy_reference():
    p = DfimParameters()
    x, integ = equilibrium(p, 80.0, 0.0)
    K = 40
    wref, tl = np.full(K, 110.0), np.full(K, 1.5)
    offset = np.random.default_rng(0).normal(0, 0.1, (K, 3))
    y_np, u_np, _, _ = simulate_block_numpy(x, integ, p, wref, tl, offset)
    from dfim_fdi.plant import _simulate_block
    xs, ctrl = x.copy(), np.array([integ])
    y_true, y_meas, u = np.empty((K, 3)), np.empty((K, 3)), np.empty(K)
    _simulate_block(xs, ctrl, p.as_array(), wref, tl, offset, y_true, y_meas, u, np.empty((K, 5)),
                    np.empty((K, 6)))
    np.testing.assert_allclose(y_true, y_np, atol=1e-9)
    np.testing.assert_allclose(u, u_np, atol=1e-11)


def test_excitation_signals():
    a = Aprbs(0, 200, 0.1, 0.5, seed=3)
    full = a.next_block(5000)
    a.reset()
    parts = np.concatenate([a.next_block(n) for n in (1, 7, 992, 4000)])
    np.testing.assert_array_equal(full, parts)
    levels, counts = np.unique(full, return_counts=True)
    assert full.min() >= 0 and full.max() <= 200
    runs = np.diff(np.flatnonzero(np.diff(full) != 0))
    assert runs.min() >= 100 and runs.max() <= 500
    bits, _ = lfsr9_bits(1, 1022)
    assert np.array_equal(bits[:511], bits[511:]) and bits[:511].sum() == 256   # maximal length
    prbs = Prbs9(0.0, 2.0, 0.2, seed=1).next_block(2000)
    assert set(np.unique(prbs)) <= {0.0, 2.0}
    assert np.all(np.diff(np.flatnonzero(np.diff(prbs) != 0)) % 200 == 0)


def test_argument_errors_name_the_argument():
    with pytest.raises(ValueError, match="M_sr"):
        DfimParameters(M_sr=0.06)
    with pytest.raises(ValueError, match="step"):
        DfimParameters(step=3e-4)
    with pytest.raises(ValueError, match="scenario"):
        DfimSimulator(scenario="nope")
    with pytest.raises(ValueError, match="seed"):
        DfimSimulator(seed=-1)
    with pytest.raises(ValueError, match="unknown channel"):
        DfimSimulator(faults={"torque": {"type": "zero"}})
    with pytest.raises(ValueError, match="pull-out"):
        equilibrium(DfimParameters(), 100.0, 1e4)
