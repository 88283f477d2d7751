"""Gain design fast enough for the own-plant workflow: the closed-form sensor-fault H2 design
(pi_lmi.design_h2_sensor_faults) against the full LMI formulation on a coupled model."""
import numpy as np
import pytest
import scipy.linalg

from fdi_monitor.multimodel import DecoupledMultiModel, LocalModel
from fdi_monitor.synthesis.certificate import SynthesisError
from fdi_monitor.synthesis.pi_lmi import design_h2, design_h2_sensor_faults, h2_norms, augmented_system


def _coupled(seed=3, E=False):
    rng = np.random.default_rng(seed)
    models = []
    for _ in range(3):
        A = np.array([[0.9, 0.05], [-0.04, 0.85]]) + 0.02 * rng.standard_normal((2, 2))
        models.append(LocalModel(A=A, B=rng.standard_normal((2, 1)), C=np.eye(2) + 0.1 * rng.standard_normal((2, 2)),
                                 D=rng.standard_normal(2), E=(0.1 * np.eye(2) if E else np.zeros((2, 2)))))
    return DecoupledMultiModel(models=models, M=np.array([[0.5, 0.1], [0.0, 0.4]]), sample_time=0.01)


def test_closed_form_equals_the_full_lmi_optimum():
    m = _coupled()
    g_fast, c_fast = design_h2(m, w_v=5.0)                    # auto: closed form
    g_full, c_full = design_h2(m, w_v=5.0, formulation="full")
    assert c_fast.status == "optimal" and c_fast.feasible and max(c_fast.vertex_max_eig) < 0
    assert c_fast.extra["formulation"].startswith("sensor faults")
    assert c_full.extra.get("formulation") is None
    # same gains (K_P = 0), same bound: the full LMI cannot beat the frozen-vertex Kalman optimum
    np.testing.assert_allclose(np.vstack(g_full.K_P), 0.0, atol=2e-3)
    np.testing.assert_allclose(g_full.K_I, g_fast.K_I, atol=2e-3)
    assert c_full.objective >= c_fast.extra["h2_lower_bound"] ** 2 * (1 - 1e-5)
    assert c_fast.objective <= c_full.objective * (1 + 2e-4)
    assert 0 < c_fast.extra["optimality_gap"] < 2e-4
    # the lower bound is the exact H2 norm of every frozen vertex with these gains
    Ka = np.vstack(list(g_fast.K_P) + [g_fast.K_I])
    assert max(h2_norms(augmented_system(m), Ka, 5.0)) == pytest.approx(c_fast.extra["h2_lower_bound"], rel=1e-9)


def test_closed_form_gain_is_the_fault_channel_kalman_predictor():
    m = _coupled(5)
    g, c = design_h2_sensor_faults(m, w_v=8.0)
    Pi = scipy.linalg.solve_discrete_are(np.eye(2), m.M.T, np.eye(2), 64.0 * np.eye(2))
    np.testing.assert_allclose(g.K_I, Pi @ m.M.T @ np.linalg.inv(m.M @ Pi @ m.M.T + 64.0 * np.eye(2)), rtol=1e-10)
    assert np.all(np.vstack(g.K_P) == 0)


def test_closed_form_refuses_what_it_does_not_cover():
    with pytest.raises(SynthesisError, match="E_i"):
        design_h2_sensor_faults(_coupled(E=True))
    with pytest.raises(SynthesisError, match="sensor_faults"):
        design_h2(_coupled(), alpha=1e-4, formulation="sensor_faults")
    # E ≠ 0: auto falls back to the LMIs
    _, c = design_h2(_coupled(E=True), w_v=5.0)
    assert c.feasible and "formulation" not in c.extra
