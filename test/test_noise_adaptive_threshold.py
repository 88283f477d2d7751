"""The noise-adaptive threshold (evaluation key ``noise_adaptive``; docs/speed_channel.md).

A robust online noise level of the fault signal (a sign-driven median tracker of ``|Δx|``)
scales the threshold by ``max(1, ρ/margin)`` and raises the level to WARN while it does;
the fused evaluator runs the same operations as the stage by itself, streaming and batch
bit for bit, and the status says "noise above calibration" with the ratio.
"""
import copy

import numpy as np
import pytest

from fdi_monitor.evaluation import ActivityThreshold, DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator
from fdi_monitor.evaluation.thresholds import NoiseAdaptation, calibrate_noise_level

TS = 1e-3


def _tracker_by_hand(x, c, eta, margin):
    """The equations of NoiseAdaptation's docstring, in plain Python (one channel)."""
    m, prev, out = c, None, []
    for v in x:
        if prev is not None:
            d = abs(v - prev)
            if d > m:
                m += eta * c
            elif d < m:
                m = max(0.0, m - eta * c)
        prev = v
        out.append(m / c)
    rho = np.array(out)
    return np.maximum(1.0, rho / margin), rho


def test_the_tracker_follows_its_equation_and_measures_the_noise_level():
    rng = np.random.default_rng(0)
    sigma = 0.3
    x = np.concatenate([rng.normal(0, sigma, 4000), rng.normal(0, 2 * sigma, 4000)])
    X = np.column_stack([x, x])
    c = calibrate_noise_level([X[:4000]])
    assert c[0] == pytest.approx(0.6745 * np.sqrt(2) * sigma, rel=0.05)   # median |Δx| of white noise
    na = NoiseAdaptation([c[0], 0.0], TS, window_s=0.25, margin=1.3)
    G, Z = na.batch(X)
    g_ref, z_ref = _tracker_by_hand(x, c[0], TS / 0.25, 1.3)
    assert np.allclose(Z[:, 0], z_ref, rtol=0, atol=1e-12) and np.allclose(G[:, 0], g_ref, rtol=0, atol=1e-12)
    assert np.all(np.isnan(Z[:, 1])) and np.all(G[:, 1] == 1.0)          # level 0: not adapted
    assert 0.85 < np.median(Z[1000:4000, 0]) < 1.15 and np.max(G[1000:4000, 0]) < 1.1
    assert 1.8 < np.median(Z[5000:, 0]) < 2.2                               # the doubled noise
    assert np.median(G[5000:, 0]) == pytest.approx(np.median(Z[5000:, 0]) / 1.3)


