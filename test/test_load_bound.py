"""The i_rd detectability bound under the unmeasured load (dfim_fdi.load_bound, docs/method.md §4.9):
the analytic formula, the physics it rests on (load sensitivities of the simulator), and the
perfect-model oracle: fast when the load is held constant, held back when it switches."""
import math

import numpy as np
import pytest

from dfim_fdi import load_bound as lb


def test_analytic_bound_formula_and_errors():
    # the fault must exceed twice the nuisance swing: A sin(2π F d) = 2 s
    d = lb.analytic_delay_bound(0.5, 5.0, 0.04)
    assert math.isclose(5.0 * math.sin(2 * math.pi * 0.04 * d), 1.0, rel_tol=1e-12)
    assert lb.analytic_delay_bound(3.0, 5.0, 0.04) == math.inf
    # a larger swing always costs time
    assert lb.analytic_delay_bound(0.6, 5.0, 0.04) > d
    for bad in ({"swing": 0.0}, {"amplitude": -1.0}, {"frequency_hz": float("nan")}):
        args = {"swing": 0.5, "amplitude": 5.0, "frequency_hz": 0.04} | bad
        with pytest.raises(ValueError, match=next(iter(bad))):
            lb.analytic_delay_bound(**args)


@pytest.fixture(scope="module")
def study():
    return lb.load_bound_study(quick=True, processes=1)


def test_load_sensitivities_match_the_physics(study):
    s = study["load_sensitivity"]
    # docs/method.md §4.9: about 0.535 A of i_rd per N·m; i_rq moves much less; speed follows f_r, not load
    assert 0.4 < abs(s["per_load"]["i_rd"]) < 0.7
    assert abs(s["per_load"]["i_rq"]) < 0.5 * abs(s["per_load"]["i_rd"])
    assert abs(s["per_load"]["speed"]) < 0.1
    assert s["i_rd_over_i_rq"] > 2.0
    an = study["analytic"]
    assert math.isclose(an["swing_A"], abs(s["per_load"]["i_rd"]) * 1.0, rel_tol=1e-12)   # 0/2 N·m: ±1 N·m


def test_oracle_is_fast_without_load_changes_and_held_back_with_them(study):
    const = {(r["lowpass_tau_s"], r["factor"]): r for r in study["oracle_constant_load_control"]}
    prbs = {(r["lowpass_tau_s"], r["factor"]): r for r in study["oracle_prbs_load"]}
    key = (0.05, 1.0)
    # with the load held at its reference the oracle's fault-free residual is only sensor noise
    assert const[key]["threshold_A"] < 0.1
    assert const[key]["delay_max_s"] is not None and const[key]["delay_max_s"] < 0.2
    # with the PRBS load the fault-free residual spans the load swing, and the threshold with it
    assert prbs[key]["threshold_A"] > 0.8 * study["analytic"]["swing_A"]
    d = prbs[key]["delay_max_s"]
    assert d is None or d > 2 * const[key]["delay_max_s"]
    # thresholds grow with the safety factor, in proportion
    assert np.isclose(prbs[(0.05, 1.2)]["threshold_A"], 1.2 * prbs[key]["threshold_A"])


def test_oracle_residual_checks_lengths():
    a = {"y": np.zeros((5, 3))}
    b = {"y_true": np.zeros((4, 3))}
    with pytest.raises(ValueError, match="differ in length"):
        lb.oracle_residual(a, b)
