"""Residual evaluation (signals, thresholds, decisions) and isolation on synthetic residuals.

Oracles are plain formulas (scipy.signal.lfilter, a moving window, hand loops); streaming
and batch must agree exactly; calibration must hit its target false-alarm rate on fresh noise.
"""
import numpy as np
import pytest
from scipy.signal import lfilter

from fdi_monitor import metrics
from fdi_monitor.evaluation import (Absolute, ActivityThreshold, Cusum, DecisionLogic, FixedThreshold,
                                    LowPass, MovingRMS, Narendra, ResidualEvaluator, SignatureIsolator,
                                    calibrate_activity, calibrate_kmax, calibrate_quantile)

TS = 1e-3


def _signals(p=3):
    return [Absolute(p, TS), MovingRMS(p, TS, window=37), LowPass(p, TS, tau=[0.05, 0.1, 0.2]),
            Narendra(p, TS, alpha=0.5, beta=0.01, gamma=0.98), Cusum(p, TS, drift=0.3, prefilter_tau=0.01),
            LowPass(p, TS, tau=0.02, prefilter_tau=0.005)]


@pytest.mark.parametrize("idx", range(6))
def test_step_equals_batch_exactly_with_state_round_trip(idx):
    rng = np.random.default_rng(idx)
    K = 3000
    X = rng.normal(size=(K, 3)) + np.where(np.arange(K)[:, None] > 1500, [2.0, 0.0, -3.0], 0.0)
    U = np.cumsum(rng.normal(size=(K, 2)), axis=0) * 0.01
    def make():
        return ResidualEvaluator(_signals()[idx],
                                 ActivityThreshold([1.0, 1.5, 2.0], [0.5, 0.1, 0.0], TS, inputs=[1],
                                                   smooth_tau=0.005, decay_tau=0.3),
                                 DecisionLogic(3, k=4, n=7, release=0.7, latch=(idx % 2 == 0)))
    ev = make()
    b = ev.batch(X, U)
    ev2 = make()
    rows = []
    for k in range(K):
        if k == 1234:  # save, rebuild, restore: the stream must continue identically
            state = ev2.get_state()
            ev2 = make()
            ev2.set_state(state)
        rows.append(ev2.step(X[k], U[k]))
    for name in ("evaluation", "threshold", "detected", "level"):
        assert np.array_equal(np.array([getattr(r, name) for r in rows]), getattr(b, name)), name
    # and splitting one batch into two continues exactly
    ev3 = make()
    b1, b2 = ev3.batch(X[:999], U[:999]), ev3.batch(X[999:], U[999:])
    assert np.array_equal(np.vstack([b1.evaluation, b2.evaluation]), b.evaluation)
    assert b.detected[:1500].mean() < b.detected[1600:].mean()


def test_signals_match_plain_formulas():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(4000, 2)) + 0.3
    tau = 0.04
    a = np.exp(-TS / tau)
    ref_lp = np.abs(lfilter([1 - a], [1, -a], X, axis=0))
    np.testing.assert_allclose(LowPass(2, TS, tau=tau).batch(X), ref_lp, rtol=1e-12, atol=1e-14)
    w = 50
    c = np.cumsum(np.vstack([np.zeros((1, 2)), X ** 2]), axis=0)
    n = np.minimum(np.arange(1, 4001), w)[:, None]
    ref_rms = np.sqrt((c[1:] - c[np.maximum(np.arange(1, 4001) - w, 0)]) / n)
    np.testing.assert_allclose(MovingRMS(2, TS, window=w).batch(X), ref_rms, rtol=1e-9)
    re = np.zeros(2)
    ref_n = []
    for x in X:
        re = 0.97 * re + np.abs(x)
        ref_n.append(0.4 * np.abs(x) + 0.02 * re)
    np.testing.assert_allclose(Narendra(2, TS, 0.4, 0.02, 0.97).batch(X), ref_n, rtol=1e-13)
    gp = gm = np.zeros(2)
    ref_c = []
    for x in X:
        z = (x - 0.3) / 2.0
        gp, gm = np.maximum(0, gp + z - 0.25), np.maximum(0, gm - z - 0.25)
        ref_c.append(np.maximum(gp, gm))
    np.testing.assert_allclose(Cusum(2, TS, drift=0.25, bias=0.3, scale=2.0).batch(X), ref_c, rtol=1e-13)
    np.testing.assert_array_equal(Absolute(2, TS).batch(-X), np.abs(X))


def test_cusum_detects_small_shift_faster_than_its_own_noise_floor():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(20000, 1))
    X[10000:] += 0.5  # half a standard deviation
    cs = Cusum(1, TS, drift=0.25)
    S = cs.batch(X)
    h = calibrate_kmax([S[:10000]], 1.0)
    D = DecisionLogic(1).batch(S, np.broadcast_to(h, S.shape))[0][:, 0]
    assert not D[:10000].any()
    assert D[10000:10400].any()  # detected within 400 samples of a 0.5σ shift


