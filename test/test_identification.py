"""Generic multi-model identification (docs/method.md §3.1, §3.5) on synthetic data, and model files."""
import numpy as np
import pytest
import yaml

from fdi_monitor.identification import (IdentificationOptions, OutputStructure, coefficients,
                                        determinant_ratios, estimate_order, free_run,
                                        identify_global, identify_multimodel, one_step_predict,
                                        one_step_prediction, realise, regressors,
                                        subtractive_clustering, weighted_least_squares,
                                        weighted_rls)
from fdi_monitor.metrics import nrmse
from fdi_monitor.multimodel import DecoupledMultiModel, ModelFileError


# ---------------------------------------------------------------------------------------------
def test_subtractive_clustering_finds_blob_centres():
    rng = np.random.default_rng(0)
    true = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0], [5.0, 5.0]])
    z = np.vstack([c + rng.normal(0, 0.6, (400, 2)) for c in true])
    rng.shuffle(z)
    cl = subtractive_clustering(z, radius=0.3)
    assert cl.n_clusters == len(true)
    # every true centre has a found centre within 0.5 (data units) and vice versa
    d = np.linalg.norm(cl.centres_raw[:, None, :] - true[None, :, :], axis=2)
    assert d.min(axis=0).max() < 0.5 and d.min(axis=1).max() < 0.5
    assert cl.potential_ratio[0] == 1.0 and np.all(cl.potential_ratio[1:] <= 1.0)
    # hard labels agree with the generating blob
    lab = cl.labels(true)
    assert len(set(lab.tolist())) == len(true)
    # a larger radius merges blobs
    assert subtractive_clustering(z, radius=0.9).n_clusters < len(true)
    with pytest.raises(ValueError, match="radius"):
        subtractive_clustering(z, radius=0.0)


def _arx_data(order, K=5000, noise=0.2, seed=0, offset=0.3):
    """ARX system of the given order, white input, additive *output* noise (σ = noise·std y)."""
    rng = np.random.default_rng(seed)
    poles = {1: [0.9], 2: [0.9, -0.5], 3: [0.9, -0.6, 0.3]}[order]
    a = -np.poly(poles)[1:]
    b = np.array([1.0, -0.8, 0.6][:order])
    u = rng.standard_normal(K)
    y = np.zeros(K)
    for k in range(order, K):
        y[k] = a @ y[k - order:k][::-1] + b @ u[k - order:k][::-1] + offset
    return u, y + noise * y.std() * rng.standard_normal(K), a, b


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("form", ["raw", "canonical"])
def test_order_test_recovers_true_order_under_noise(order, seed, form):
    u, y, _, _ = _arx_data(order, noise=0.2, seed=seed)
    est = estimate_order(u, y, m_max=4, form=form)
    assert est.method == "rdi"
    assert est.order == order
    # the determinant ratio jumps at the true order
    assert est.rdi[order] >= 10 * est.rdi[:order].max()


def test_order_test_falls_back_to_aic_for_collinear_instruments():
    rng = np.random.default_rng(3)
    u = np.repeat(rng.standard_normal(60), 100)        # held input: delayed inputs collinear
    y = np.zeros_like(u)
    for k in range(1, len(u)):
        y[k] = 0.95 * y[k - 1] + 0.1 * u[k - 1]
    y += 1e-3 * rng.standard_normal(len(u))
    est = estimate_order(u, y, m_max=3, det_floor=-1.0)
    assert est.method == "aic" and "collinear" in est.reason
    _, excitation = determinant_ratios(u, y, None, 3)
    assert excitation < -1.0


