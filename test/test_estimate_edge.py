"""The reported fault estimate with edge restarts: plain-loop oracle, step == batch, shapes.

The change-detecting filter must equal a hand-written loop of its documented recursion, give
the same numbers streamed and batched (across a state round trip), reduce to the plain low
pass without ``edge``, and beat every plain low pass on a record with a step and pulses.
"""
import math

import numpy as np
import pytest

from fdi_monitor.evaluation import FaultEstimateFilter

TS = 1e-3


def _record(rng, K=8000):
    t = np.arange(K) * TS
    f = np.where((t >= 1.0) & (t < 4.0), 2.0, 0.0)                       # a step
    f += np.where((t >= 5.0) & (np.mod(t - 5.0, 1.0) < 0.5) & (t < 7.5), -1.5, 0.0)   # 0.5 s pulses
    return t, f, f + 0.5 * rng.normal(size=K)


def test_edge_filter_matches_plain_loop_and_step_equals_batch():
    rng = np.random.default_rng(5)
    _, _, x = _record(rng)
    X = np.c_[x, -x]
    cfg = {"lowpass_tau": [0.5, 0.3], "edge": {"fast_tau": 0.02, "threshold": [0.6, 0.8]}}
    est = FaultEstimateFilter.from_config(cfg, 2, TS)
    got = est.batch(X)
    a_s, a_f = np.exp(-TS / np.array([0.5, 0.3])), math.exp(-TS / 0.02)
    y, f, n = np.zeros(2), np.zeros(2), np.zeros(2)
    ref = []
    for row in X:
        f = a_f * f + (1 - a_f) * row
        n = n + 1
        y = y + np.maximum(1 / n, 1 - a_s) * (row - y)
        edge = np.abs(f - y) > [0.6, 0.8]
        y = np.where(edge, f, y)
        n = np.where(edge, 1.0, n)
        ref.append(y.copy())
    np.testing.assert_array_equal(got, np.array(ref))
    s = FaultEstimateFilter.from_config(cfg, 2, TS)
    rows = []
    for k, row in enumerate(X):
        if k == 3333:
            state = s.get_state()
            s = FaultEstimateFilter.from_config(cfg, 2, TS)
            s.set_state(state)
        rows.append(s.step(row))
    np.testing.assert_array_equal(np.array(rows), got)
    assert FaultEstimateFilter.from_config(est.to_config(), 2, TS).to_config() == est.to_config()


def test_edge_filter_beats_every_plain_low_pass_on_steps_and_pulses():
    rng = np.random.default_rng(9)
    t, f, x = _record(rng)
    m = t >= 0.5

    def nrmse(e):
        return float(np.sqrt(np.sum((e[m] - f[m]) ** 2) / np.sum(f[m] ** 2)))

    edge = FaultEstimateFilter(1, TS, 2.0, edge={"fast_tau": 0.005, "threshold": 0.6}).batch(x[:, None])[:, 0]
    best_plain = min(nrmse(FaultEstimateFilter(1, TS, tau).batch(x[:, None])[:, 0])
                     for tau in (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5))
    assert nrmse(edge) < 0.8 * best_plain


def test_plain_filter_unchanged_and_edge_errors():
    x = np.random.default_rng(1).normal(size=(500, 3))
    plain = FaultEstimateFilter(3, TS, [0.05, 0.2, 0.0])
    a = np.exp(-TS / np.array([0.05, 0.2]))
    y = np.zeros(2)
    ref = []
    for row in x:
        y = a * y + (1 - a) * row[:2]
        ref.append(y.copy())
    got = plain.batch(x)
    np.testing.assert_array_equal(got[:, :2], np.array(ref))
    np.testing.assert_array_equal(got[:, 2], x[:, 2])
    assert plain._a is not None and FaultEstimateFilter(3, TS, 0.1, {"fast_tau": 0.0, "threshold": 1.0})._a is None
    with pytest.raises(ValueError, match="estimate.edge"):
        FaultEstimateFilter.from_config({"lowpass_tau": 0.1, "edge": {"fast_tau": 0.01}}, 3, TS)
    with pytest.raises(ValueError, match="threshold"):
        FaultEstimateFilter(3, TS, 0.1, {"fast_tau": 0.01, "threshold": 0.0})