def test_persistence_hysteresis_and_latching_semantics():
    T = np.ones((12, 1))
    s = np.array([0, 2, 0, 2, 2, 0, 0, 0, 0, 0, 0, 0], dtype=float)[:, None]
    d, lv = DecisionLogic(1, k=2, n=3).batch(s, T)
    # windows of 3: [0,2]→1, [0,2,0]→1, [2,0,2]→2 ✓, [0,2,2]→2 ✓, [2,2,0]→2 ✓, [2,0,0]→1
    assert d[:, 0].tolist() == [False, False, False, True, True, True] + [False] * 6
    assert lv[1, 0] == 1 and lv[0, 0] == 0 and lv[3, 0] == 2
    # hysteresis: on above 1, off only below 0.5
    s2 = np.array([0.9, 1.1, 0.8, 0.6, 0.4, 0.9, 1.2], dtype=float)[:, None]
    d2, _ = DecisionLogic(1, release=0.5).batch(s2, np.ones((7, 1)))
    assert d2[:, 0].tolist() == [False, True, True, True, False, False, True]
    # latching holds until reset, and reset_channel clears one channel only
    s3 = np.array([[0, 0], [2, 2], [0, 0], [0, 0]], dtype=float)
    dl = DecisionLogic(2, latch=True)
    d3, _ = dl.batch(s3, np.ones((4, 2)))
    assert d3.tolist() == [[False, False], [True, True], [True, True], [True, True]]
    dl.reset_channel(0)
    d4, _ = dl.batch(np.zeros((2, 2)), np.ones((2, 2)))
    assert d4.tolist() == [[False, True], [False, True]]
    dl.reset()
    assert not dl.batch(np.zeros((1, 2)), np.ones((1, 2)))[0].any()


def test_quantile_calibration_hits_target_false_alarm_rate_on_fresh_noise():
    rng = np.random.default_rng(3)
    for rate in (1e-2, 1e-3):
        train = np.abs(rng.standard_t(5, size=(400_000, 2)))
        test = np.abs(rng.standard_t(5, size=(400_000, 2)))
        thr = calibrate_quantile([train[:200_000], train[200_000:]], rate)
        measured = (test > thr).mean(axis=0)
        # binomial std at 4e5 samples is ≤ 16 % of the rate; allow 35 % for quantile error
        np.testing.assert_allclose(measured, rate, rtol=0.35)
    # k × max never fires on its own calibration data and scales linearly
    S = np.abs(rng.normal(size=(1000, 3)))
    t15 = calibrate_kmax(S, 1.5)
    assert np.allclose(t15, 1.5 * S.max(axis=0)) and not (S > t15).any()


