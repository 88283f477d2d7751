"""Satellite plant, quasi-LPV T-S model, designs and the quick seed-001 reproduction
(paper [SAT]; docs/method.md §5)."""
import json

import numpy as np
import pytest

from fdi_monitor.faults import scenario_from_spec
from fdi_monitor.observers.descriptor import DescriptorObserver, build_augmented
from fdi_monitor.synthesis.descriptor_lmi import certify_descriptor_gains, design_descriptor_observer
from fdi_monitor.ts_model import TSDescriptorModel
from satellite_fdi.faults import eq31_scenario
from satellite_fdi.model import build_ts_model, quasi_lpv_A, skew
from satellite_fdi.params import SatelliteParameters
from satellite_fdi.plant import SatellitePlant


def _f_nl(w, p):
    J = p.inertia()
    return -np.linalg.solve(J, np.cross(w, J @ w + np.asarray(p.h_w)))


def test_ts_model_exact_inside_box_and_approximate_outside(tmp_path):
    p = SatelliteParameters()
    m = build_ts_model(p)
    assert m.n_rules == 8 and not m.is_descriptor
    rng = np.random.default_rng(5)
    inside = rng.uniform(-0.2, 0.2, size=(500, 3))
    err_in = max(np.abs(m.blended_A(w) @ w - _f_nl(w, p)).max() for w in inside)
    assert err_in < 1e-15
    w_out = np.array([0.5, -0.45, 0.6])
    assert np.abs(m.blended_A(w_out) @ w_out - _f_nl(w_out, p)).max() > 1e-4
    W = m.weights(inside)
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-15)
    assert np.all(W >= 0)
    # the factorisation itself: S(ω) h_w = −S(h_w) ω
    w = inside[0]
    np.testing.assert_allclose(quasi_lpv_A(w, p.J, p.h_w) @ w, _f_nl(w, p), atol=1e-17)
    np.testing.assert_allclose(skew(w) @ np.asarray(p.h_w), -skew(p.h_w) @ w, atol=1e-18)
    # YAML round trip
    m.save(tmp_path / "m.yaml")
    back = TSDescriptorModel.load(tmp_path / "m.yaml")
    np.testing.assert_array_equal(np.asarray(back.A), np.asarray(m.A))
    np.testing.assert_array_equal(back.weights(inside), W)