def test_rls_converges_to_known_parameters():
    rng = np.random.default_rng(1)
    K = 10000
    u = rng.standard_normal(K)
    y = np.zeros(K)
    theta_true = np.array([1.2, -0.5, 0.8, 0.3, 2.0])      # a1, a2, b1, b2, d
    for k in range(2, K):
        y[k] = theta_true @ [y[k - 1], y[k - 2], u[k - 1], u[k - 2], 1.0] + 0.05 * rng.standard_normal()
    s = OutputStructure(2)
    Phi = regressors(u, y[:, None], 0, s)[2:]
    target = y[2:]
    for lam in (1.0, 0.9999):
        theta, P = weighted_rls(Phi, target, lam=lam)
        np.testing.assert_allclose(theta, theta_true, atol=0.02)
        assert np.allclose(P, P.T)
    # membership weights: RLS with λ = 1 equals batch WLS (docs/method.md §3: to four digits)
    w = rng.uniform(0, 1, len(target))
    th_rls, _ = weighted_rls(Phi, target, w, lam=1.0, P0=1e6)
    th_wls, _ = weighted_least_squares(Phi, target, w)
    np.testing.assert_allclose(th_rls, th_wls, rtol=1e-4, atol=1e-6)
    # samples with w < w_min are skipped: zero-weight corrupted data has no effect
    bad = target.copy()
    bad[::2] += 100.0
    w2 = np.where(np.arange(len(target)) % 2 == 0, 0.0, 1.0)
    th_skip, _ = weighted_rls(Phi, bad, w2, lam=1.0)
    np.testing.assert_allclose(th_skip, theta_true, atol=0.03)
    with pytest.raises(ValueError, match="lam"):
        weighted_rls(Phi, target, lam=1.5)


def test_realisation_and_one_step_predictor_match_arx():
    rng = np.random.default_rng(2)
    K = 400
    u = rng.standard_normal((K, 1))
    y = rng.standard_normal((K, 3))
    structs = [OutputStructure(1), OutputStructure(3, (0,)), OutputStructure(2, (0, 1))]
    thetas = [rng.normal(0, 0.3, s.n_params(1)) for s in structs]
    lm = realise(structs, thetas, 1, 3)
    assert lm.A.shape == (6, 6) and lm.C.shape == (3, 6)
    for th, back in zip(thetas, coefficients(lm, structs)):
        np.testing.assert_array_equal(th, back)
    yhat = one_step_predict(lm, u, y)
    for j, (s, th) in enumerate(zip(structs, thetas)):
        direct = regressors(u, y, j, s) @ th
        np.testing.assert_allclose(yhat[3:, j], direct[3:], atol=1e-12)


