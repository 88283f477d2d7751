"""Generic descriptor machinery (docs/method.md §5.3, §5.7) on a system with a truly singular E.

The textbook example is the series RLC circuit in descriptor form (the standard first
example of descriptor-system texts, e.g. Dai 1989, *Singular Control Systems*, §1.1):
x = [i, v_C, v_L, v_R], source voltage u, actuator fault f on the source::

    L di/dt = v_L,   C dv_C/dt = i,   0 = v_R − R i,   0 = v_L + v_C + v_R − (u + f)

E = diag(L, C, 0, 0) has rank 2.  Measured y = [v_L, v_R + v_C] (inductor voltage, voltage
across the R–C branch: two node voltages) gives rank [E; C] = 4 and keeps a constant source
fault visible (with y = [v_R, v_L] alone the capacitor would hide it at DC: condition (20)).
"""
import numpy as np
import pytest

from fdi_monitor import observers
from fdi_monitor.observers.descriptor import (DescriptorGains, DescriptorObserver, DescriptorRankError,
                                              augment_pmid, check_rank_conditions, derivative_gain,
                                              literal_pd_check)
from fdi_monitor.synthesis import SynthesisError
from fdi_monitor.synthesis.descriptor_lmi import (certify_descriptor_gains, descriptor_lmi_matrices,
                                                  design_descriptor_observer)
from fdi_monitor.ts_model import SingleRule, TSDescriptorModel, TSModelError

R, L, Cap = 1.0, 0.5, 0.2
TS = 1e-3


def rlc_model(C=None, F=None):
    E = np.diag([L, Cap, 0.0, 0.0])
    A = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [-R, 0, 0, 1], [0, 1, 1, 1]], dtype=float)
    B = np.array([[0], [0], [0], [-1.0]])
    C = np.array([[0, 0, 1.0, 0], [0, 1.0, 0, 1.0]]) if C is None else C
    return TSDescriptorModel(E=E, A=[A], B=B, C=C, D=np.zeros((4, 0)), F=B.copy() if F is None else F,
                             memberships=SingleRule())


def simulate_rlc(T=8.0, f_amp=0.5, t_f=2.0, h=2.5e-4):
    """Index-1 DAE: eliminate the algebraic variables, RK4 on (i, v_C), sample every TS."""
    def u_of(t):
        return np.sin(2.0 * t) + 0.3

    def f_of(t):
        return f_amp if t >= t_f else 0.0

    def alg(x1, t):
        v_R = R * x1[0]
        v_L = u_of(t) + f_of(t) - x1[1] - v_R
        return v_L, v_R

    def rhs(x1, t):
        v_L, _ = alg(x1, t)
        return np.array([v_L / L, x1[0] / Cap])

    sub = int(round(TS / h))
    K = int(round(T / TS))
    x1 = np.array([0.2, -0.1])
    U, Y, Fv, X = [], [], [], []
    for k in range(K):
        t = k * TS
        v_L, v_R = alg(x1, t)
        U.append([u_of(t)])
        Y.append([v_L, v_R + x1[1]])
        Fv.append([f_of(t)])
        X.append([x1[0], x1[1], v_L, v_R])
        for s in range(sub):
            ts = t + s * h
            k1 = rhs(x1, ts)
            k2 = rhs(x1 + 0.5 * h * k1, ts + 0.5 * h)
            k3 = rhs(x1 + 0.5 * h * k2, ts + 0.5 * h)
            k4 = rhs(x1 + h * k3, ts + h)
            x1 = x1 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.arange(K) * TS, np.array(U), np.array(Y), np.array(Fv), np.array(X)


@pytest.fixture(scope="module")
def rlc_design():
    model = rlc_model()
    gains, cert = design_descriptor_observer(model, "pmid", 1, rho_d=1.0, radius=20.0)
    return model, gains, cert


def test_model_is_truly_descriptor_and_svd_gain_makes_S_nonsingular():
    model = rlc_model()
    assert model.is_descriptor
    aug = augment_pmid(model, 1)
    assert np.linalg.matrix_rank(aug.E) == 3 < aug.n_bar == 5
    L_d, S, info = derivative_gain(aug.E, aug.C, rho_d=2.0, n_plant=model.n)
    assert info["method"].startswith("svd")
    assert abs(np.linalg.det(S)) > 1e-6
    # the construction (23): Ψ Uᵀ S V = [I 0; ρ (C2ᵀC2)⁻¹C2ᵀC1, ρ I]
    U, s, Vt = np.linalg.svd(aug.E)
    m = 3
    Psi = np.diag(np.concatenate([1 / s[:m], np.ones(2)]))
    T = Psi @ U.T @ S @ Vt.T
    np.testing.assert_allclose(T[:m, :m], np.eye(m), atol=1e-12)
    np.testing.assert_allclose(T[:m, m:], 0, atol=1e-12)
    np.testing.assert_allclose(T[m:, m:], 2.0 * np.eye(2), atol=1e-12)