def test_activity_threshold_envelope_is_tight_and_above_fault_free_statistic():
    rng = np.random.default_rng(4)
    K = 30000
    # piecewise-constant input with random steps; the "residual" spikes after each step and
    # decays with the same time constant, on top of white noise
    steps = np.repeat(rng.uniform(-1, 1, size=K // 1000), 1000)
    U = steps[:, None]
    jump = np.abs(np.diff(np.concatenate([[steps[0]], steps])))
    spike = lfilter([1.0], [1, -np.exp(-TS / 0.2)], jump * 5.0)
    X = (spike + 0.05 * rng.normal(size=K))[:, None]
    thr = ActivityThreshold([1.0], [0.0], TS, inputs=[0], smooth_tau=0.0, decay_tau=0.2)
    a = thr.activity(U)
    S = np.abs(X)
    base, gain = calibrate_activity([S], [a], factor=1.0, floor_quantile=0.5)
    assert gain[0] > 0
    envelope = base + gain * a
    assert np.all(S <= envelope + 1e-9)
    # much lower than a fixed k×max threshold in steady state
    assert base[0] < 0.2 * calibrate_kmax(S, 1.0)[0]


def _synthetic_residuals(signature, active, rng, amp=4.0):
    """r = signature @ f + noise; f_i = amp on the samples where fault i is active."""
    K = active.shape[0]
    return active.astype(float) @ (amp * np.asarray(signature, dtype=float).T) + rng.normal(size=(K, len(signature)))


def test_strong_isolation_of_simultaneous_faults_with_diagonal_signature():
    rng = np.random.default_rng(5)
    K = 6000
    active = np.zeros((K, 3), dtype=bool)
    active[1000:3000, 0] = True
    active[2000:4000, 2] = True
    active[4500:5500, :] = True
    R = _synthetic_residuals(np.eye(3), active, rng)
    ev = ResidualEvaluator(LowPass(3, TS, tau=0.02), FixedThreshold([2.0] * 3), DecisionLogic(3, k=5, n=10))
    res = ev.batch(R)
    iso = SignatureIsolator.diagonal(3, "strong").batch(res.detected)
    settled = np.ones(K, dtype=bool)
    for edge in (1000, 2000, 3000, 4000, 4500, 5500):
        settled[edge:edge + 150] = False
    acc = metrics.isolation_accuracy(iso["isolated"], active, mask=settled)
    assert acc["exact"] > 0.99 and acc["wrong"] < 0.01
    assert metrics.false_alarms(np.arange(K) * TS, res.detected, active, grace=0.15)["episodes"].sum() == 0


def test_non_diagonal_signature_strong_and_weak():
    S = [[1, 1, 0, 0],
         [1, 0, 1, 0],
         [0, 1, 1, 1]]
    strong = SignatureIsolator(S, "strong")
    weak = SignatureIsolator(S, "weak", nearest=True)
    # single fault 1 → residuals {0, 2}: both modes isolate it
    assert strong.explain([1, 0, 1])["isolated"] == [1]
    assert weak.explain([1, 0, 1])["isolated"] == [1]
    # faults 0 and 3 together → {0, 1, 2}: no single column matches; minimal covers of size 2
    # are {0,2}, {0,3}, {1,2}... every 2-subset whose union is all rows
    ex = strong.explain([1, 1, 1])
    assert ex["candidates"] and not ex["unexplained"]
    assert weak.explain([1, 1, 1])["unexplained"]
    # fault 3 alone → {2}: exact in both
    assert strong.explain([0, 0, 1])["isolated"] == [3] and weak.explain([0, 0, 1])["isolated"] == [3]
    # residual 0 alone cannot be produced by any fault set exactly
    assert strong.explain([1, 0, 0])["unexplained"]
    # weak nearest: {1, 0, 0} is at Hamming distance 1 from faults 0 ({0,1}) and 1 ({0,2}): tie
    assert weak.explain([1, 0, 0])["candidates"] == [0, 1] and weak.explain([1, 0, 0])["isolated"] == []
    # batch and step agree over every pattern
    pats = np.array([[(m >> j) & 1 for j in range(3)] for m in range(8)], dtype=bool)
    for iso in (strong, weak):
        b = iso.batch(pats)
        for k in range(8):
            assert np.flatnonzero(b["isolated"][k]).tolist() == iso.step(pats[k])


def test_weak_isolation_on_synthetic_residuals_end_to_end():
    rng = np.random.default_rng(6)
    S = np.array([[1, 1, 0], [1, 0, 1], [0, 1, 1]])
    K = 4000
    active = np.zeros((K, 3), dtype=bool)
    active[500:1500, 0] = True
    active[2000:3000, 2] = True
    R = _synthetic_residuals(S, active, rng)
    ev = ResidualEvaluator(LowPass(3, TS, tau=0.02), FixedThreshold([2.0] * 3), DecisionLogic(3, k=5, n=10))
    iso = SignatureIsolator(S, "weak").batch(ev.batch(R).detected)
    settled = ~np.isin(np.arange(K) // 10, [50, 51, 150, 151, 200, 201, 300, 301])
    acc = metrics.isolation_accuracy(iso["isolated"], active, mask=settled)
    assert acc["exact"] > 0.99


def test_constructor_errors_name_the_argument():
    with pytest.raises(ValueError, match="window"):
        MovingRMS(2, TS, window=0)
    with pytest.raises(ValueError, match="gamma"):
        Narendra(2, TS, gamma=1.0)
    with pytest.raises(ValueError, match="persistence.k"):
        DecisionLogic(2, k=3, n=2)
    with pytest.raises(ValueError, match="hysteresis"):
        DecisionLogic(2, release=1.5)
    with pytest.raises(ValueError, match="thresholds"):
        FixedThreshold([1.0, -1.0])
    with pytest.raises(ValueError, match="signature"):
        SignatureIsolator([[1, 0], [0, 0]])
    with pytest.raises(ValueError, match="sample_time"):
        LowPass(2, 0.0, tau=1.0)
    with pytest.raises(ValueError, match="evaluation.signal"):
        ResidualEvaluator.from_config({"signal": "median", "thresholds": [1, 1]}, 2, TS)
    with pytest.raises(ValueError, match="evaluation.thresholds"):
        ResidualEvaluator.from_config({"signal": "abs"}, 2, TS)


def test_detection_metrics():
    t = np.arange(0, 10, 0.1)
    d = np.zeros((t.size, 2), dtype=bool)
    active = np.zeros_like(d)
    active[(t >= 5) & (t < 8), 0] = True
    d[(t >= 5.55) & (t < 8.2), 0] = True
    d[(t >= 2) & (t < 2.3), 1] = True   # one false alarm episode on channel 1
    assert metrics.detection_delay(t, d[:, 0], 5.0, 8.0) == pytest.approx(0.6)
    assert np.isnan(metrics.detection_delay(t, d[:, 1], 5.0, 8.0))
    fa = metrics.false_alarms(t, d, active, grace=0.5)
    assert fa["episodes"].tolist() == [0, 1] and fa["samples"][1] == 3
    assert metrics.missed_detections(t, d, active).tolist() == [0, 0]
    active[(t >= 5) & (t < 6), 1] = True
    assert metrics.missed_detections(t, d, active).tolist() == [0, 1]
    f = np.sin(t)
    assert metrics.fault_estimate_nrmse(f, 1.1 * f)[0] == pytest.approx(0.1)
    assert metrics.fault_windows(active[:, 0], t) == [(5.0, pytest.approx(7.9))]