def test_eq31_profile_values():
    sc = eq31_scenario()
    f = sc.evaluate([0, 29.9, 30, 40, 50, 60, 60.5, 80, 80.5, 100])
    np.testing.assert_allclose(f[:, 0], [0, 0, 0, 0, 0, 0, 0.405, 0.6, 0.8, 0.8])
    np.testing.assert_allclose(f[:, 1], [0, 0, 0, 0.3, 0.6, 0.4, 0.39, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f[4:, 2], 0.2 * np.sin(0.523 * np.array([50, 60, 60.5, 80, 80.5, 100]) - 1.57))
    assert f[3, 2] == 0.0
    # the preset is plain fault-profile data (a simulator parameters file can carry it)
    again = scenario_from_spec(sc.to_spec(), ("x", "y", "z"))
    t = np.linspace(0, 120, 1201)
    np.testing.assert_array_equal(again.evaluate(t), sc.evaluate(t))


def test_plant_step_equals_run_and_stays_in_box():
    p = SatelliteParameters(gyro_noise_std=1e-4, seed=3)
    a = SatellitePlant(p, eq31_scenario())
    full = a.run(100.0)
    assert np.abs(full.omega).max() < 0.2       # inside the T-S box: the model is exact
    b = SatellitePlant(p, eq31_scenario())
    first = [b.step() for _ in range(250)]
    rest = b.run(100.0 - 0.5)
    for name in ("u", "y", "omega", "fault", "disturbance"):
        got = np.vstack([np.stack([getattr(s, name) for s in first]), getattr(rest, name)])
        np.testing.assert_array_equal(got, getattr(full, name))
    np.testing.assert_array_equal(np.concatenate([[s.t for s in first], rest.t]), full.t)
    # ground truth beside the measurement: y − ω is the gyro noise
    assert 0.5e-4 < np.std(full.y - full.omega) < 2e-4
    np.testing.assert_allclose(full.u, -0.5 * full.y @ p.inertia().T)


def test_plant_rk4_converges_and_parameter_errors():
    coarse = SatellitePlant(SatelliteParameters(dt=0.002, sample_time=0.01), eq31_scenario()).run(70.0)
    fine = SatellitePlant(SatelliteParameters(dt=0.0005, sample_time=0.01), eq31_scenario()).run(70.0)
    assert np.abs(coarse.omega - fine.omega).max() < 1e-9
    with pytest.raises(ValueError, match="`J`"):
        SatelliteParameters(J=[[1, 2, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="`sample_time`"):
        SatelliteParameters(dt=0.002, sample_time=0.003)
    with pytest.raises(ValueError, match="unknown field"):
        SatelliteParameters.from_dict({"inertia": 1})
    with pytest.raises(ValueError, match="`faults.channels`"):
        SatellitePlant(faults=scenario_from_spec({}, ("a", "b", "c")))


@pytest.fixture(scope="module")
def designs():
    m = build_ts_model()
    return m, {name: design_descriptor_observer(m, s, q)
               for name, (s, q) in {"q1": ("pmid", 1), "q2": ("pmid", 2), "pd": ("pd", 1)}.items()}


#: γ reached by the shipped designs (config/satellite_*.yaml, each certified): a fresh solve
#: must do at least as well.  The PMID minima are not pinned to three digits by the solver: the
#: infimum is approached with growing gains and an ill-conditioned P, so Clarabel's answer
#: moves with its version and settings (docs/method.md §5.6); the PD optimum 1/√2 is sharp.
SHIPPED_GAMMA = {"q1": 1.033, "q2": 1.455, "pd": 0.707}


def test_designs_are_certified_and_reach_the_shipped_gamma(designs):
    m, d = designs
    for name, gains_cert in d.items():
        gains, cert = gains_cert
        # the certificate is rebuilt with numpy from the returned gains, not the solver's word
        assert cert.feasible and max(cert.vertex_max_eig) < 0, name
        assert max(cert.extra["disk_max_eig"]) <= cert.extra["disk_tolerance"], name
        assert 0 < cert.gamma <= SHIPPED_GAMMA[name] + 2e-3, (name, cert.gamma)
        assert cert.extra["max_abs_pole"] <= 20.0 * (1 + 1e-6)
        assert cert.extra["max_real_pole"] < 0
        # and an independent re-check of the same gains agrees
        aug = build_augmented(m, gains.structure, gains.q)
        again = certify_descriptor_gains(aug, gains, radius=20.0)
        assert again.feasible and again.vertex_max_eig == pytest.approx(cert.vertex_max_eig)
    # the corrected PD's optimum is sharp (γ = 1/√2 for z = e); it does not move with the solver
    assert d["pd"][1].gamma == pytest.approx(2 ** -0.5, abs=1e-4)


def test_satellite_observer_step_equals_batch(designs):
    m, d = designs
    rec = SatellitePlant(SatelliteParameters(gyro_noise_std=1e-4), eq31_scenario()).run(2.0)
    for name in ("q2", "pd"):
        gains = d[name][0]
        ref = DescriptorObserver(m, gains, 0.002).run_batch(rec.u, rec.y)
        obs = DescriptorObserver(m, gains, 0.002)
        steps = [obs.step(rec.u[k], rec.y[k]) for k in range(len(rec))]
        for field in ("x_hat", "f_hat", "residual", "validities"):
            np.testing.assert_array_equal(np.stack([getattr(s, field) for s in steps]), getattr(ref, field))


def test_quick_seed001_reproduction(tmp_path):
    from satellite_fdi.reproduce import main

    s = main(tmp_path, quick=True, figures=False)
    rm = s["rmse"]["cases"]["nominal"]
    for j in range(3):
        assert rm["rmse"]["pmid_q1"][j] < rm["rmse"]["pd"][j]
        assert rm["rmse"]["pmid_q2"][j] < rm["rmse"]["pd"][j]
    assert max(rm["rmse_excluding_jumps"]["pmid_q1"]) <= 0.02
    # corrected PD estimates about half of a slow fault (docs/method.md §5.9: DC transfer 0.5)
    assert 0.05 < rm["rmse"]["pd"][1] < 0.3
    # every claim except the synthesis-time one (speed is measured in bench/, never asserted)
    claims = {k: v for k, v in s["claims"].items() if not k.startswith("synthesis")}
    assert all(claims.values()), claims
    assert s["model"]["literal_pd"]["buildable"] is False
    on_disk = json.loads((tmp_path / "seed001_rmse.json").read_text())
    assert on_disk["cases"]["nominal"]["rmse"]["pd"] == pytest.approx(rm["rmse"]["pd"])
    # the written monitor file builds a working monitor
    from fdi_monitor.monitor import load_monitor

    mon = load_monitor(tmp_path / "satellite_monitor.yaml")
    rec = SatellitePlant(SatelliteParameters(gyro_noise_std=1e-4, seed=7), eq31_scenario()).run(65.0)
    mon.reset(rec.u[0], rec.y[0])
    b = mon.run_batch(rec.t, rec.u, rec.y)
    assert not b.detected[rec.t < 30.0].any()
    assert b.detected[rec.t > 62.0, 0].any() and b.detected[(rec.t > 41) & (rec.t < 60), 2].any()


def test_shipped_config_files():
    """config/satellite_*.yaml load, are consistent with a fresh model, and monitor correctly."""
    from pathlib import Path

    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.observers.descriptor import DescriptorGains

    cfg = Path(__file__).resolve().parent.parent / "config"
    shipped = TSDescriptorModel.load(cfg / "satellite_model.yaml")
    fresh = build_ts_model()
    np.testing.assert_allclose(np.asarray(shipped.A), np.asarray(fresh.A), rtol=0, atol=1e-15)
    for name, gamma in (("satellite_pmid_q1.yaml", 1.033), ("satellite_pmid_q2.yaml", 1.455),
                        ("satellite_pd.yaml", 0.707)):
        g = DescriptorGains.load(cfg / name)
        assert g.gamma == pytest.approx(gamma, abs=2e-3) and g.design["feasible"]
        # the shipped gains hold LMI (21) + disk, checked here with numpy
        aug = build_augmented(shipped, g.structure, g.q)
        assert certify_descriptor_gains(aug, g, radius=g.design["radius"]).feasible, name
    mon = load_monitor(cfg / "satellite_monitor.yaml")
    rec = SatellitePlant(SatelliteParameters(gyro_noise_std=1e-4, seed=8), eq31_scenario()).run(45.0)
    mon.reset(rec.u[0], rec.y[0])
    b = mon.run_batch(rec.t, rec.u, rec.y)
    assert not b.detected[rec.t < 30.0].any()
    assert b.detected[(rec.t > 32) & (rec.t < 45), 1].all()