def _two_regime_data(K=30000, seed=0, noise=0.01):
    """A generic nonlinear SISO-input, 2-output system whose dynamics change with the level
    of the input (two operating regimes), driven by an APRBS-like input."""
    rng = np.random.default_rng(seed)
    holds = rng.integers(100, 400, K // 100)
    u = np.repeat(rng.uniform(-1, 1, holds.size), holds)[:K]
    u = u + 0.05 * rng.standard_normal(K)
    y = np.zeros((K, 2))
    for k in range(1, K):
        s = 1.0 / (1.0 + np.exp(-8 * u[k - 1]))          # smooth switch between regimes
        a0, b0 = 0.95 * (1 - s) + 0.8 * s, 0.5 * (1 - s) + 2.0 * s
        y[k, 0] = a0 * y[k - 1, 0] + b0 * u[k - 1] + 0.1
        y[k, 1] = 0.9 * y[k - 1, 1] + 0.3 * u[k - 1] ** 2
    return u, y + noise * rng.standard_normal(y.shape)


def test_pipeline_generic_two_regime_system_and_yaml_round_trip(tmp_path):
    u, y = _two_regime_data()
    uv, yv = _two_regime_data(seed=1)
    opts = IdentificationOptions(radius=0.4, skip=10)
    res = identify_multimodel(u, y, 0.01, opts, output_names=("a", "b"), provenance={"note": "synthetic"})
    mm = res.model
    assert 2 <= mm.n_models <= 8
    assert mm.max_spectral_radius() < opts.rho_max
    assert np.allclose(mm.M, 0.2 * np.eye(2))
    g = identify_global(u, y, 0.01, [OutputStructure(1), OutputStructure(1)], opts)
    rep_mm = nrmse(yv[100:], free_run(mm, uv)[0][100:])
    rep_g = nrmse(yv[100:], free_run(g.model, uv)[0][100:])
    assert rep_mm[0] < 0.7 * rep_g[0]          # the multi-model captures the regime change
    yo, V = one_step_prediction(mm, uv, yv)
    assert np.allclose(V.sum(axis=1), 1.0)
    assert np.all(nrmse(yv[100:], yo[100:]) < 0.1)
    # exact YAML round trip, provenance included
    path = tmp_path / "mm.yaml"
    mm.save(path, header="test model")
    back = DecoupledMultiModel.load(path)
    assert back.to_dict() == mm.to_dict()
    for a, b in zip(back.models, mm.models):
        for name in "ABCDE":
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(back.validity.centres, mm.validity.centres)
    assert back.provenance["note"] == "synthetic"
    assert back.provenance["identification"]["structures"] == mm.provenance["identification"]["structures"]
    np.testing.assert_array_equal(free_run(back, uv)[0], free_run(mm, uv)[0])


def test_heterogeneous_orders_round_trip(tmp_path):
    u, y, _, _ = _arx_data(2, K=3000, noise=0.05)
    y2 = np.column_stack([y, np.roll(y, 1) * 0.5 + 0.1 * u])
    res = identify_multimodel(u, y2, 1e-3, IdentificationOptions(order_method="fixed", fixed_order=[2, 1],
                                                                  radius=1.0, skip=10))
    assert res.model.state_dims == [3] * res.model.n_models
    path = tmp_path / "h.yaml"
    res.model.save(path)
    assert DecoupledMultiModel.load(path).to_dict() == res.model.to_dict()


@pytest.mark.parametrize("edit,expected", [
    (lambda d: d["models"][1].pop("B"), r"models\[1\]\.B` is missing"),
    (lambda d: d["models"][2].__setitem__("B", [[1.0], [2.0]]), r"models\[2\]\.B`: shape \(2, 1\), expected \(3, 1\)"),
    (lambda d: d["models"][0].__setitem__("A", [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), r"models\[0\]\.A"),
    (lambda d: d["models"][0].__setitem__("C", [[1.0, 0.0, 0.0]]), r"models\[0\]\.C`: shape"),
    (lambda d: d["models"][3].__setitem__("D", [1.0, "x", 2.0]), r"models\[3\]\.D"),
    (lambda d: d.__setitem__("M", [[0.2, 0.0], [0.0, 0.2]]), r"models\[0\]\.C"),
    (lambda d: d.__setitem__("sample_time", -1), r"sample_time"),
    (lambda d: d.__setitem__("format", "other"), r"format"),
    (lambda d: d["validity"].__setitem__("centres", d["validity"]["centres"][:2]), r"validity\.centres"),
    (lambda d: d.__setitem__("output_units", ["rpm"]), r"output_units"),
])
def test_malformed_model_files_name_the_bad_entry(tmp_path, edit, expected):
    from pathlib import Path
    src = Path(__file__).resolve().parents[1] / "config" / "dfim_published_models.yaml"
    data = yaml.safe_load(src.read_text())
    data["validity"] = {"kind": "gaussian_membership", "radius": 0.5, "signals": ["u0"],
                        "centres": [[float(c)] for c in np.linspace(0, 1, 6)], "z_min": [0.0], "z_max": [1.0]}
    edit(data)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ModelFileError, match=expected):
        DecoupledMultiModel.load(bad)


def test_options_errors_name_the_option():
    with pytest.raises(ValueError, match="weighting"):
        IdentificationOptions(weighting="nope")
    with pytest.raises(ValueError, match="fixed_order"):
        IdentificationOptions(order_method="fixed")
    with pytest.raises(ValueError, match="`u` has"):
        identify_multimodel(np.zeros(5000), np.zeros((4000, 2)), 1e-3)
