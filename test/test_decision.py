"""Decision logic: the self-releasing latch, episodes and duty, step == batch.

Oracles are hand-written Python loops of the documented semantics (fdi_monitor/evaluation/
decision.py), the fused evaluator must equal the stage-by-stage decision bit for bit, and a
streamed run equals a batch run, also across a state round trip.
"""
from pathlib import Path

import numpy as np
import pytest
import yaml

from fdi_monitor.evaluation import (DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator)
from fdi_monitor.monitor import load_monitor

TS = 1e-3
ROOT = Path(__file__).resolve().parents[1]


def _oracle(S, T, k, n, release, hold_n):
    """Plain-Python reference of the decision with a self-releasing latch (one channel)."""
    exceed, ring, latched, quiet, prev = False, [False] * n, False, 0, False
    episodes, ep_len, span, ep_on, bursts = 0, 0, 0, 0, 0
    out = []
    for i, (s, t) in enumerate(zip(S, T)):
        e = s > (release * t if exceed else t)
        exceed = e
        ring[i % n] = e
        c = sum(ring) >= k
        d = c
        if latched and not c:
            quiet = quiet + 1 if s <= release * t else 0
            d = quiet < hold_n
        if c or not d:
            quiet = 0
        if d and not latched:
            episodes, ep_len, span, ep_on, bursts = episodes + 1, 0, 0, 0, 0
        if d:
            ep_len += 1
            ep_on += c
            span = ep_len if c else span
            bursts += c and not prev
        prev = c
        latched = d
        out.append((d, c, episodes, ep_on / span if span else 0.0, bursts))
    return out


def _pulses(K, period, width, amp, start, stop, rng):
    x = 0.1 * rng.normal(size=K)
    k = np.arange(K)
    on = (k >= start) & (k < stop) & (((k - start) % period) < width)
    return x + amp * on


def test_self_releasing_latch_matches_plain_loop():
    rng = np.random.default_rng(7)
    K = 6000
    S = np.abs(_pulses(K, 400, 150, 2.0, 1000, 3500, rng))
    T = np.full(K, 1.0)
    dl = DecisionLogic(1, k=3, n=5, release=0.6, latch=True, release_after_s=0.3, sample_time=TS)
    assert dl.hold_n == 300
    D, L, R, N, Y = dl.batch_detail(S[:, None], T[:, None])
    ref = _oracle(S, T, 3, 5, 0.6, 300)
    assert np.array_equal(D[:, 0], [r[0] for r in ref])
    assert np.array_equal(R[:, 0], [r[1] for r in ref])
    assert np.array_equal(N[:, 0], [r[2] for r in ref])
    np.testing.assert_array_equal(Y[:, 0], [r[3] for r in ref])
    assert dl.episodes().bursts[0] == ref[-1][4]
    assert np.array_equal(L[:, 0] == 2, D[:, 0])


def test_pulses_closer_than_the_release_time_give_one_episode_and_clear_afterwards():
    rng = np.random.default_rng(3)
    K = 8000
    # 0.15 s pulses every 0.4 s between 1 s and 3.5 s (gaps 0.25 s < release_after_s = 0.5 s)
    S = np.abs(_pulses(K, 400, 150, 3.0, 1000, 3500, rng))
    dl = DecisionLogic(1, k=3, n=5, release=0.6, latch=True, release_after_s=0.5, sample_time=TS)
    D, _, R, N, Y = dl.batch_detail(S[:, None], np.ones((K, 1)))
    summ = dl.episodes()
    assert summ.episodes[0] == 1 and N[-1, 0] == 1
    assert summ.bursts[0] == 7          # one burst per pulse (pulses start at 1.0, 1.4, ..., 3.4 s)
    assert 0.3 < summ.duty[0] < 0.5      # raw duty ≈ 0.15/0.4 inside the held episode
    assert summ.intermittent()[0]
    assert summ.raw[0] == R[-1, 0] and summ.active[0] == D[-1, 0]
    assert not D[5000:, 0].any()         # released by itself after the last pulse
    assert D[1000:3500, 0].mean() > 0.99  # latched through the gaps
    # the raw flag chatters: seven separate rising edges in the same window
    assert np.count_nonzero(np.diff(R[:, 0].astype(int)) == 1) == 7
    # without the latch, the same statistic gives seven episodes
    plain = DecisionLogic(1, k=3, n=5, release=0.6)
    plain.batch(S[:, None], np.ones((K, 1)))
    assert plain.episodes().episodes[0] == 7


