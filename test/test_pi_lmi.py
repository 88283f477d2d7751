"""LMI gain synthesis for the PI multiobserver (docs/method.md §4.2, §4): certificates checked
independently from the returned gains and P, the necessary α bound, the docs/method.md §4 figures."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import yaml

from dfim_fdi.published_plant import published_gains, published_models, published_plant_study
from fdi_monitor.cli import main as cli_main
from fdi_monitor.multimodel import DecoupledMultiModel, LocalModel
from fdi_monitor.observers.pi_multiobserver import PIGains, PIMultiObserver
from fdi_monitor.synthesis.certificate import SynthesisError
from fdi_monitor.synthesis.pi_lmi import (check_gains, design_decay, design_h2, max_decay_rate,
                                          necessary_alpha_bound)

BOUND_PUBLISHED = (1 - 0.999 ** 2) / 2        # 9.995e-4


@pytest.fixture(scope="module")
def model():
    return published_models(validity=False)


@pytest.fixture(scope="module")
def h2(model):
    return design_h2(model, w_v=10.0)


def _augmented(model):
    """Independent construction of A_a and the vertex C_{a,i} (docs/method.md §4.1), not via pi_lmi."""
    p = model.n_outputs
    n = sum(lm.n for lm in model.models)
    A = scipy.linalg.block_diag(*[lm.A for lm in model.models])
    E = np.vstack([lm.E for lm in model.models])
    Aa = np.block([[A, E], [np.zeros((model.n_faults, n)), np.eye(model.n_faults)]])
    Cs, col = [], 0
    for lm in model.models:
        C = np.zeros((p, n))
        C[:, col:col + lm.n] = lm.C
        col += lm.n
        Cs.append(np.hstack([C, model.M]))
    return Aa, Cs


def _check_decay(model, gains, P, alpha):
    """max eig of [(2α−1)P, A_clᵀP; P A_cl, −P] per vertex, from the gains alone."""
    Aa, Cs = _augmented(model)
    Ka = np.vstack(list(gains.K_P) + [gains.K_I])
    out = []
    for Ci in Cs:
        Acl = Aa - Ka @ Ci
        L = np.block([[(2 * alpha - 1) * P, Acl.T @ P], [P @ Acl, -P]])
        out.append(np.linalg.eigvalsh(0.5 * (L + L.T))[-1])
    return np.array(out)


def test_necessary_bound(model):
    bound, rho, j = necessary_alpha_bound(model)
    assert bound == pytest.approx(BOUND_PUBLISHED, rel=1e-9) and rho == pytest.approx(0.999) and j == 5


@pytest.mark.parametrize("alpha", [0.4, 0.1, 0.002])
def test_infeasible_alpha_rejected_with_bound(model, alpha):
    with pytest.raises(SynthesisError) as exc:
        design_decay(model, alpha=alpha, per_channel=False)
    msg = str(exc.value)
    assert "0.0009995" in msg and "(1 − max_j ρ(A_j)²)/2" in msg and "0 < α < 0.5" in msg


def test_h2_design_matches_spec(model, h2):
    """docs/method.md §4: H2 with w_v = 10 gives K_P = 0, K_I = 0.099 I."""
    gains, cert = h2
    assert cert.feasible and cert.method == "pi_h2"
    np.testing.assert_allclose(np.diag(gains.K_I), 0.099, atol=5e-4)
    assert max(np.abs(k).max() for k in gains.K_P) < 1e-4
    assert np.count_nonzero(gains.K_I - np.diag(np.diag(gains.K_I))) == 0
    # independent check of the H2 LMIs from the returned gains, P and Z
    P, Z = np.array(cert.extra["P"]), np.array(cert.extra["Z"])
    Aa, Cs = _augmented(model)
    Ka = np.vstack(list(gains.K_P) + [gains.K_I])
    n, l = Aa.shape[0] - 3, 3
    Cz = np.hstack([np.zeros((l, n)), np.eye(l)])
    Bw = np.hstack([np.vstack([np.zeros((n, l)), np.eye(l)]), -10.0 * Ka])
    eigs = []
    for Ci in Cs:
        Acl = Aa - Ka @ Ci
        L = np.block([[P - Cz.T @ Cz, Acl.T @ P], [P @ Acl, P]])
        eigs.append(np.linalg.eigvalsh(L)[0])
        assert np.max(np.abs(np.linalg.eigvals(Acl))) < 1
    W = np.block([[Z, Bw.T @ P], [P @ Bw, P]])
    assert min(eigs) > 0 and np.linalg.eigvalsh(0.5 * (W + W.T))[0] > 0
    # the bound is an upper bound of every frozen vertex's H2 norm
    assert max(cert.extra["vertex_h2_norm"]) <= cert.gamma * (1 + 1e-6)
    # saved gains carry the certificate
    assert gains.certificate["feasible"] is True


def test_decay_design_certificate_and_spec_gains(model):
    """docs/method.md §4: feasibility at α = 5e-4 gives K_I ≈ (0.021, 0.042, 0.058)."""
    gains, cert = design_decay(model, alpha=5e-4)
    assert cert.feasible and cert.alpha == pytest.approx(5e-4)
    np.testing.assert_allclose(np.diag(gains.K_I), [0.021, 0.042, 0.058], rtol=0.2)
    eigs = _check_decay(model, gains, np.array(cert.extra["P"]), 5e-4)
    assert np.all(eigs < 0)
    np.testing.assert_allclose(eigs, cert.vertex_max_eig, rtol=1e-6, atol=1e-12)
    assert np.array(cert.extra["P"]).shape == (21, 21)
    assert np.linalg.eigvalsh(np.array(cert.extra["P"]))[0] >= 1 - 1e-6      # scale P ⪰ I


def test_bisection_reaches_the_bound_per_channel(model):
    """docs/method.md §4 per-channel maxima: 9.994e-4, 9.950e-3, 0.0178 (bounds 9.995e-4, 9.950e-3, 0.0178)."""
    alphas = max_decay_rate(model, rtol=1e-3)
    bounds = [(1 - max(lm.A[c, c] for lm in model.models) ** 2) / 2 for c in range(3)]
    for a, b in zip(alphas, bounds):
        assert 0.998 * b <= a < b


def test_full_problem_without_decoupling(model):
    """The full (non-decoupled) LMI, on three of the published local models (12 states; the
    full 21-state problem takes ~40 s in Clarabel, see docs/pi_observer.md): α = 9e-4 feasible
    as in docs/method.md §4, certificate recomputed independently, same bound as per channel."""
    sub = DecoupledMultiModel(models=[model.models[i] for i in (0, 3, 5)], M=model.M,
                              sample_time=model.sample_time, output_names=model.output_names)
    gains, cert = design_decay(sub, alpha=9e-4, per_channel=False)
    assert cert.feasible and cert.extra["per_channel"] is False
    assert np.all(_check_decay(sub, gains, np.array(cert.extra["P"]), 9e-4) < 0)
    with pytest.raises(SynthesisError, match="0.0009995"):
        design_decay(sub, alpha=1e-3, per_channel=False)


def test_published_gains_check(model):
    """docs/method.md §4: published gains satisfy (17) only with α ≈ 1e-4 (spectral-radius limit 8.9e-5);
    slowest vertex eigenvalues 0.99991, 0.99918, 0.99731."""
    cert = check_gains(model, published_gains())
    assert cert.feasible
    np.testing.assert_allclose(cert.extra["slowest_vertex_eigenvalue"], [0.99991, 0.99918, 0.99731], atol=1e-5)
    assert 8e-5 <= cert.alpha <= 8.92e-5
    assert np.all(_check_decay(model, published_gains(), np.array(cert.extra["P"]), cert.alpha) < 0)
    bad = check_gains(model, published_gains(), alpha=2e-4)
    assert not bad.feasible


def test_general_model_h2_design_and_convergence():
    """Coupled 2nd-order local models (no channel decoupling): full-system H2 design, and the
    observer with these gains estimates a step sensor fault."""
    rng = np.random.default_rng(7)
    models = []
    for _ in range(3):
        A = np.array([[0.9, 0.05], [-0.05, 0.8]]) + 0.02 * rng.standard_normal((2, 2))
        models.append(LocalModel(A=A, B=rng.standard_normal((2, 1)), C=np.eye(2) + 0.1 * rng.standard_normal((2, 2)),
                                 D=rng.standard_normal(2), E=np.zeros((2, 2))))
    m = DecoupledMultiModel(models=models, M=0.5 * np.eye(2), sample_time=0.01)
    gains, cert = design_h2(m, w_v=5.0)
    assert cert.feasible and cert.extra["per_channel"] is False
    K = 3000
    U = rng.standard_normal((K, 1))
    V = np.tile([0.2, 0.5, 0.3], (K, 1))
    f = np.zeros((K, 2))
    f[500:] = [1.0, -2.0]
    Y, _ = m.simulate(U, V, f=f)
    obs = PIMultiObserver(m, gains, validity="given")
    obs.reset(U[0], Y[0])
    b = obs.run_batch(U, Y, V)
    np.testing.assert_allclose(b.f_hat[-1], [1.0, -2.0], atol=1e-6)


def test_design_command(tmp_path, model):
    model.save(tmp_path / "m.yaml")
    out = tmp_path / "g.yaml"
    assert cli_main(["design", "pi", "--model", str(tmp_path / "m.yaml"), "--method", "h2",
                     "--out", str(out), "--certificate", str(tmp_path / "c.yaml")]) == 0
    g = PIGains.load(out)
    np.testing.assert_allclose(np.diag(g.K_I), 0.099, atol=5e-4)
    assert yaml.safe_load((tmp_path / "c.yaml").read_text())["feasible"] is True
    assert cli_main(["design", "pi", "--model", str(tmp_path / "m.yaml"), "--method", "decay",
                     "--alpha", "0.4", "--out", str(tmp_path / "x.yaml")]) == 2
    assert not (tmp_path / "x.yaml").exists()


def test_shipped_presets_load():
    from fdi_monitor.resources import config_path

    g = PIGains.load(config_path("dfim_published_gains.yaml"))
    np.testing.assert_allclose(np.diag(g.K_I), [0.134, 0.127, 0.131])
    assert g.certificate["feasible"] is True and g.certificate["alpha"] < 1e-4
    g2 = PIGains.load(config_path("dfim_gains.yaml"))
    assert g2.certificate["feasible"] is True


def test_published_plant_study_short(model, h2):
    """A shortened docs/method.md §4 study: H2 beats the published gains on sinusoids; step faults converge."""
    from dfim_fdi.published_plant import deadbeat_gains

    designs = {"published": published_gains(), "h2_wv10": h2[0], "deadbeat": deadbeat_gains(model)}
    s = published_plant_study(duration=45.0, t_eval=25.0, designs=designs, adaptive=False)
    sin = s["classic"]["sinusoid"]
    assert np.all(np.array(sin["h2_wv10"]["relative_rmse"]) < np.array(sin["published"]["relative_rmse"]))
    assert np.all(np.array(s["classic"]["step"]["h2_wv10"]["final_abs_error"]) < 1e-9)
    noisy = s["classic"]["sinusoid_noise"]
    # with noise the deadbeat design loses to H2 (docs/method.md §4: 0.177/0.072/0.070 vs 0.023/0.015/0.011)
    assert np.all(np.array(noisy["h2_wv10"]["relative_rmse"]) < np.array(noisy["deadbeat"]["relative_rmse"]))


# ------------------------------------------------------------------------------------------
# H2 design with a state-disturbance weight (w_x: model error / load entering the states)
# ------------------------------------------------------------------------------------------
def _h2_check_with_wx(model, gains, cert, w_v, w_x):
    """Recompute the extended H2 LMIs from the returned gains, P and Z with numpy only:
    B_w = [[0; I], [diag(w_x); 0], −w_v K_a] (docstring of design_h2)."""
    Aa, Cs = _augmented(model)
    P, Z = np.array(cert.extra["P"]), np.array(cert.extra["Z"])
    Ka = np.vstack(list(gains.K_P) + [gains.K_I])
    l = model.n_faults
    n = Aa.shape[0] - l
    wx = np.broadcast_to(np.asarray(w_x, float), (n,))
    Bw = np.hstack([np.vstack([np.zeros((n, l)), np.eye(l)]),
                    np.vstack([np.diag(wx), np.zeros((l, n))]), -w_v * Ka])
    Cz = np.hstack([np.zeros((l, n)), np.eye(l)])
    W = np.block([[Z, Bw.T @ P], [P @ Bw, P]])
    mins = [np.linalg.eigvalsh(0.5 * (W + W.T))[0]]
    radii = []
    for Ci in Cs:
        Acl = Aa - Ka @ Ci
        L = np.block([[P - Cz.T @ Cz, Acl.T @ P], [P @ Acl, P]])
        mins.append(np.linalg.eigvalsh(0.5 * (L + L.T))[0])
        radii.append(np.max(np.abs(np.linalg.eigvals(Acl))))
    return min(mins), max(radii), Bw, Cz


def test_h2_state_weight_zero_reproduces_the_plain_design(model, h2):
    """w_x = 0 (scalar or one zero per state) is exactly docs/method.md §4.2's design."""
    g0, c0 = h2
    for wx in (0.0, np.zeros(18)):
        g, c = design_h2(model, w_v=10.0, w_x=wx)
        np.testing.assert_array_equal(g.K_I, g0.K_I)
        for a, b in zip(g.K_P, g0.K_P):
            np.testing.assert_array_equal(a, b)
        assert c.extra["w_x"] is None and np.array(c.extra["Z"]).shape == (6, 6)