def test_rlc_pmid_observer_converges_to_state_and_fault(rlc_design):
    model, gains, cert = rlc_design
    assert cert.feasible and max(cert.vertex_max_eig) < 0
    t, U, Y, Fv, X = simulate_rlc()
    obs = DescriptorObserver(model, gains, TS)
    b = obs.run_batch(U, Y)
    late = t >= 6.0
    # constant fault from 2 s: the integral action removes it (slowest pole ≈ −1 rad/s)
    assert np.max(np.abs(b.f_hat[late, 0] - Fv[late, 0])) < 2e-3
    # states: the zero-order hold of u (|u̇| ≤ 2 V/s, T_s = 1 ms) leaves an O(T_s |u̇|) lag
    assert np.max(np.abs(b.x_hat[late, :4] - X[late])) < 5e-3
    # and the estimate really moved: ≈ 0 just before the fault (after the x̂(0) = 0 transient)
    assert abs(b.f_hat[(t >= 1.5) & (t < 2.0), 0]).max() < 0.05
    assert np.max(np.abs(b.residual[late])) < 1e-2


def test_rank_condition_errors():
    # y = [v_C, v_R]: v_L invisible to [E; C] → (19a), S singular for every L_d
    bad_c = rlc_model(C=np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]]))
    with pytest.raises(DescriptorRankError, match=r"\(19\).*rank \[E; C\] = 3 < n = 4"):
        check_rank_conditions(bad_c)
    with pytest.raises(DescriptorRankError, match="not impulse observable"):
        design_descriptor_observer(bad_c, "pmid", 1)
    # y = [v_R, v_L]: the capacitor hides a constant source fault (invariant zero at s = 0)
    with pytest.raises(DescriptorRankError, match=r"\(20\)"):
        check_rank_conditions(rlc_model(C=np.array([[0, 0, 0, 1.0], [0, 0, 1.0, 0]])))
    # three faults from two outputs → (20)
    F3 = np.column_stack([[0, 0, 0, -1.0], [1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    with pytest.raises(DescriptorRankError, match=r"\(20\).*rank \[A_i F; C 0\]"):
        check_rank_conditions(rlc_model(F=F3))
    # an unobservable mode at s = −2 → (19b) names s
    unobs = TSDescriptorModel(E=np.eye(2), A=[np.diag([-1.0, -2.0])], B=np.eye(2)[:, :1],
                              C=np.array([[1.0, 0.0]]), D=[], F=np.array([[1.0], [0.0]]))
    with pytest.raises(DescriptorRankError, match=r"rule 0: rank \[sE − A_i; C\] = 1 < n = 2 at s = -2"):
        check_rank_conditions(unobs)


def test_literal_pd_check_fails_with_explanation():
    from satellite_fdi.model import build_ts_model

    with pytest.raises(DescriptorRankError) as ei:
        literal_pd_check(build_ts_model(), trials=20)
    msg = str(ei.value)
    assert "rank [Ē; C̄] = 3 < n̄ = 6" in msg and "singular for every L_d" in msg
    assert ei.value.details["min_sigma_S"] < 1e-12
    with pytest.raises(DescriptorRankError):
        design_descriptor_observer(build_ts_model(), "pd_literal")


def test_certificate_is_checked_independently(rlc_design):
    model, gains, cert = rlc_design
    aug = augment_pmid(model, 1)
    hinf, disk = descriptor_lmi_matrices(aug, gains.S, gains.L_p, gains.P, gains.gamma, 20.0)
    assert max(np.linalg.eigvalsh(H)[-1] for H in hinf) < 0
    # closed-loop poles in the disk and stable
    Acl = np.linalg.solve(gains.S, aug.A[0] - gains.L_p[0] @ aug.C)
    lam = np.linalg.eigvals(Acl)
    assert np.all(lam.real < 0) and np.all(np.abs(lam) <= 20.0 * (1 + 1e-6))
    # bounded-real check by frequency sweep: ‖(sI − Acl)⁻¹ S⁻¹ M̄‖∞ ≤ γ (z = e)
    Bw = np.linalg.solve(gains.S, aug.M)
    peak = max(np.linalg.svd(np.linalg.solve(1j * w * np.eye(aug.n_bar) - Acl, Bw), compute_uv=False)[0]
               for w in np.concatenate([[0.0], np.logspace(-3, 3, 400)]))
    assert peak <= gains.gamma * (1 + 1e-6)
    # the check can fail: without output injection the LMI does not hold
    zero = DescriptorGains("pmid", 1, gains.rho_d, gains.S, gains.L_d, [0 * gains.L_p[0]], gains.P, gains.gamma)
    assert not certify_descriptor_gains(aug, zero, 20.0).feasible


def test_infeasible_request_raises():
    model = rlc_model()
    with pytest.raises(SynthesisError, match="infeasible|status"):
        design_descriptor_observer(model, "pmid", 1, radius=20.0, objective="trace", gamma=1e-3)


def test_step_equals_batch_and_state_roundtrip(rlc_design):
    model, gains, _ = rlc_design
    t, U, Y, _, _ = simulate_rlc(T=1.0)
    ref = DescriptorObserver(model, gains, TS).run_batch(U, Y)
    obs = DescriptorObserver(model, gains, TS)
    steps = [obs.step(U[k], Y[k]) for k in range(300)]
    state = obs.get_state()
    rest = obs.run_batch(U[300:], Y[300:])
    for name in ("x_hat", "y_hat", "f_hat", "residual", "fault_signal"):
        got = np.concatenate([np.stack([getattr(s, name) for s in steps]), getattr(rest, name)])
        np.testing.assert_array_equal(got, getattr(ref, name))
    other = DescriptorObserver(model, gains, TS)
    other.set_state(state)
    np.testing.assert_array_equal(other.run_batch(U[300:], Y[300:]).f_hat, rest.f_hat)


def test_files_and_registry(tmp_path, rlc_design):
    model, gains, _ = rlc_design
    model.save(tmp_path / "m.yaml")
    gains.save(tmp_path / "g.yaml")
    back = TSDescriptorModel.load(tmp_path / "m.yaml")
    np.testing.assert_array_equal(back.E, model.E)
    obs = observers.create({"kind": "descriptor", "model": "m.yaml", "gains": "g.yaml",
                            "sample_time": TS}, tmp_path)
    assert isinstance(obs, DescriptorObserver) and obs.kind == "descriptor"
    _, U, Y, _, _ = simulate_rlc(T=0.2)
    np.testing.assert_array_equal(obs.run_batch(U, Y).f_hat,
                                  DescriptorObserver(model, gains, TS).run_batch(U, Y).f_hat)
    with pytest.raises(ValueError, match="sample_time"):
        observers.create({"kind": "descriptor", "model": "m.yaml", "gains": "g.yaml"}, tmp_path)


def test_model_dimension_errors():
    with pytest.raises(TSModelError, match=r"`A\[0\]`: shape \(3, 3\), expected \(4, 4\)"):
        TSDescriptorModel(E=np.eye(4), A=[np.eye(3)], B=np.zeros((4, 1)), C=np.eye(4), D=[], F=np.zeros((4, 1)))
    with pytest.raises(TSModelError, match="memberships define 8 rules"):
        from fdi_monitor.ts_model import BoxMemberships
        TSDescriptorModel(E=np.eye(3), A=[np.eye(3)], B=np.eye(3), C=np.eye(3), D=[], F=np.eye(3),
                          memberships=BoxMemberships((-1,) * 3, (1,) * 3))
    with pytest.raises(TSModelError, match="`C`: shape"):
        TSDescriptorModel(E=np.eye(2), A=[np.eye(2)], B=np.eye(2), C=np.eye(3), D=[], F=np.eye(2))
    with pytest.raises(ValueError, match="`q`"):
        augment_pmid(rlc_model(), 0)


def test_fused_step_equals_batch_with_box_memberships():
    """The streaming step's single compiled call (weights + observer, packed constants) gives
    the batch path's numbers bit for bit on the shipped satellite observer (8 rules)."""
    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.resources import share_dir

    obs = load_monitor(share_dir() / "config" / "satellite_monitor.yaml").observer
    assert obs._step_args is not None and obs.model.n_rules == 8   # the fused path is in use
    rng = np.random.default_rng(7)
    K = 600
    U = 0.05 * rng.normal(size=(K, obs.model.n_inputs))
    # scheduling outputs sweeping across the membership box (weights vary, some saturate)
    Y = 0.02 * np.sin(np.linspace(0, 12, K))[:, None] * np.array([1.0, -2.0, 3.0]) \
        + 1e-3 * rng.normal(size=(K, obs.model.n_outputs))
    obs.reset(U[0], Y[0])
    steps = [obs.step(U[k], Y[k]) for k in range(K)]
    obs.reset(U[0], Y[0])
    ref = obs.run_batch(U, Y)
    for name in ("x_hat", "y_hat", "f_hat", "residual", "fault_signal", "validities"):
        np.testing.assert_array_equal(np.stack([getattr(s, name) for s in steps]), getattr(ref, name))
    assert np.ptp(ref.validities, axis=0).max() > 0.1   # the weights did move


def test_shipped_observers_satisfy_the_observer_protocol():
    from pathlib import Path

    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.observers import Observer, registered_kinds

    cfg = Path(__file__).resolve().parent.parent / "config"
    kinds = set()
    # every registered kind is shipped in one of the monitor files (the Kalman speed channel
    # in the opt-in file, where channel_mix combines it with the PI multiobserver)
    for name in ("satellite_monitor.yaml", "dfim_monitor.yaml", "dfim_monitor_speed_kf.yaml"):
        obs = load_monitor(cfg / name).observer
        assert isinstance(obs, Observer), name
        kinds.add(obs.kind)
        for part in getattr(obs, "observers", ()):
            assert isinstance(part, Observer), name
            kinds.add(part.kind)
    assert kinds == set(registered_kinds()) == {"descriptor", "pi_multiobserver", "kalman_bias", "channel_mix"}
    assert not isinstance(object(), Observer)