@pytest.mark.parametrize("adaptive", [False, True])
def test_fused_equals_stage_by_stage_and_streaming_equals_batch(adaptive):
    rng = np.random.default_rng(1)
    K = 3000
    X = rng.normal(0, 0.2, (K, 3)) * np.where(np.arange(K)[:, None] > K // 2, [2.5, 1.0, 3.0], 1.0)
    X[2000:2300, 0] += 1.5
    U = np.cumsum(rng.normal(size=(K, 1)), axis=0) * 0.01

    def make():
        thr = (ActivityThreshold([0.3, 0.3, 0.3], [0.01, 0.02, 0.0], TS, decay_tau=0.1) if adaptive
               else FixedThreshold([0.3, 0.3, 0.3]))
        return ResidualEvaluator(LowPass(3, TS, tau=0.02), thr, DecisionLogic(3, release=0.8, latch=True,
                                                                               release_after_s=0.2, warn_ratio=0.8,
                                                                               sample_time=TS),
                                 noise=NoiseAdaptation([0.22, 0.0, 0.22], TS, window_s=0.3, margin=1.2))
    fused = make()
    res = fused.batch(X, U)
    Z = fused.noise_ratio
    ref = make()
    S = ref.signal.batch(X)
    T = ref.threshold.batch(U)
    G, Zr = ref.noise.batch(X)
    T = T * G
    D, L = ref.decision.batch(S, T)
    L = np.where((L == 0) & (Zr > 1.2), 1, L).astype(L.dtype)   # the noise WARN
    assert np.array_equal(res.evaluation, S) and np.array_equal(res.threshold, T)
    assert np.array_equal(res.detected, D) and np.array_equal(res.level, L)
    assert np.array_equal(Z, Zr, equal_nan=True)
    assert (G[:, 0] > 1).any() and (G[:, 2] > 1).any() and (G[:, 1] == 1).all()
    # streaming, mixed with blocks, bit for bit
    ev = make()
    for k in range(0, K, 5):
        s, thr, d, lv, _ = ev.step_pattern(X[k], U[k])
        assert np.array_equal(thr, T[k]) and np.array_equal(lv, L[k]) and np.array_equal(s, S[k])
        assert np.array_equal(ev.noise_ratio[0], Z[k], equal_nan=True)
        ev.batch(X[k + 1:k + 5], U[k + 1:k + 5])
    # state round trip and copies continue exactly
    ev = make()
    ev.batch(X[:1500], U[:1500])
    state = ev.get_state()
    clone = copy.deepcopy(ev)
    a = ev.batch(X[1500:], U[1500:]).threshold
    ev.set_state(state)
    assert np.array_equal(ev.batch(X[1500:], U[1500:]).threshold, a)
    assert np.array_equal(clone.batch(X[1500:], U[1500:]).threshold, a)
    assert np.array_equal(a, T[1500:])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_doubled_noise_raises_the_threshold_instead_of_alarming(seed):
    rng = np.random.default_rng(seed)
    nominal = rng.normal(0, 1.0, (20000, 1))
    noisy = rng.normal(0, 2.0, (20000, 1))
    cfg = {"signal": "lowpass", "tau": 0.02, "thresholds": [1.0], "warn_ratio": 1.0}   # WARN only from the noise
    c = calibrate_noise_level([nominal])
    plain = ResidualEvaluator.from_config(cfg, 1, TS)
    adapted = ResidualEvaluator.from_config(dict(cfg, noise_adaptive={"level": c.tolist(), "window_s": 1.0,
                                                                      "margin": 1.15}), 1, TS)
    assert not plain.batch(nominal).detected.any()
    r = adapted.batch(nominal)
    assert not r.detected.any() and (r.level == 0).all() and (r.threshold == 1.0).all()   # nominal: as calibrated
    plain.reset()
    adapted.reset()
    assert plain.batch(noisy).detected[3000:].any()                       # calibrated at the nominal noise
    r = adapted.batch(noisy)
    assert not r.detected[3000:].any()
    assert (r.level[3000:] == 1).all() and np.all(r.threshold[3000:] > 1.4)
    assert 1.8 < np.median(adapted.noise_ratio[3000:]) < 2.2
    # a fault well above the raised threshold is still detected
    adapted.reset()
    step = np.where(np.arange(20000)[:, None] > 15000, 4.0, 0.0)
    assert adapted.batch(noisy + step).detected[15100:].all()


def test_the_section_is_validated_and_round_trips():
    cfg = {"signal": "abs", "thresholds": [1.0, 1.0], "noise_adaptive": {"level": [0.1, 0.0], "window_s": 0.5,
                                                                          "margin": 1.3}}
    ev = ResidualEvaluator.from_config(cfg, 2, TS)
    assert ev.to_config()["noise_adaptive"] == cfg["noise_adaptive"]
    assert ResidualEvaluator.from_config({"signal": "abs", "thresholds": [1.0, 1.0]}, 2, TS).noise is None
    for bad, match in (({"level": [0.1], "window_s": 0.5, "margin": 1.3}, "level"),
                       ({"level": [0.1, -1.0], "window_s": 0.5, "margin": 1.3}, "level"),
                       ({"level": [0.0, 0.0], "window_s": 0.5, "margin": 1.3}, "level"),
                       ({"level": [0.1, 0.0], "window_s": 0.0, "margin": 1.3}, "window_s"),
                       ({"level": [0.1, 0.0], "window_s": 0.5, "margin": 0.9}, "margin"),
                       ({"level": [0.1, 0.0], "window_s": 0.5}, "noise_adaptive"),
                       ({"level": [0.1, 0.0], "window_s": 0.5, "margin": 1.3, "windw": 1}, "noise_adaptive")):
        with pytest.raises(ValueError, match=match):
            ResidualEvaluator.from_config(dict(cfg, noise_adaptive=bad), 2, TS)
    with pytest.raises(ValueError, match="channels"):
        ResidualEvaluator(LowPass(2, TS, tau=0.02), FixedThreshold([1.0, 1.0]),
                          noise=NoiseAdaptation([0.1, 0.1, 0.1], TS, 0.5, 1.3))
    with pytest.raises(TypeError, match="noise"):
        ResidualEvaluator(LowPass(2, TS, tau=0.02), FixedThreshold([1.0, 1.0]), noise={"level": [0.1, 0.1]})