def test_h2_state_weight_gives_measurement_correction_per_channel(model):
    """w_x > 0 on the (channel-decoupled) published plant: K_P ≠ 0, certificate of the full
    21-state system recomputed here from gains, P and Z (Z assembled from the channel Z's)."""
    g, c = design_h2(model, w_v=10.0, w_x=1.0)
    assert c.feasible and c.extra["per_channel"] is True and c.extra["w_x"] == [1.0] * 18
    kp = max(np.abs(k).max() for k in g.K_P)
    assert kp > 0.05                                  # measurement-corrected states
    worst, rho, Bw, Cz = _h2_check_with_wx(model, g, c, 10.0, 1.0)
    assert worst > 0 and rho < 1
    assert np.array(c.extra["Z"]).shape == (3 + 18 + 3,) * 2
    # diagonal structure kept (bank of three multiobservers)
    assert all(np.count_nonzero(k - np.diag(np.diag(k))) == 0 for k in g.K_P)


def test_h2_state_weight_single_model_is_the_kalman_predictor():
    """One local model (a single vertex): the common-P bound is the exact H2 norm, so the
    design must equal the steady-state Kalman one-step predictor for process noise
    diag(w_x² I, I) on (x, f) and sensor noise w_v² I (scipy DARE), and beat the w_x = 0 gains
    on the H2 norm that includes the state disturbance."""
    A = np.array([[0.95, 0.03], [-0.02, 0.9]])
    lm = LocalModel(A=A, B=np.array([[0.1], [0.2]]), C=np.eye(2), D=np.zeros(2), E=np.zeros((2, 2)))
    m = DecoupledMultiModel(models=[lm], M=0.5 * np.eye(2), sample_time=0.01)
    w_v, w_x = 3.0, 0.5
    g, c = design_h2(m, w_v=w_v, w_x=w_x)
    assert c.feasible and c.extra["per_channel"] is False
    Aa, Cs = _augmented(m)
    Q = np.diag([w_x ** 2] * 2 + [1.0] * 2)
    R = w_v ** 2 * np.eye(2)
    S = scipy.linalg.solve_discrete_are(Aa.T, Cs[0].T, Q, R)
    K_kf = Aa @ S @ Cs[0].T @ np.linalg.inv(Cs[0] @ S @ Cs[0].T + R)
    Ka = np.vstack(list(g.K_P) + [g.K_I])
    np.testing.assert_allclose(Ka, K_kf, rtol=2e-3, atol=2e-4)
    assert np.abs(np.vstack(g.K_P)).max() > 0.05

    def h2(K):
        Acl = Aa - K @ Cs[0]
        Bw = np.hstack([np.vstack([np.zeros((2, 2)), np.eye(2)]), np.vstack([w_x * np.eye(2), np.zeros((2, 2))]),
                        -w_v * K])
        W = scipy.linalg.solve_discrete_lyapunov(Acl, Bw @ Bw.T)
        return np.sqrt(np.trace(W[2:, 2:]))

    g0, _ = design_h2(m, w_v=w_v)
    assert h2(Ka) < h2(np.vstack(list(g0.K_P) + [g0.K_I]))
    assert c.gamma >= h2(Ka) * (1 - 1e-6)          # the bound bounds the true norm
    assert max(c.extra["vertex_h2_norm"]) == pytest.approx(h2(Ka), rel=1e-9)
    worst, rho, _, _ = _h2_check_with_wx(m, g, c, w_v, w_x)
    assert worst > 0 and rho < 1