def test_persistent_fault_one_episode_duty_one_and_operator_latch_holds():
    rng = np.random.default_rng(4)
    K = 5000
    S = np.abs(0.1 * rng.normal(size=K) + 2.0 * (np.arange(K) >= 1000) * (np.arange(K) < 3000))
    auto = DecisionLogic(1, k=3, n=5, release=0.6, latch=True, release_after_s=0.2, sample_time=TS)
    D, *_ = auto.batch_detail(S[:, None], np.ones((K, 1)))
    summ = auto.episodes()
    assert summ.episodes[0] == 1 and summ.bursts[0] == 1 and summ.duty[0] > 0.99
    assert not summ.intermittent()[0]
    assert not D[3500:, 0].any()
    held = DecisionLogic(1, k=3, n=5, release=0.6, latch=True)   # operator reset only
    Dh, *_ = held.batch_detail(S[:, None], np.ones((K, 1)))
    assert Dh[1010:, 0].all()
    held.reset_channel(0)
    assert held.episodes().episodes[0] == 1 and not held.episodes().active[0]


def test_nan_statistic_never_counts_as_quiet():
    S = np.r_[np.full(10, 5.0), np.full(500, np.nan), np.zeros(10)]
    dl = DecisionLogic(1, latch=True, release_after_s=0.005, sample_time=TS)
    D, *_ = dl.batch_detail(S[:, None], np.ones((S.size, 1)))
    assert D[:510, 0].all()
    assert not D[-1, 0]


def _evaluator(latch=True, release_after_s=0.05):
    return ResidualEvaluator(LowPass(2, TS, tau=0.01), FixedThreshold([0.5, 0.8]),
                             DecisionLogic(2, k=3, n=6, release=0.7, latch=latch,
                                           release_after_s=release_after_s, sample_time=TS))


def test_evaluator_step_equals_batch_with_details_and_state_round_trip():
    rng = np.random.default_rng(11)
    K = 4000
    X = np.c_[_pulses(K, 300, 90, 1.5, 500, 3000, rng), _pulses(K, 700, 400, -2.0, 800, 3200, rng)]
    b = _evaluator().batch(X)
    ev = _evaluator()
    rows = []
    for k in range(K):
        if k == 1777:
            state = ev.get_state()
            ev = _evaluator()
            ev.set_state(state)
        rows.append(ev.step(X[k]))
    for name in ("evaluation", "threshold", "detected", "level", "raw", "episodes", "duty"):
        assert np.array_equal(np.array([getattr(r, name) for r in rows]), getattr(b, name)), name
    # the pattern path (used by the monitor) gives the same detections
    S, T, D, L, P = _evaluator().batch_pattern(X)
    assert np.array_equal(D, b.detected) and np.array_equal(P, b.detected @ np.array([1, 2]))
    # the fused kernel equals the stage-by-stage decision
    dl = DecisionLogic(2, k=3, n=6, release=0.7, latch=True, release_after_s=0.05, sample_time=TS)
    Dd, Ld, Rd, Nd, Yd = dl.batch_detail(S, T)
    for got, want in ((Dd, b.detected), (Ld, b.level), (Rd, b.raw), (Nd, b.episodes), (Yd, b.duty)):
        assert np.array_equal(got, want)
    assert b.episodes[-1, 0] >= 1 and b.raw.sum() < b.detected.sum()


def test_config_round_trip_and_errors():
    dl = DecisionLogic.from_config({"latch": True, "release_after_s": 0.25, "hysteresis": 0.5}, 3, TS)
    assert dl.hold_n == 250
    again = DecisionLogic.from_config(dl.to_config(), 3, TS)
    assert again.to_config() == dl.to_config()
    with pytest.raises(ValueError, match="release_after_s.*latch"):
        DecisionLogic(3, release_after_s=0.2, sample_time=TS)
    with pytest.raises(ValueError, match="release_after_s"):
        DecisionLogic(3, latch=True, release_after_s=-1.0, sample_time=TS)
    with pytest.raises(ValueError, match="sample_time"):
        DecisionLogic(3, latch=True, release_after_s=0.2)


@pytest.mark.parametrize("name", ["dfim_monitor.yaml", "satellite_monitor.yaml"])
def test_shipped_monitors_latch_and_release_by_themselves(name):
    cfg = yaml.safe_load((ROOT / "config" / name).read_text())["evaluation"]
    assert cfg.get("latch") is True and cfg.get("release_after_s", 0) > 0
    mon = load_monitor(ROOT / "config" / name)
    dec = mon.evaluator.decision
    assert dec.latch and dec.hold_n >= 1 and np.all(dec.release < 1.0)
