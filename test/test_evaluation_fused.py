"""The fused evaluation kernel (``_kernels.evaluate``) against the stage-by-stage path.

``ResidualEvaluator.step``/``batch`` run one compiled loop over the packed state of its
stages; the stages' own ``batch`` methods run their separate kernels.  Both must give the
same numbers bit for bit, advance the same state (the stages' state arrays are views of the
packed arrays), and keep doing so through reset, set_state and shared stage objects.
"""
import numpy as np
import pytest

from fdi_monitor.evaluation import (Absolute, ActivityThreshold, Cusum, DecisionLogic, FixedThreshold,
                                    LowPass, MovingRMS, Narendra, ResidualEvaluator, SignatureIsolator)

TS = 1e-3


def _signal(idx, p=3):
    return [Absolute(p, TS), MovingRMS(p, TS, window=23), LowPass(p, TS, tau=[0.05, 0.1, 0.2]),
            Narendra(p, TS, alpha=0.5, beta=0.01, gamma=0.98),
            Cusum(p, TS, drift=0.3, bias=0.1, scale=2.0, prefilter_tau=0.01),
            MovingRMS(p, TS, window=5, prefilter_tau=[0.0, 0.003, 0.01])][idx]


def _threshold(adaptive):
    if adaptive:
        return ActivityThreshold([1.0, 1.5, 2.0], [0.5, 0.1, 0.0], TS, inputs=[1, 0],
                                 smooth_tau=0.005, decay_tau=[0.3, 0.1, 0.2])
    return FixedThreshold([1.0, 1.2, 0.8])


def _data(seed, K=2500):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(K, 3)) + np.where(np.arange(K)[:, None] > K // 2, [2.0, 0.0, -3.0], 0.0)
    U = np.cumsum(rng.normal(size=(K, 2)), axis=0) * 0.01
    return X, U


@pytest.mark.parametrize("adaptive", [False, True])
@pytest.mark.parametrize("idx", range(6))
def test_fused_equals_stage_by_stage_bit_for_bit(idx, adaptive):
    X, U = _data(10 + idx)

    def make():
        return ResidualEvaluator(_signal(idx), _threshold(adaptive),
                                 DecisionLogic(3, k=3, n=5, release=[0.7, 1.0, 0.5], latch=(idx % 2 == 1),
                                               warn_ratio=0.6))
    fused = make().batch(X, U)
    ref = make()                 # never uses the fused kernel
    S = ref.signal.batch(X)
    T = ref.threshold.batch(U)
    D, L = ref.decision.batch(S, T)
    for name, want in (("evaluation", S), ("threshold", T), ("detected", D), ("level", L)):
        got = getattr(fused, name)
        assert got.dtype == want.dtype and np.array_equal(got, want), name
    assert D.any() and not D.all()   # the data exercise both outcomes
    # streaming step, with the patterns the isolator indexes by
    ev = make()
    iso = SignatureIsolator.diagonal(3)
    for k in range(0, X.shape[0], 7):
        s, thr, d, lv, pat = ev.step_pattern(X[k], U[k])
        if k + 7 < X.shape[0]:
            ev.batch(X[k + 1:k + 7], U[k + 1:k + 7])   # mixing step and batch continues exactly
        assert np.array_equal(s, S[k]) and np.array_equal(thr, T[k])
        assert np.array_equal(d, D[k]) and np.array_equal(lv, L[k])
        assert pat == int(iso.patterns(D[k]))
        assert iso.explain_pattern(pat) == iso.explain(D[k])


def test_stage_state_is_the_fused_state_through_reset_and_set_state():
    X, U = _data(3, K=600)
    ev = ResidualEvaluator(MovingRMS(3, TS, window=11, prefilter_tau=0.002), _threshold(True),
                           DecisionLogic(3, k=2, n=4, latch=True))
    ev.batch(X[:300], U[:300])
    state = ev.get_state()
    # the stage objects see the state the fused kernel advanced: continuing stage by stage
    # gives the fused continuation
    a = ev.signal.batch(X[300:])
    ev.set_state(state)
    b = ev.batch(X[300:], U[300:]).evaluation
    assert np.array_equal(a, b)
    # reset (in place) returns both to the initial state
    ev.reset()
    fresh = ResidualEvaluator(MovingRMS(3, TS, window=11, prefilter_tau=0.002), _threshold(True),
                              DecisionLogic(3, k=2, n=4, latch=True))
    assert np.array_equal(ev.batch(X, U).level, fresh.batch(X, U).level)
    # a state of the wrong size is refused instead of silently changing the layout
    bad = ev.get_state()
    bad["signal"]["sumsq"] = [0.0, 0.0]
    with pytest.raises(ValueError):
        ev.set_state(bad)


def test_shared_stage_objects_keep_one_state_and_bad_inputs_are_refused():
    X, U = _data(4, K=400)
    sig, thr, dec = LowPass(3, TS, tau=0.05), _threshold(True), DecisionLogic(3)
    ev1 = ResidualEvaluator(sig, thr, dec)
    ev2 = ResidualEvaluator(sig, thr, dec)   # same stage objects: one shared state
    r1 = ev1.batch(X[:200], U[:200])
    r2 = ev2.batch(X[200:], U[200:])         # continues the state ev1 left
    ref = ResidualEvaluator(LowPass(3, TS, tau=0.05), _threshold(True), DecisionLogic(3)).batch(X, U)
    assert np.array_equal(np.vstack([r1.evaluation, r2.evaluation]), ref.evaluation)
    r3 = ev1.step(X[0], U[0])                # and back again
    assert np.isfinite(r3.evaluation).all()
    # the compiled kernel does not bounds-check: sizes are checked before the call
    with pytest.raises(ValueError, match="needs"):
        ev1.step(X[0], U[0, :1])
    with pytest.raises(ValueError, match="needs"):
        ev1.batch(X, U[:, :1])
    with pytest.raises(ValueError, match="required"):
        ev1.step(X[0])
    with pytest.raises(ValueError, match="expected"):
        ev1.step(X[0, :2], U[0])


def test_copied_and_pickled_evaluators_continue_independently():
    import copy
    import pickle

    X, U = _data(5, K=500)

    def make():
        return ResidualEvaluator(Cusum(3, TS, drift=0.2, prefilter_tau=0.004), _threshold(True),
                                 DecisionLogic(3, k=2, n=3))
    ev = make()
    ev.batch(X[:250], U[:250])
    for clone in (copy.deepcopy(ev), pickle.loads(pickle.dumps(ev))):
        want = make()
        want.batch(X[:250], U[:250])
        ref = want.batch(X[250:], U[250:])
        got = clone.batch(X[250:], U[250:])
        assert np.array_equal(got.evaluation, ref.evaluation) and np.array_equal(got.level, ref.level)
        # the clone's stages follow the clone's fused state, not the original's
        assert clone.signal.get_state() == want.signal.get_state()
        assert clone.decision.get_state() == want.decision.get_state()
    # the original was not advanced by its clones
    assert ev.signal.get_state() != want.signal.get_state()
