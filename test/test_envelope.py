"""OperatingEnvelope (ranges, cluster support, novelty), ValidityGate (hold, hysteresis), the
monitor's validity rule (ERROR → WARN outside, raw detection kept; step == batch), the
envelope written by the identification pipeline and shipped in the DFIM model."""
import numpy as np
import pytest
import yaml

from fdi_monitor.envelope import EnvelopeError, OperatingEnvelope, ValidityGate, ValidityGuard
from fdi_monitor.evaluation import DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator, SignatureIsolator
from fdi_monitor.monitor import FaultMonitor, MonitorFileError, load_monitor
from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel
from fdi_monitor.resources import config_path

from fdi_monitor.observers import pi_multiobserver as pi

TS = 1e-3


def _blobs(K=4000, seed=0):
    """Two elongated clusters in (u, y): y follows u with a regime-dependent offset."""
    rng = np.random.default_rng(seed)
    u = np.concatenate([rng.uniform(0.0, 1.0, K // 2), rng.uniform(2.0, 3.0, K // 2)])
    y = np.column_stack([2.0 * u + np.where(u > 1.5, 1.0, 0.0) + 0.05 * rng.standard_normal(K)])
    return u[:, None], y


def _envelope(margin=0.1):
    u, y = _blobs()
    lo, hi = np.array([u.min(), y.min()]), np.array([u.max(), y.max()])
    centres = (np.array([[0.5, 1.0], [2.5, 6.0]]) - lo) / (hi - lo)
    return OperatingEnvelope.from_data(u, y, centres, 0.3, ("u", "y"), margin=margin)


def test_identification_data_are_inside_and_far_points_are_outside_with_their_variable():
    env = _envelope()
    u, y = _blobs(seed=1)                      # another realisation of the same class
    a = env.assess_batch(u, y)
    assert a.inside.mean() > 0.995
    # beyond the range of u: outside, named by the range test
    out = env.assess([5.0], [10.0])
    assert not out.inside and out.variable == "u" and out.score > 1
    # inside both ranges but between the clusters, off the data: only the novelty sees it
    gap = env.assess([1.5], [0.0])
    assert not gap.inside and gap.variable.endswith("(novelty)")
    assert gap.support < env.assess([0.5], [1.0]).support
    # at a cluster's mean: deep inside, support near 1
    core = env.assess([0.5], [1.0])
    assert core.inside and core.variable is None and core.support > 0.5


def test_margin_widens_the_ranges():
    tight, wide = _envelope(margin=0.0), _envelope(margin=0.5)
    u_edge = [3.2]                             # 0.2 beyond the data's max of u (span 3)
    assert not tight.assess(u_edge, [7.4]).inside
    assert wide.assess(u_edge, [7.4]).variable is None or wide.assess(u_edge, [7.4]).variable != "u"
    assert wide.assess([3.0 + 0.49 * 3], [7.0]).score < tight.assess([3.0 + 0.49 * 3], [7.0]).score


def test_step_equals_batch_and_non_finite_is_outside():
    env = _envelope()
    rng = np.random.default_rng(3)
    U = rng.uniform(-1, 4, (300, 1))
    Y = rng.uniform(-2, 9, (300, 1))
    Y[7] = np.nan
    U[9] = np.inf
    b = env.assess_batch(U, Y)
    for k in range(300):
        a = env.assess(U[k], Y[k])
        assert (a.inside, a.score, a.variable, a.support) == (b[k].inside, b[k].score, b[k].variable,
                                                              b[k].support)
    assert b[7].score == np.inf and b[7].variable == "y" and not b[7].inside
    assert b[9].variable == "u"


def test_plain_data_round_trip_and_errors_name_the_entry():
    env = _envelope()
    back = OperatingEnvelope.from_dict(yaml.safe_load(yaml.safe_dump(env.to_dict())))
    U, Y = _blobs(seed=2)
    assert np.array_equal(back.assess_batch(U, Y).score, env.assess_batch(U, Y).score)
    d = env.to_dict()
    with pytest.raises(EnvelopeError, match="envelope.kind"):
        OperatingEnvelope.from_dict({**d, "kind": "other"})
    with pytest.raises(EnvelopeError, match="envelope.centres"):
        OperatingEnvelope.from_dict({k: v for k, v in d.items() if k != "centres"})
    bad = dict(d, clusters=dict(d["clusters"], covariances=(-np.array(d["clusters"]["covariances"])).tolist()))
    with pytest.raises(EnvelopeError, match="positive definite"):
        OperatingEnvelope.from_dict(bad)
    with pytest.raises(EnvelopeError, match="envelope.high"):
        OperatingEnvelope.from_dict({**d, "high": d["low"]})
    with pytest.raises(EnvelopeError, match="margin"):
        env.with_margin(-1)


def test_gate_enters_at_once_and_releases_after_the_hold():
    gate = ValidityGate(TS, hold_s=0.005, release=0.9)
    score = np.array([0.5, 1.5, 0.95, 0.8, 0.8, 0.8, 0.8, 1.2, 0.8, 0.8, 0.8, 0.8, 0.8, 0.5])
    var = np.where(score > 1, 3, -1)
    valid, code = gate.batch(score, var)
    # 0.95 is inside but above the release level: the hold does not start
    assert valid.tolist() == [True, False, False, False, False, False, False, False, False, False, False,
                              False, True, True]
    assert code[1:12].tolist() == [3] * 11 and code[12] == -1
    gate.reset()
    steps = [gate.step(s, v) for s, v in zip(score, var)]
    assert [s[0] for s in steps] == valid.tolist() and [s[1] for s in steps] == code.tolist()
    with pytest.raises(ValueError, match="hold_s"):
        ValidityGate(TS, hold_s=-1)
    with pytest.raises(ValueError, match="release"):
        ValidityGate(TS, release=1.5)


# -- in the monitor ------------------------------------------------------------------------
def _model():
    m1 = LocalModel(np.diag([0.95, 0.9]), [[0.5], [0.2]], np.eye(2), [0.1, 0.0], [])
    m2 = LocalModel(np.diag([0.96, 0.92]), [[0.4], [0.25]], np.eye(2), [0.3, -0.1], [])
    val = GaussianValidity(centres=np.array([[0.25], [0.75]]), radius=0.6, z_min=np.array([0.0]),
                           z_max=np.array([4.0]), signals=("u0",))
    return DecoupledMultiModel([m1, m2], M=0.2 * np.eye(2), sample_time=TS, validity=val,
                               output_names=("a", "b"), input_names=("u",))


def _record(seed, K=8000, high=3.5):
    rng = np.random.default_rng(seed)
    mm = _model()
    u = np.repeat(rng.uniform(0.5, high, size=K // 500), 500)[:, None]
    y, _ = mm.simulate(u, mm.validity.validities(u, np.zeros((K, 2))))
    return np.arange(K) * TS, u, y + 0.02 * rng.normal(size=y.shape)


def _model_envelope(margin=0.1):
    _, u, y = _record(0, K=40000)
    mm = _model()
    return OperatingEnvelope.from_data(u, y, mm.validity.centres, mm.validity.radius, ("u",), ("u0",),
                                       margin=margin, low=mm.validity.z_min, high=mm.validity.z_max)


def _monitor(guard):
    obs = pi.PIMultiObserver(_model(), pi.PIGains.diagonal([[0.0, 0.0], [0.0, 0.0]], [0.1, 0.1]),
                             validity="membership")
    ev = ResidualEvaluator(LowPass(2, TS, tau=0.01), FixedThreshold([0.3, 0.3]), DecisionLogic(2, k=3, n=5),
                           channels=("a", "b"))
    return FaultMonitor(obs, ev, SignatureIsolator.diagonal(2), validity=guard)


def _excursion_record():
    """Inside at first, then the input jumps beyond the identified range (u = 7 against
    0.5–3.5) with a sensor-fault-like step on y_a while outside, then back inside."""
    t, u, y = _record(5, K=6000)
    u[2000:3500] = 7.0
    y[2500:3000, 0] += 2.0
    return t, u, y


def test_monitor_lowers_error_to_warn_outside_and_step_equals_batch():
    env = _model_envelope()
    t, u, y = _excursion_record()
    plain = _monitor(None)
    plain.reset(u[0], y[0])
    ref = plain.run_batch(t, u, y)
    mon = _monitor(ValidityGuard(env, ValidityGate(TS, hold_s=0.2), None, 2))
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    outside = (t >= 2.0) & (t < 3.5)
    assert not b.valid[outside].any() and b.valid[t < 2.0].all()
    assert (b.validity_variable[outside] == "u").all()
    assert not b.valid[(t >= 3.5) & (t < 3.69)].any() and b.valid[t >= 3.71].all()   # hold 0.2 s
    # the raw detection is kept; no ERROR while not valid, WARN instead
    assert np.array_equal(b.detected, ref.detected) and ref.detected[outside].any()
    assert not (b.level[~b.valid] == 2).any() and (b.level[~b.valid] == 1).any()
    assert np.array_equal(b.level[b.valid], ref.level[b.valid])
    mon.reset(u[0], y[0])
    for k in range(len(t)):
        s = mon.step(t[k], u[k], y[k])
        assert (s.valid, s.validity_score, s.validity_variable) == (bool(b.valid[k]), float(b.validity_score[k]),
                                                                    b.validity_variable[k])
        assert np.array_equal(s.level, b.level[k]) and np.array_equal(s.detected, b.detected[k])
        assert s.isolated == b[k].isolated


def _guard_levels(guard, valid, S, T, D, L, by_step=False, swap_at=None):
    """The guard's levels for a record of statistics, thresholds, detections and levels
    (batch, or sample by sample; ``swap_at``: hand the state to a fresh guard there)."""
    from types import SimpleNamespace

    K, p = L.shape
    info = {"valid": valid, "score": np.where(valid, 0.5, 2.0), "variable": np.where(valid, None, "u"),
            "detail": np.full(K, "", dtype=object), "faulty": np.zeros((K, p), dtype=bool)}
    if not by_step:
        mb = SimpleNamespace(level=L.copy(), evaluation=S, threshold=T, detected=D, fault_signal=S)
        return guard.batch_output(mb, info, None).level
    out = np.empty_like(L)
    for k in range(K):
        if k == swap_at:
            state = guard.get_state()
            guard = ValidityGuard(_envelope(), ValidityGate(TS), None, p)
            guard.set_state(state)
        ms = SimpleNamespace(level=L[k].copy(), evaluation=S[k], threshold=T[k], detected=D[k], fault_signal=S[k])
        out[k] = guard.step_output(ms, (bool(valid[k]), 0.0, None, "", ()), None).level
    return out


def test_a_detection_held_across_an_excursion_is_one_error_episode():
    """A latched detection that started while not valid is WARN once valid again until its
    statistic exceeds the threshold: the latch's hold alone raises no ERROR."""
    K = 1000
    valid = np.ones(K, dtype=bool)
    valid[300:400] = False
    T = np.ones((K, 2))
    S = np.full((K, 2), 0.5)
    D = np.zeros((K, 2), dtype=bool)
    S[100:200, 0] = 1.5                    # channel 0: exceeds, then held by the latch
    D[100:800, 0] = True
    S[350:360, 1] = 1.5                    # channel 1: starts outside, exceeds again at 600
    S[600:610, 1] = 1.5
    D[350:900, 1] = True
    L = np.where(D, 2, np.where(S > 0.8 * T, 1, 0)).astype(np.int8)
    guard = ValidityGuard(_envelope(), ValidityGate(TS), None, 2)
    lv = _guard_levels(guard, valid, S, T, D, L)
    rises = lambda x: int(np.sum(x[1:] & ~x[:-1]) + x[0])
    # channel 0 was ERROR inside validity: carried through the excursion, one episode
    assert rises(lv[:, 0] == 2) == 1 and (lv[100:800, 0] == 2).all()
    assert (lv[350:600, 1] == 1).all() and (lv[600:900, 1] == 2).all()
    assert not (lv[~valid, 1] == 2).any() and (lv[900:] == 0).all()
    # the plain rule (no envelope) changes nothing; step == batch across a state hand-over
    plain = ValidityGuard(None, None, None, 2)
    assert np.array_equal(_guard_levels(plain, np.ones(K, dtype=bool), S, T, D, L), L)
    guard.reset()
    assert np.array_equal(_guard_levels(guard, valid, S, T, D, L, by_step=True, swap_at=350), lv)
    # the end of a detection clears the hold: a new one inside validity is ERROR at once
    D2 = D.copy()
    D2[850:870, 0] = True
    L2 = np.where(D2, 2, L).astype(np.int8)
    guard.reset()
    assert (_guard_levels(guard, valid, S, T, D2, L2)[850:870, 0] == 2).all()


def test_a_fault_present_through_an_excursion_keeps_its_error():
    """A detection that was ERROR inside validity keeps ERROR through an excursion while the
    latch holds it, even where its statistic dips below τ (a reference step at the excursion's
    start): one ERROR episode, not ERROR, WARN, ERROR.  One that starts during the excursion is
    WARN until its statistic exceeds τ once valid again."""
    K = 1000
    valid = np.ones(K, dtype=bool)
    valid[300:400] = False
    T = np.ones((K, 3))
    S = np.full((K, 3), 1.7)
    D = np.zeros((K, 3), dtype=bool)
    S[:100] = 0.5
    S[300:330, 0] = 0.2                    # channel 0: a fault present before, through and after
    D[100:850, 0] = True
    S[100:320, 1] = 0.5                    # channel 1: starts during the excursion
    D[320:750, 1] = True
    S[100:, 2] = 0.5                       # channel 2: starts outside, never exceeds after
    S[350:360, 2] = 1.7
    D[350:650, 2] = True
    S[850:] = 0.5
    L = np.where(D, 2, np.where(S > 0.8 * T, 1, 0)).astype(np.int8)
    guard = ValidityGuard(_envelope(), ValidityGate(TS), None, 3)
    lv = _guard_levels(guard, valid, S, T, D, L)
    assert guard.get_state()["held"] == [0, 0, 0]          # every detection has ended
    rises = lambda x: int(np.sum(x[1:] & ~x[:-1]) + x[0])
    assert rises(lv[:, 0] == 2) == 1 and (lv[100:850, 0] == 2).all()
    assert (lv[320:400, 1] == 1).all() and (lv[400:750, 1] == 2).all()
    assert (lv[350:650, 2] == 1).all()
    # the rule is what keeps channel 0 at one episode: lowered, it would be ERROR, WARN, ERROR
    assert rises(np.where(valid, L[:, 0], np.minimum(L[:, 0], 1)) == 2) == 2
    # step == batch, across a state hand-over inside the excursion (channel 0 carried then)
    guard.reset()
    assert np.array_equal(_guard_levels(guard, valid, S, T, D, L, by_step=True, swap_at=350), lv)


def test_monitor_file_validity_section(tmp_path):
    mm = _model()
    mm.envelope = _model_envelope().to_dict()
    mm.save(tmp_path / "model.yaml")
    pi.PIGains.diagonal([[0.0, 0.0], [0.0, 0.0]], [0.1, 0.1]).save(tmp_path / "gains.yaml")
    cfg = {"format": "fdi_monitor/monitor", "format_version": 1, "channels": ["a", "b"],
           "observer": {"kind": "pi_multiobserver", "model": "model.yaml", "gains": "gains.yaml",
                        "validity": "membership"},
           "evaluation": {"signal": "lowpass", "tau": 0.01, "thresholds": [0.3, 0.3],
                          "persistence": {"k": 3, "n": 5}},
           "validity": {"envelope": "from_model", "margin": 0.2, "hold_s": 0.2}}
    path = tmp_path / "monitor.yaml"
    path.write_text(yaml.safe_dump(cfg))
    mon = load_monitor(path)
    assert mon.validity.envelope.margin == 0.2 and mon.validity.gate.hold_s == 0.2
    assert mon.validity.plausibility is not None          # default: on, from the envelope's data
    t, u, y = _excursion_record()
    u[1000, 0] = 1e200          # and one absurd value (the envelope, so the plausibility, knows u only)
    mon.reset(u[0], y[0])
    b = mon.run_batch(t, u, y)
    assert not b.valid[(t >= 2.0) & (t < 3.5)].any()
    assert not b.plausible[1000] and b.plausible[:1000].all() and np.isfinite(b.x_hat).all()
    # both rules together: step == batch, field for field
    mon.reset(u[0], y[0])
    for k in range(0, len(t)):
        s = mon.step(t[k], u[k], y[k])
        bk = b[k]
        for name in ("valid", "validity_score", "validity_variable", "plausible", "implausible_detail",
                     "implausible_channels", "isolated"):
            assert getattr(s, name) == getattr(bk, name), (k, name)
        assert np.array_equal(s.level, bk.level) and np.array_equal(s.evaluation, bk.evaluation)
    for bad, match in (({"envelope": "from_model", "hold": 1}, "unknown key"),
                       ({"envelope": "missing.yaml"}, "cannot read"),
                       ({"hold_s": -1}, "hold_s")):
        path.write_text(yaml.safe_dump({**cfg, "validity": bad}))
        with pytest.raises(MonitorFileError, match=match):
            load_monitor(path)
    mm.envelope = None
    mm.save(tmp_path / "model.yaml")
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(MonitorFileError, match="no `envelope` section"):
        load_monitor(path)


def test_identification_pipeline_writes_the_envelope(tmp_path):
    from fdi_monitor.identification import IdentificationOptions, identify_multimodel

    rng = np.random.default_rng(0)
    K = 12000
    u = np.repeat(rng.uniform(-1, 1, K // 200), 200) + 0.05 * rng.standard_normal(K)
    y = np.zeros((K, 1))
    for k in range(1, K):
        y[k, 0] = 0.9 * y[k - 1, 0] + 0.2 * u[k - 1] + 0.01 * rng.standard_normal()
    res = identify_multimodel(u, y, 0.01, IdentificationOptions(radius=0.4, skip=10, order_method="fixed",
                                                                fixed_order=1))
    mm = res.model
    assert mm.envelope is not None
    env = OperatingEnvelope.from_dict(mm.envelope)
    assert env.names == ("u0", "y0") and env.centres.shape[0] == mm.n_models
    assert np.allclose(env.low, mm.validity.z_min) and np.allclose(env.high, mm.validity.z_max)
    assert env.assess_batch(u[10:, None], y[10:]).inside.mean() > 0.99
    mm.save(tmp_path / "m.yaml")
    assert DecoupledMultiModel.load(tmp_path / "m.yaml").envelope == mm.to_dict()["envelope"]


def test_shipped_dfim_model_has_an_envelope_of_its_identification_data():
    from dfim_fdi import validity_study as vs

    mm = DecoupledMultiModel.load(config_path("dfim_multimodel.yaml"))
    assert mm.envelope is not None, "run `python -m dfim_fdi.validity_study backfill`"
    env = OperatingEnvelope.from_dict(mm.envelope)
    assert env.names == ("f_r", "speed", "i_rd", "i_rq")
    assert np.allclose(env.centres, mm.validity.centres) and np.allclose(env.low, mm.validity.z_min)
    inside = vs.simulate_condition("nominal", 700, 5.0)
    a = env.with_margin(0.3).assess_batch(inside["u"][1000:], inside["y"][1000:])
    assert a.inside.all()
    from dfim_fdi.plant import DfimSimulator

    fast = DfimSimulator(seed=700, scenario="monitoring", speed_ref={"kind": "constant", "value": 420.0}).run(3.0)
    b = env.with_margin(0.3).assess_batch(fast.u[1000:, None], fast.y[1000:])
    assert not b.inside.any() and set(b.variable) == {"speed"}


def test_shipped_dfim_monitor_with_validity_step_equals_batch_outside_and_on_absurd_values():
    """The shipped DFIM monitor with the designed `validity` section (docs/validity.md):
    above the identified speeds it is not valid and names speed; a 1e200 sample is held;
    step and batch agree sample for sample."""
    from dfim_fdi import validity_study as vs
    from dfim_fdi.plant import DfimSimulator

    mon = vs._monitor({"envelope": "from_model", "margin": 0.3, "hold_s": 1.0})
    run = DfimSimulator(seed=700, scenario="monitoring", speed_ref={"kind": "constant", "value": 420.0}).run(1.5)
    t, U, Y = run.t, run.u[:, None], run.y.copy()
    Y[700, 2] = 1e200
    mon.reset(U[0], Y[0])
    b = mon.run_batch(t, U, Y)
    assert not b.valid[500:].any() and set(b.validity_variable[500:]) == {"speed"}
    assert b.implausible_detail[700].startswith("y[i_rq] = 1e+200 outside") and np.isfinite(b.x_hat).all()
    assert not (b.level[~b.valid] == 2).any()
    mon.reset(U[0], Y[0])
    for k in range(len(t)):
        s = mon.step(t[k], U[k], Y[k])
        assert (s.valid, s.validity_score, s.validity_variable, s.implausible_detail) == \
            (b[k].valid, b[k].validity_score, b[k].validity_variable, b[k].implausible_detail)
        assert np.array_equal(s.level, b.level[k]) and np.array_equal(s.x_hat, b.x_hat[k])


# -- an unmeasured input of known direction (the DFIM's load) -------------------------------
def _rule(**kw):
    from fdi_monitor.envelope import DisturbanceRule

    args = dict(direction=[0.0, 2.0, 1.0], sample_time=TS, tau=0.005, noise_perp=0.05, consistency=2.0,
                bound=3.0, name="load")
    args.update(kw)
    return DisturbanceRule(**args)


def _rule_record():
    """Fault signals (K, 3): a disturbance along +d (0–2 s), a fault on channel 1 alone
    (3–5 s), the disturbance's direction but negative (6–8 s), along +d beyond the bound
    (9–10 s); statistic |fs|, threshold 0.5, detected while above it."""
    t = np.arange(11000) * TS
    d = np.array([0.0, 2.0, 1.0]) / np.sqrt(5.0)
    fs = np.zeros((t.size, 3))
    fs[t < 2.0] = 1.5 * d
    fs[(t >= 3.0) & (t < 5.0), 1] = 1.0
    fs[(t >= 6.0) & (t < 8.0)] = -1.5 * d
    fs[t >= 9.0] = 4.0 * d
    S = np.abs(fs)
    T = np.full_like(S, 0.5)
    D = S > T
    L = np.where(D, 2, 0).astype(np.int8)
    return t, fs, S, T, D, L


def test_disturbance_rule_lowers_only_what_the_disturbance_explains_and_step_equals_batch():
    t, fs, S, T, D, L = _rule_record()
    rule = _rule()
    lv, sus, proj = rule.batch(fs, S, T, D, L)
    settled = lambda a, b: (t >= a + 0.05) & (t < b)       # after the 5 ms low pass has settled
    # along +d, inside the bound: WARN on the channels the disturbance reaches, the monitor not valid
    assert (lv[settled(0.0, 2.0)][:, 1:] == 1).all() and sus[settled(0.0, 2.0)].all()
    # a single-channel fault (off the direction), the negative direction, beyond the bound: ERROR
    for a, b in ((3.0, 5.0), (6.0, 8.0), (9.0, 11.0)):
        m = settled(a, b)
        assert (lv[m][D[m]] == 2).all() and not sus[m].any(), (a, b)
    # channel 0 is not reached by the disturbance: never changed
    assert np.array_equal(lv[:, 0], L[:, 0])
    # once an episode had an unexplained exceedance it stays ERROR to its end (one ERROR episode)
    fs2 = fs.copy()
    fs2[(t >= 3.0) & (t < 5.0)] = 0.0
    fs2[(t >= 3.0) & (t < 3.5), 1] = 1.0                  # unexplained first ...
    fs2[(t >= 3.5) & (t < 5.0)] = 1.5 * np.array([0.0, 2.0, 1.0]) / np.sqrt(5.0)   # ... then load-like
    S2 = np.abs(fs2)
    D2 = S2 > T
    L2 = np.where(D2, 2, 0).astype(np.int8)
    rule.reset()
    lv2, _, _ = rule.batch(fs2, S2, T, D2, L2)
    assert (lv2[(t >= 3.01) & (t < 5.0), 1] == 2).all()
    # step == batch, across a state round trip
    rule.reset()
    half = 5000
    first = [rule.step(fs[k], S[k], T[k], D[k], L[k]) for k in range(half)]
    state = rule.get_state()
    other = _rule()
    other.set_state(state)
    second = [other.step(fs[k], S[k], T[k], D[k], L[k]) for k in range(half, len(t))]
    steps = first + second
    assert np.array_equal(np.array([s[0] for s in steps]), lv)
    assert [s[1] for s in steps] == sus.tolist()
    np.testing.assert_allclose([s[2] for s in steps], proj, rtol=0, atol=1e-12)


def test_disturbance_rule_starts_an_error_only_above_the_onset_level():
    """Within a detection latched by an explained exceedance, an unexplained statistic between
    ``level`` and ``onset_level`` × threshold (the fault signal of a disturbance *below* the
    model's operating point) does not start an ERROR; above ``onset_level`` it does, and then
    samples above ``level`` keep it."""
    t = np.arange(6000) * TS
    d = np.array([0.0, 2.0, 1.0]) / np.sqrt(5.0)
    fs = np.zeros((t.size, 3))
    fs[t < 1.0] = 1.5 * d                       # explained: the latch sets the detection
    fs[(t >= 1.0) & (t < 3.0)] = -0.45 * d      # negative projection, statistic 0.9 x threshold
    fs[(t >= 3.0) & (t < 3.2)] = -0.6 * d       # above the threshold, unexplained: ERROR starts
    fs[(t >= 3.2) & (t < 6.0)] = -0.45 * d      # between level and threshold: the ERROR is kept
    S = np.abs(fs)
    T = np.full_like(S, 0.5 * d.max())
    D = np.ones_like(S, dtype=bool)
    D[:, 0] = False
    L = np.where(D, 2, 0).astype(np.int8)
    rule = _rule(level=0.8, onset_level=1.0, hold_s=0.5)
    lv, _, _ = rule.batch(fs, S, T, D, L)
    quiet = (t >= 1.1) & (t < 3.0)
    assert (lv[quiet, 1] == 1).all()
    assert (lv[(t >= 3.01) & (t < 6.0), 1] == 2).all()
    # with the onset at the release level (the earlier rule) the sub-threshold part is ERROR
    old = _rule(level=0.8, onset_level=0.8, hold_s=0.5)
    lv_old, _, _ = old.batch(fs, S, T, D, L)
    assert (lv_old[quiet & (t >= 1.2), 1] == 2).all()
    with pytest.raises(ValueError, match="onset_level"):
        _rule(level=0.8, onset_level=0.7)


def test_disturbance_rule_transient_gate_on_a_channel_the_disturbance_reaches_only_at_its_steps():
    """Channel 0 (d_0 = 0, like the DFIM's speed): a small exceedance while the disturbance's
    projection steps up and channel 0 moves the other way does not start an ERROR; the same
    exceedance without the step, of the other sign, or above the bound does; step == batch."""
    t = np.arange(8000) * TS
    d = np.array([0.0, 2.0, 1.0]) / np.sqrt(5.0)
    fs = np.zeros((t.size, 3))
    steps = (t >= 1.0) & (t < 1.02)
    fs[(t >= 1.0) & (t < 1.5)] = 1.0 * d            # a step of the projection: step = dᵀfs − a > 0
    fs[steps, 0] = -0.6                              # channel 0 moves against it: explained
    fs[(t >= 3.0) & (t < 3.02), 0] = -0.6            # the same exceedance without a step: ERROR
    fs[(t >= 5.0) & (t < 5.5)] = 1.0 * d
    fs[(t >= 5.0) & (t < 5.02), 0] = +0.6            # a step, but channel 0 of the wrong sign: ERROR
    fs[(t >= 7.0) & (t < 7.5)] = 1.0 * d
    fs[(t >= 7.0) & (t < 7.02), 0] = -1.2            # a step, channel 0 beyond the bound: ERROR
    S = np.abs(fs)
    T = np.full_like(S, 0.5)
    T[:, 1:] = 10.0                                  # the current channels stay quiet
    D = S > T
    L = np.where(D, 2, 0).astype(np.int8)
    cfg = dict(_rule(tau=0.05).to_config(), transient={"sign": [-1, 0, 0], "min_step": 0.3, "bound": 1.5, "hold_s": 0.0})
    from fdi_monitor.envelope import DisturbanceRule

    rule = DisturbanceRule.from_config(cfg, TS)
    lv, sus, _ = rule.batch(fs, S, T, D, L)
    win = lambda a: (t >= a) & (t < a + 0.02) & D[:, 0]
    assert win(1.0).any() and (lv[win(1.0), 0] == 1).all() and sus[win(1.0)].all()
    for a in (3.0, 5.0, 7.0):
        assert win(a).any() and (lv[win(a), 0] == 2).any(), a
    # without the transient section channel 0 is never changed
    plain, _, _ = _rule(tau=0.05).batch(fs, S, T, D, L)
    assert np.array_equal(plain[:, 0], L[:, 0])
    rule.reset()
    steps_out = [rule.step(fs[k], S[k], T[k], D[k], L[k]) for k in range(len(t))]
    assert np.array_equal(np.array([x[0] for x in steps_out]), lv)
    for bad, match in (({"sign": [0, -1, 0]}, "direction does not reach"), ({"bound": 0.5}, "bound"),
                       ({"min_step": -1.0}, "min_step"), ({"sign": [-2, 0, 0]}, "sign")):
        with pytest.raises(ValueError, match=match):
            DisturbanceRule.from_config(dict(cfg, transient=dict(cfg["transient"], **bad)), TS)
    assert DisturbanceRule.from_config(cfg, TS).to_config()["transient"]["sign"] == [-1.0, 0.0, 0.0]


def test_disturbance_rule_configuration_errors_name_the_key():
    from fdi_monitor.envelope import DisturbanceRule

    cfg = _rule().to_config()
    again = DisturbanceRule.from_config(cfg, TS).to_config()
    assert np.allclose(again.pop("direction"), cfg["direction"], rtol=0, atol=1e-15)
    assert again == {k: v for k, v in cfg.items() if k != "direction"}
    for bad, match in (({"direction": [0, 0, 0]}, "direction"), ({"bound": -1.0}, "bound"),
                       ({"cone": -0.1}, "cone"), ({"tau": 0.0}, "tau")):
        with pytest.raises(ValueError, match=match):
            DisturbanceRule.from_config({**cfg, **bad}, TS)
    with pytest.raises(ValueError, match="missing"):
        DisturbanceRule.from_config({k: v for k, v in cfg.items() if k != "noise_perp"}, TS)
    with pytest.raises(ValueError, match="unknown"):
        DisturbanceRule.from_config({**cfg, "gain": 1.0}, TS)
    with pytest.raises(ValueError, match="3 entries"):
        ValidityGuard(None, None, None, 2, _rule())


def _dfim_run(load, faults=None, seed=610, duration=20.0):
    from dfim_fdi import robustness as rb

    job = {"seed": seed, "duration": duration, "faults": faults or {}, "noise_std": list(rb._NOISE),
           "speed_ref": None, "load": load}
    return rb.simulate(job)


def test_shipped_dfim_monitor_reports_the_load_beyond_its_data_as_outside_validity():
    """At +50 % mean load (design seed 610) the current channels' sensor-fault ERRORs are the
    load's: without the load rule they are there; with it none, and the monitor says which
    variable; a current-sensor step of the other sign is still ERROR at once."""
    from dfim_fdi import robustness as rb

    shipped = load_monitor(config_path("dfim_monitor.yaml"))
    assert shipped.validity.disturbance is not None and shipped.validity.disturbance.name == "load (unmeasured)"
    doc = yaml.safe_load(config_path("dfim_monitor.yaml").read_text())
    doc["validity"].pop("disturbance")
    from fdi_monitor.monitor import monitor_from_config

    without = monitor_from_config(doc, config_path("dfim_monitor.yaml").parent)
    run = _dfim_run(rb._LOAD_PLUS50)
    late = run["t"] >= 1.0
    plain = rb.monitor_run(without, run)
    ruled = rb.monitor_run(shipped, run)
    assert plain["detected"][late][:, 1:].any()
    assert not ruled["detected"][late].any() and (ruled["level"][late][:, 1:] == 1).any()
    shipped.reset(run["u"][0], run["y"][0])
    b = shipped.run_batch(run["t"], run["u"], run["y"])
    assert (b.validity_variable[~b.valid] == "load (unmeasured)").any()
    faulted = _dfim_run(rb._LOAD_PLUS50, rb._step(1, 5 * rb.MDF[1], start=4.0, end=14.0))
    out = rb.monitor_run(shipped, faulted)
    first = np.flatnonzero(out["detected"][:, 1])
    assert first.size and 4.0 <= faulted["t"][first[0]] < 6.0
    assert not out["detected"][faulted["t"] >= 1.0][:, [0, 2]].any()