def test_h2_state_weight_coupled_model_full_problem():
    """Coupled local models (no channel decoupling), per-state weights: certificate valid
    when recomputed here, K_P ≠ 0."""
    rng = np.random.default_rng(3)
    models = [LocalModel(A=np.array([[0.9, 0.05], [-0.05, 0.8]]) + 0.02 * rng.standard_normal((2, 2)),
                         B=rng.standard_normal((2, 1)), C=np.eye(2), D=np.zeros(2), E=np.zeros((2, 2)))
              for _ in range(2)]
    m = DecoupledMultiModel(models=models, M=0.5 * np.eye(2), sample_time=0.01)
    wx = [1.0, 0.5, 1.0, 0.5]
    g, c = design_h2(m, w_v=5.0, w_x=wx)
    assert c.feasible and c.extra["per_channel"] is False and c.extra["w_x"] == wx
    worst, rho, _, _ = _h2_check_with_wx(m, g, c, 5.0, wx)
    assert worst > 0 and rho < 1
    assert max(c.vertex_max_eig) < 0
    assert np.abs(np.vstack(g.K_P)).max() > 0.05


@pytest.mark.parametrize("bad", [-1.0, float("nan"), [1.0, 2.0], [[1.0]]])
def test_h2_state_weight_errors_name_the_argument(model, bad):
    with pytest.raises(SynthesisError, match="`w_x`"):
        design_h2(model, w_v=10.0, w_x=bad)
