"""PI multiobserver (docs/method.md §4.1, §4.6, §4.7): every fast path against the plain reference
implementation of eq. (32), state save/restore, convergence on the published plant (docs/method.md §4),
adaptive validities and their safeguards."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from dfim_fdi.published_plant import (d1_faults, d1_input, deadbeat_gains, plant_validities,
                                      published_gains, published_models, simulate_plant)
from fdi_monitor import observers
from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel
from fdi_monitor.observers import ObserverBatch, ObserverStep
from fdi_monitor.observers.pi_multiobserver import PIGains, PIMultiObserver, is_decoupled, reference_step

TOL = dict(rtol=1e-12, atol=1e-12)
FIELDS = ("x_hat", "y_hat", "f_hat", "residual", "fault_signal", "validities")
SIGMA_OK = 30 * np.array([20.0, 5.0, 10.0])     # docs/method.md §4: works
SIGMA_BAD = np.array([20.0, 5.0, 10.0])         # docs/method.md §4: V̂ → uniform, f̂ diverges
H2_KI = 0.099                                    # docs/method.md §4 H2 design (w_v = 10), checked in test_pi_lmi


def _h2_like() -> PIGains:
    return PIGains.diagonal(np.zeros((6, 3)), [H2_KI] * 3)


@pytest.fixture(scope="module")
def plant():
    """Published plant, 20 s, sinusoidal faults, blended and switching validities."""
    model = published_models(validity=True)
    t, u = d1_input(20.0)
    V = plant_validities(model, u)
    Vs = plant_validities(model, u, switching=True)
    f = d1_faults(t, "sinusoid")
    y = simulate_plant(model, u, V, f, noise_std=(0.5, 0.05, 0.1), seed=1)
    ys = simulate_plant(model, u, Vs, f)
    return dict(model=model, t=t, u=u, V=V, Vs=Vs, f=f, y=y, ys=ys)


def _assert_batches_close(a, b, n=None):
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if n is not None:
            x, y = x[:n], y[:n]
        np.testing.assert_allclose(x, y, err_msg=name, **TOL)


def _reference_loop(obs: PIMultiObserver, U, Y, V=None) -> ObserverBatch:
    """Drive the module-level reference_step directly (independent of the class plumbing)."""
    st = {"x": [np.array(obs.get_state()["x_hat"][o:o2]) for o, o2 in zip(obs._offsets[:-1], obs._offsets[1:])],
          "f": np.array(obs.get_state()["f_hat"]), "v_prev": np.array(obs.get_state()["validities"]),
          "n_held": 0, "k": 0}
    steps = []
    for k in range(len(Y)):
        s, st = reference_step(obs.model, obs.gains, st, U[k], Y[k], obs.validity, obs.adaptive,
                               None if V is None else V[k])
        steps.append(s)
    return ObserverBatch.from_steps(steps), st


CASES = [
    ("given", None),
    ("membership", None),
    ("adaptive", dict(sigma=SIGMA_OK)),
    ("adaptive", dict(sigma=SIGMA_OK, filter_tau=0.02)),
    ("adaptive", dict(sigma=SIGMA_OK, compensate_fault=False)),
    ("adaptive", dict(sigma=SIGMA_OK, form="simple")),
    ("adaptive", dict(sigma=SIGMA_OK, form="reinforced")),
    ("adaptive", dict(sigma=SIGMA_BAD)),     # the diverging case must match too
]


@pytest.mark.parametrize("backend", ["decoupled", "general"])
@pytest.mark.parametrize("validity,adaptive", CASES)
def test_fast_paths_match_reference(plant, backend, validity, adaptive):
    K = 1500
    U, Y = plant["u"][:K], plant["ys"][:K]
    V = plant["Vs"][:K] if validity == "given" else None
    obs = PIMultiObserver(plant["model"], published_gains(), validity=validity, adaptive=adaptive,
                          backend=backend)
    obs.reset(U[0], Y[0])
    ref, ref_state = _reference_loop(obs, U, Y, V)
    st0 = obs.get_state()
    batch = obs.run_batch(U, Y, V)
    _assert_batches_close(batch, ref)
    # the end state of the batch equals the reference state
    np.testing.assert_allclose(obs.get_state()["x_hat"], np.concatenate(ref_state["x"]), **TOL)
    assert obs.n_held == ref_state["n_held"]
    # streaming step loop from the same start: identical to the batch
    obs.set_state(st0)
    steps = [obs.step(U[k], Y[k], None if V is None else V[k]) for k in range(K)]
    _assert_batches_close(ObserverBatch.from_steps(steps), batch)


def _general_model(seed=3):
    """Heterogeneous coupled local models (orders 2, 3, 4), non-square M, E ≠ 0, memberships
    on [u0, y1]."""
    rng = np.random.default_rng(seed)
    p, l, m = 3, 2, 2
    models = []
    for n in (2, 3, 4):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        A = Q @ np.diag(rng.uniform(0.5, 0.95, n)) @ Q.T + 0.05 * rng.standard_normal((n, n))
        A *= 0.95 / max(0.95, np.max(np.abs(np.linalg.eigvals(A))))
        models.append(LocalModel(A=A, B=rng.standard_normal((n, m)), C=rng.standard_normal((p, n)),
                                 D=rng.standard_normal(n), E=0.1 * rng.standard_normal((n, l))))
    val = GaussianValidity(centres=np.array([[0.2, 0.3], [0.5, 0.5], [0.8, 0.6]]), radius=0.6,
                           z_min=np.array([-2.0, -5.0]), z_max=np.array([2.0, 5.0]), signals=("u0", "y1"))
    M = rng.standard_normal((p, l))
    model = DecoupledMultiModel(models=models, M=M, sample_time=0.01, validity=val)
    # K_P small, K_I = 0.1 M⁺: a stable (not optimised) observer
    gains = PIGains(K_P=[0.01 * rng.standard_normal((lm.n, p)) for lm in models],
                    K_I=0.1 * np.linalg.pinv(M))
    K = 800
    U = rng.standard_normal((K, m))
    V = val.validities(U, rng.standard_normal((K, p)))
    f = np.zeros((K, l))
    f[300:, 0] = 1.0
    Y = model.simulate(U, V, f=f)[0] + 0.01 * rng.standard_normal((K, p))
    return model, gains, U, Y, V


@pytest.mark.parametrize("validity,adaptive", [("given", None), ("membership", None),
                                               ("adaptive", dict(sigma=[3.0, 3.0, 3.0], filter_tau=0.05))])
def test_general_models_match_reference(validity, adaptive):
    model, gains, U, Y, V = _general_model()
    assert not is_decoupled(model, gains)
    obs = PIMultiObserver(model, gains, validity=validity, adaptive=adaptive, warm_start="output")
    assert obs.backend == "general"
    obs.reset(U[0], Y[0])
    st0 = obs.get_state()
    Vg = V if validity == "given" else None
    ref, _ = _reference_loop(obs, U, Y, Vg)
    batch = obs.run_batch(U, Y, Vg)
    _assert_batches_close(batch, ref)
    assert batch.fault_signal.shape == (len(Y), model.n_faults)   # M not square → f̂
    obs.set_state(st0)
    steps = [obs.step(U[k], Y[k], None if Vg is None else Vg[k]) for k in range(len(Y))]
    _assert_batches_close(ObserverBatch.from_steps(steps), batch)
    # class-level reference backend gives the same numbers as the module reference
    r = PIMultiObserver(model, gains, validity=validity, adaptive=adaptive, warm_start="output",
                        backend="reference")
    r.set_state(st0)
    _assert_batches_close(r.run_batch(U, Y, Vg), ref)


def test_state_save_restore_continues_identically(plant):
    U, Y = plant["u"][:4000], plant["ys"][:4000]
    kw = dict(validity="adaptive", adaptive=dict(sigma=SIGMA_OK, filter_tau=0.01))
    full = PIMultiObserver(plant["model"], published_gains(), **kw)
    full.reset(U[0], Y[0])
    ref = full.run_batch(U, Y)
    first = PIMultiObserver(plant["model"], published_gains(), **kw)
    first.reset(U[0], Y[0])
    first.run_batch(U[:1700], Y[:1700])
    saved = json.loads(json.dumps(first.get_state()))        # plain data survives JSON
    second = PIMultiObserver(plant["model"], published_gains(), **kw)
    second.set_state(saved)
    rest = [second.step(U[k], Y[k]) for k in range(1700, 2000)]
    tail = second.run_batch(U[2000:], Y[2000:])
    for name in FIELDS:
        got = np.concatenate([np.stack([getattr(s, name) for s in rest]), getattr(tail, name)])
        np.testing.assert_array_equal(got, getattr(ref, name)[1700:], err_msg=name)
    assert second.get_state() == full.get_state()


def test_fault_estimates_converge_on_published_plant():
    """docs/method.md §4: step faults are estimated exactly (V known), sinusoids with small error."""
    model = published_models(validity=True)
    t, u = d1_input(60.0)
    V = plant_validities(model, u)
    for kind in ("step", "sinusoid"):
        f = d1_faults(t, kind)
        y = simulate_plant(model, u, V, f)
        res = {}
        for name, g in (("h2", _h2_like()), ("published", published_gains()), ("deadbeat", deadbeat_gains(model))):
            obs = PIMultiObserver(model, g, validity="given")
            obs.reset(u[0], y[0])
            b = obs.run_batch(u, y, V)
            sel = t >= 40.0
            err = b.f_hat[sel] - f[sel]
            res[name] = np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(f[sel] ** 2, axis=0))
            # residual (docs/method.md §4.7) → M f and fault_signal = M f̂
            np.testing.assert_allclose(b.fault_signal, b.f_hat @ model.M.T, rtol=1e-14, atol=1e-12)
        if kind == "step":
            assert np.all(res["h2"] < 1e-9) and np.all(res["deadbeat"] < 1e-9)
            assert np.all(res["published"] < 1e-3)      # slow speed channel (eig 0.99991)
            np.testing.assert_allclose(b.residual[-1], model.M @ f[-1], atol=1e-8)
        else:
            # docs/method.md §4: 0.016, 0.013, 0.009 (H2); 0.40, 0.093, 0.036 (published)
            assert np.all(res["h2"] < 0.03), res
            assert np.all(res["published"] < 0.5) and np.all(res["published"] > res["h2"]), res


def test_adaptive_large_sigma_reaches_oracle_on_switching_plant(plant):
    """docs/method.md §4: with σ = 30·[20, 5, 10] adaptive (31) equals the oracle; with σ = [20, 5, 10]
    it fails (safeguard 1)."""
    model, t, u, Vs, f = plant["model"], plant["t"], plant["u"], plant["Vs"], plant["f"]
    y = plant["ys"]
    sel = t >= 10.0
    rel = {}
    for name, mode, ad in (("oracle", "given", None), ("ok", "adaptive", dict(sigma=SIGMA_OK)),
                           ("bad", "adaptive", dict(sigma=SIGMA_BAD))):
        obs = PIMultiObserver(model, _h2_like(), validity=mode, adaptive=ad)
        obs.reset(u[0], y[0])
        b = obs.run_batch(u, y, Vs if mode == "given" else None)
        err = b.f_hat[sel] - f[sel]
        rel[name] = np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(f[sel] ** 2, axis=0))
        if name == "ok":
            assert np.mean(np.abs(b.validities[sel] - Vs[sel])) < 1e-3
            np.testing.assert_allclose(b.validities.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(rel["ok"] <= rel["oracle"] * 1.05 + 1e-3), rel
    assert np.all(rel["bad"] > 1.0), rel


def test_denominator_guard_holds_previous_validities():
    """Two identical local models that both explain y exactly give 0/0 in eq. (31): the guard
    must hold the previous V̂ and count it."""
    base = published_models(validity=False)
    models = [base.models[0], base.models[0], base.models[1]]
    model = DecoupledMultiModel(models=models, M=base.M, sample_time=base.sample_time)
    t, u = d1_input(2.0)
    V = np.tile([0.5, 0.5, 0.0], (len(t), 1))
    y = simulate_plant(model, u, V, np.zeros((len(t), 3)))
    v0 = np.array([0.3, 0.3, 0.4])
    gains = PIGains.diagonal(np.zeros((3, 3)), [0.0] * 3)    # f̂ stays 0: x̂ follows the plant
    for backend in ("decoupled", "general", "reference"):
        obs = PIMultiObserver(model, gains, validity="adaptive", adaptive=dict(sigma=SIGMA_OK),
                              initial_validities=v0, backend=backend)
        obs.reset(u[0], y[0])
        b = obs.run_batch(u, y)
        # ρ_0 = ρ_1 = 0 exactly → every product contains a zero → denominator 0 → hold
        assert obs.n_held == len(t), backend
        np.testing.assert_array_equal(b.validities, np.tile(v0, (len(t), 1)))
    # a huge floor holds as well; a zero floor with a unique explaining model does not
    obs = PIMultiObserver(base, _h2_like(), validity="adaptive",
                          adaptive=dict(sigma=SIGMA_OK, denominator_floor=0.0))
    tt, uu = d1_input(1.0)
    Vs = plant_validities(published_models(), uu, switching=True)
    yy = simulate_plant(base, uu, Vs, np.zeros((len(tt), 3)))
    obs.reset(uu[0], yy[0])
    obs.run_batch(uu, yy)
    assert obs.n_held == 0


def test_validity_low_pass_smooths(plant):
    kw = dict(validity="adaptive")
    raw = PIMultiObserver(plant["model"], _h2_like(), adaptive=dict(sigma=SIGMA_OK), **kw)
    filt = PIMultiObserver(plant["model"], _h2_like(), adaptive=dict(sigma=SIGMA_OK, filter_tau=0.05), **kw)
    out = {}
    for name, obs in (("raw", raw), ("filt", filt)):
        obs.reset(plant["u"][0], plant["ys"][0])
        out[name] = obs.run_batch(plant["u"], plant["ys"]).validities
    jumps = {k: np.max(np.abs(np.diff(v, axis=0))) for k, v in out.items()}
    lam = 1 - np.exp(-1e-3 / 0.05)
    assert jumps["filt"] <= lam + 1e-12 < jumps["raw"]


def test_membership_validities_match_model(plant):
    obs = PIMultiObserver(plant["model"], published_gains())
    assert obs.validity == "membership"
    b = obs.run_batch(plant["u"][:500], plant["y"][:500])
    np.testing.assert_allclose(b.validities, plant["model"].validity.validities(plant["u"][:500], plant["y"][:500]),
                               rtol=1e-13, atol=1e-15)


def test_registry_and_config(tmp_path, plant):
    plant["model"].save(tmp_path / "model.yaml")
    published_gains().save(tmp_path / "gains.yaml")
    cfg = {"kind": "pi_multiobserver", "model": "model.yaml", "gains": "gains.yaml", "validity": "adaptive",
           "adaptive": {"sigma": SIGMA_OK.tolist(), "filter_tau": 0.0}, "warm_start": "steady_state"}
    (tmp_path / "obs.yaml").write_text(yaml.safe_dump(cfg))
    obs = observers.create(yaml.safe_load((tmp_path / "obs.yaml").read_text()), tmp_path)
    assert isinstance(obs, PIMultiObserver) and obs.backend == "decoupled"
    assert obs.output_names == ("speed", "i_rd", "i_rq") and obs.fault_names == obs.output_names
    assert obs.sample_time == 1e-3 and "pi_multiobserver" in observers.registered_kinds()
    s = obs.step(plant["u"][0], plant["ys"][0])
    assert isinstance(s, ObserverStep) and s.validities.shape == (6,)
    # inline gains
    cfg2 = dict(cfg, gains={"K_P": [np.zeros((3, 3)).tolist()] * 6, "K_I": np.eye(3).tolist()})
    assert observers.create(cfg2, tmp_path).gains.K_I[0, 0] == 1.0
    with pytest.raises(ValueError, match="unknown keys"):
        observers.create(dict(cfg, bogus=1), tmp_path)
    with pytest.raises(ValueError, match="kind"):
        observers.create({"kind": "nope"}, tmp_path)


def test_arguments_are_checked(plant):
    model = plant["model"]
    with pytest.raises(ValueError, match="K_P"):
        PIMultiObserver(model, PIGains.diagonal(np.zeros((5, 3)), [0.1] * 3))
    with pytest.raises(ValueError, match="adaptive"):
        PIMultiObserver(model, published_gains(), validity="adaptive")
    with pytest.raises(ValueError, match="sigma"):
        PIMultiObserver(model, published_gains(), validity="adaptive", adaptive=dict(sigma=[1.0, 2.0]))
    with pytest.raises(ValueError, match="validity"):
        PIMultiObserver(model, published_gains(), validity="magic")
    obs = PIMultiObserver(model, published_gains())
    with pytest.raises(ValueError, match="`y`"):
        obs.step([30.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="`U`"):
        obs.run_batch(np.zeros((5, 2)), np.zeros((5, 3)))
    given = PIMultiObserver(model, published_gains(), validity="given")
    with pytest.raises(ValueError, match="validities"):
        given.step([30.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="x_hat"):
        obs.set_state({"x_hat": [0.0], "f_hat": [0.0] * 3, "validities": [1 / 6] * 6})


def test_identified_coupled_model_general_path_matches_reference():
    """The identified DFIM multi-model (coupled 3×3 local A_i, config/dfim_multimodel.yaml)
    runs on the general kernel; membership and adaptive validities equal the oracle."""
    from fdi_monitor.resources import config_path

    model = DecoupledMultiModel.load(config_path("dfim_multimodel.yaml"))
    gains = PIGains(K_P=[np.zeros((lm.n, 3)) for lm in model.models], K_I=0.1 * np.eye(3))
    rng = np.random.default_rng(0)
    K = 1000
    # a slow random walk of f_r around 46.7 Hz (≈ 100 rpm); the plant blends uniformly
    U = np.clip(46.7 + np.cumsum(0.01 * rng.standard_normal((K, 1)), axis=0), 43.0, 50.0)
    V = np.full((K, model.n_models), 1.0 / model.n_models)
    Y = model.simulate(U, V)[0] + rng.standard_normal((K, 3)) * [0.5, 0.05, 0.1]
    for validity, ad in (("membership", None), ("adaptive", {"sigma": [30.0, 5.0, 3.0]})):
        obs = PIMultiObserver(model, gains, validity=validity, adaptive=ad)
        assert obs.backend == "general"
        obs.reset(U[0], Y[0])
        ref, _ = _reference_loop(obs, U, Y)
        _assert_batches_close(obs.run_batch(U, Y), ref)
