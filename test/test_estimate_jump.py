"""The jump-tracking reported estimate (docs/detection.md §3): located edges, segment means,
drift lines, step == batch across a state round trip, argument checks, the monitor path.

The synthetic residual is what the DFIM's looks like at a sensor fault: the fault, plus a
large slow model-mismatch term (a random square wave, like the unmeasured load's), plus white
noise; the detections come late (a detection delay) and stay on (a latch).
"""
import math

import numpy as np
import pytest

from fdi_monitor import metrics
from fdi_monitor.evaluation import FaultEstimateFilter
from fdi_monitor.evaluation.estimate import estimate_from_config
from fdi_monitor.evaluation.jump_estimate import JumpTrackingEstimate

TS = 1e-3


def _record(rng, f, delay=0.15, mismatch=0.5, noise=0.1):
    K = f.size
    square = np.repeat(rng.choice([-1.0, 1.0], size=K // 200 + 1), 200)[:K] * mismatch
    slow = FaultEstimateFilter(1, TS, 0.02).batch(square[:, None])[:, 0]    # through "dynamics"
    r = f + slow + noise * rng.normal(size=K)
    on = f != 0
    idx = np.flatnonzero(on)
    det = np.zeros(K, dtype=bool)
    if idx.size:
        det[idx[0] + int(delay / TS):idx[-1] + 1] = True
    x = FaultEstimateFilter(1, TS, 0.05).batch(r[:, None])[:, 0]            # the fault signal
    return x[:, None], r[:, None], det[:, None]


def _step(K=12000, a=1.0, start=2000, end=11000):
    f = np.zeros(K)
    f[start:end] = a
    return f


def test_located_edge_and_segment_mean_beat_every_plain_low_pass_on_a_step():
    rng = np.random.default_rng(3)
    f = _step(a=2.0)
    X, R, D = _record(rng, f)
    est = JumpTrackingEstimate(1, TS, lookback=0.3, blend=0.3).batch(X, R, D)[:, 0]
    m = (f != 0) & (np.arange(f.size) >= 3000)
    nr = metrics.fault_estimate_nrmse(f[m], est[m])[0]
    plain = min(metrics.fault_estimate_nrmse(f[m], FaultEstimateFilter(1, TS, tau).batch(X)[m, 0])[0]
                for tau in (0.0, 0.05, 0.2, 0.5, 1.0, 2.0))
    assert nr < 0.6 * plain and nr < 0.1
    # the segment was opened at the true edge (found back in time), not at the detection:
    # at the end the estimate is the mean of the residual since the edge
    k = 10999
    assert est[k] == pytest.approx(R[2000:k + 1, 0].mean(), abs=0.02)
    assert est[:2150].max() == 0.0          # nothing before the detection (no idle low pass)


def test_without_the_edge_search_the_estimate_is_worse():
    rng = np.random.default_rng(4)
    f = _step()
    X, R, D = _record(rng, f, delay=0.4)
    m = (f != 0) & (np.arange(f.size) >= 3000)
    located = JumpTrackingEstimate(1, TS, lookback=0.6, blend=0.0).batch(X, R, D)[:, 0]
    at_detection = JumpTrackingEstimate(1, TS, lookback=0.001, blend=0.0).batch(X, R, D)[:, 0]
    assert (metrics.fault_estimate_nrmse(f[m], located[m])[0]
            < metrics.fault_estimate_nrmse(f[m], at_detection[m])[0])


def test_drift_line_follows_a_ramp_the_mean_lags():
    rng = np.random.default_rng(5)
    K = 12000
    f = np.zeros(K)
    f[2000:11000] = np.linspace(0.0, 2.0, 9000)
    X, R, D = _record(rng, f, delay=1.0, mismatch=0.2)
    m = (f != 0) & (np.arange(K) >= 4000)
    line = JumpTrackingEstimate(1, TS, lookback=0.3, blend=0.0, line_threshold=0.1, line_min=0.5).batch(X, R, D)
    mean = JumpTrackingEstimate(1, TS, lookback=0.3, blend=0.0).batch(X, R, D)
    nl = metrics.fault_estimate_nrmse(f[m], line[m, 0])[0]
    assert nl < 0.5 * metrics.fault_estimate_nrmse(f[m], mean[m, 0])[0] and nl < 0.15


def test_follows_a_large_slow_fault_that_is_neither_constant_nor_a_line():
    rng = np.random.default_rng(9)
    K = 12000
    t = np.arange(K) * TS
    f = np.where(t >= 1.0, 5.0 * np.sin(2 * np.pi * 0.05 * (t - 1.0)), 0.0)
    X, R, D = _record(rng, f, delay=0.2, mismatch=0.2)
    m = (f != 0) & (t >= 2.0)
    follow = JumpTrackingEstimate(1, TS, track_tau=0.05, track_threshold=0.5).batch(X, R, D)[:, 0]
    segment = JumpTrackingEstimate(1, TS).batch(X, R, D)[:, 0]
    assert metrics.fault_estimate_nrmse(f[m], follow[m])[0] < 0.1
    assert metrics.fault_estimate_nrmse(f[m], segment[m])[0] > 0.3


def test_fallback_reports_the_plain_low_pass_where_the_segment_model_does_not_fit():
    """A slow sinusoid: the segment model alone is far off, the fallback is within noise of the
    plain low pass it falls back to; on a step the same fallback stays out of the way."""
    rng = np.random.default_rng(10)
    K = 12000
    t = np.arange(K) * TS
    f = np.where(t >= 1.0, 5.0 * np.sin(2 * np.pi * 0.05 * (t - 1.0)), 0.0)
    X, R, D = _record(rng, f, delay=0.2, mismatch=0.2)
    m = (f != 0) & (t >= 2.0)
    # threshold above the plain low pass's own error on a constant fault (the ±0.5 mismatch)
    fb = dict(fallback_tau=0.02, fallback_window=0.1, fallback_threshold=0.8, fallback_latch=True)
    segment = JumpTrackingEstimate(1, TS).batch(X, R, D)[:, 0]
    fallback = JumpTrackingEstimate(1, TS, **fb).batch(X, R, D)[:, 0]
    plain = FaultEstimateFilter(1, TS, 0.02).batch(X)[:, 0]
    nr = {k: metrics.fault_estimate_nrmse(f[m], v[m])[0] for k, v in
          (("segment", segment), ("fallback", fallback), ("plain", plain))}
    assert nr["segment"] > 0.3
    assert nr["fallback"] <= nr["plain"] + 0.01
    # without the latch the segment model is trusted again wherever its line crosses the sinusoid
    unlatched = JumpTrackingEstimate(1, TS, **dict(fb, fallback_latch=False)).batch(X, R, D)[:, 0]
    assert metrics.fault_estimate_nrmse(f[m], unlatched[m])[0] > nr["fallback"] + 0.02
    # a step: the segment mean fits, the fallback (almost) never engages and the gain stays
    f = _step(a=2.0)
    X, R, D = _record(rng, f)
    m = (f != 0) & (np.arange(f.size) >= 3000)
    segment = JumpTrackingEstimate(1, TS, lookback=0.3, blend=0.3).batch(X, R, D)[:, 0]
    fallback = JumpTrackingEstimate(1, TS, lookback=0.3, blend=0.3, **fb).batch(X, R, D)[:, 0]
    plain = FaultEstimateFilter(1, TS, 0.02).batch(X)[:, 0]
    assert np.mean(fallback[m] != segment[m]) < 0.05
    assert (metrics.fault_estimate_nrmse(f[m], fallback[m])[0]
            < 0.6 * metrics.fault_estimate_nrmse(f[m], plain[m])[0])


def test_closes_after_hold_and_resumes_a_recurring_level():
    rng = np.random.default_rng(6)
    K = 8000
    f = np.zeros(K)
    for a in (1000, 3000, 5000):
        f[a:a + 500] = 1.0
    x, r = f[:, None].copy(), (f + 0.02 * rng.normal(size=K))[:, None]
    det = np.zeros((K, 1), dtype=bool)
    for a in (1000, 3000, 5000):
        det[a + 20:a + 520] = True
    e = JumpTrackingEstimate(1, TS, lookback=0.05, hold=0.01, memory=3.0, resume_tolerance=0.5,
                             blend=0.0).batch(x, r, det)[:, 0]
    assert np.all(e[1600:2900] == 0.0) and np.all(e[3600:4900] == 0.0)   # closed between pulses
    assert e[3300] == pytest.approx(1.0, abs=0.01) and e[5300] == pytest.approx(1.0, abs=0.01)
    # resumed, not restarted: the third pulse's segment holds the samples of all three
    est = JumpTrackingEstimate(1, TS, lookback=0.05, hold=0.01, memory=3.0, resume_tolerance=0.5, blend=0.0)
    est.batch(x[:5300], r[:5300], det[:5300])
    assert est.get_state()["state"][8][0] > 1000     # n: more than one pulse's samples


def test_step_equals_batch_across_a_state_round_trip():
    rng = np.random.default_rng(7)
    K = 6000
    f = np.zeros((K, 2))
    f[1000:5000, 0] = 1.0
    f[2000:4000, 1] = -0.5
    X, R, D = (np.hstack(p) for p in zip(_record(rng, f[:, 0]), _record(rng, f[:, 1])))
    kw = dict(lookback=[0.3, 0.2], blend=[0.3, 0.0], line_threshold=[0.2, math.inf], idle_tau=0.05,
              fallback_tau=[0.02, 0.0], fallback_window=[0.1, 0.3], fallback_threshold=[0.05, 0.1])
    whole = JumpTrackingEstimate(2, TS, **kw).batch(X, R, D)
    a = JumpTrackingEstimate(2, TS, **kw)
    first = np.array([a.step(X[k], R[k], D[k]) for k in range(3000)])
    b = JumpTrackingEstimate(2, TS, **kw)
    b.set_state(a.get_state())
    rest = b.batch(X[3000:], R[3000:], D[3000:])
    assert np.array_equal(np.vstack([first, rest]), whole)
    a.reset()
    assert np.array_equal(a.batch(X, R, D), whole)


@pytest.mark.parametrize("kwargs,name", [
    ({"lookback": 0.0}, "lookback"), ({"lookback": 0.0001}, "lookback"), ({"hold": -1.0}, "hold"),
    ({"blend": float("nan")}, "blend"), ({"memory": -0.1}, "memory"), ({"resume_tolerance": -1}, "resume_tolerance"),
    ({"line_threshold": 0.0}, "line_threshold"), ({"line_min": [1.0, 2.0, 3.0]}, "line_min"),
    ({"idle_tau": -0.1}, "idle_tau"), ({"fallback_tau": -0.1}, "fallback_tau"),
    ({"fallback_window": float("inf")}, "fallback_window"), ({"fallback_threshold": 0.0}, "fallback_threshold"),
    ({"fallback_latch": 1}, "fallback_latch")])
def test_constructor_names_the_bad_argument(kwargs, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        JumpTrackingEstimate(2, TS, **kwargs)


def test_config_dispatch_round_trip_and_errors():
    cfg = {"kind": "jump", "lookback": [0.3, 1.0], "blend": 0.3, "line_threshold": [0.2, math.inf], "idle_tau": None}
    est = estimate_from_config(cfg, 2, TS)
    assert isinstance(est, JumpTrackingEstimate)
    assert estimate_from_config(est.to_config(), 2, TS).to_config() == est.to_config()
    assert isinstance(estimate_from_config({"lowpass_tau": 0.1}, 2, TS), FaultEstimateFilter)
    with pytest.raises(ValueError, match="estimate.kind"):
        estimate_from_config({"kind": "kalman"}, 2, TS)
    with pytest.raises(ValueError, match="unknown key"):
        estimate_from_config({"kind": "jump", "lowpass_tau": 0.1}, 2, TS)
    with pytest.raises(ValueError, match="estimate.blend"):
        estimate_from_config({"kind": "jump", "blend": -1.0}, 2, TS)
    with pytest.raises(ValueError, match="residual"):
        est.batch(np.zeros((4, 2)), np.zeros((4, 3)), np.zeros((4, 2), dtype=bool))


def test_monitor_passes_residual_and_detections_and_the_levels_do_not_change():
    from _small_monitor import small_monitor

    rng = np.random.default_rng(8)
    mon_plain, mm = small_monitor()
    mon_jump, _ = small_monitor()
    mon_jump.estimate = JumpTrackingEstimate(2, TS, lookback=0.3, blend=0.2)
    K = 6000
    u = np.repeat(rng.uniform(0.5, 3.5, size=K // 500), 500)[:, None]
    V = mm.validity.validities(u, np.zeros((K, 2)))
    f = np.zeros((K, 2))
    f[2000:5000, 0] = 5.0          # M f = 1.0 on output a
    y, _ = mm.simulate(u, V, f=f)
    y = y + 0.02 * rng.normal(size=y.shape)
    t = np.arange(K) * TS
    mon_plain.reset(u[0], y[0])
    p = mon_plain.run_batch(t, u, y)
    mon_jump.reset(u[0], y[0])
    b = mon_jump.run_batch(t, u, y)
    assert np.array_equal(b.level, p.level) and np.array_equal(b.detected, p.detected)
    mon_jump.reset(u[0], y[0])
    s = np.array([mon_jump.step(t[k], u[k], y[k]).fault_estimate for k in range(K)])
    assert np.array_equal(s, b.fault_estimate)
    expected = JumpTrackingEstimate(2, TS, lookback=0.3, blend=0.2).batch(p.fault_signal, p.residual, p.detected)
    assert np.array_equal(b.fault_estimate, expected)
    m = (f[:, 0] != 0) & (t >= 3.0)
    assert metrics.fault_estimate_nrmse(1.0 * (f[m, 0] != 0), b.fault_estimate[m, 0])[0] < 0.1


def test_shipped_dfim_monitor_reports_the_jump_estimate_and_it_beats_the_low_pass():
    """The shipped DFIM file's section on one simulated record (seed 2200: neither a design nor
    a scoring seed of dfim_fdi.estimate_study): a 5× i_rq step, estimate against the previous
    low pass, and the same levels with and without the section."""
    from pathlib import Path

    from dfim_fdi import robustness as rb
    from fdi_monitor.monitor import load_monitor, monitor_from_config
    from fdi_monitor.yamlsafe import safe_load_yaml

    path = Path(__file__).resolve().parent.parent / "config" / "dfim_monitor.yaml"
    mon = load_monitor(path)
    assert isinstance(mon.estimate, JumpTrackingEstimate)
    assert np.all(np.isfinite(mon.estimate.fallback_threshold))     # the fallback is on, every channel
    cond = next(c for c in rb.conditions(quick=True) if c["name"] == "step i_rq 5x")
    run = rb.simulate(dict(cond, seed=2200))
    out = rb.monitor_run(mon, run)
    doc = safe_load_yaml(path, "monitor file")
    old = monitor_from_config(dict(doc, estimate={"lowpass_tau": [0.05, 0.2, 0.02]}), path.parent)
    ref = rb.monitor_run(old, run)
    assert np.array_equal(out["level"], ref["level"])
    f = run["faults"][:, 2]
    m = (f != 0) & (run["t"] >= rb.ONSET + 1.0)
    new_nr = metrics.fault_estimate_nrmse(f[m], out["estimate"][m, 2])[0]
    old_nr = metrics.fault_estimate_nrmse(f[m], ref["estimate"][m, 2])[0]
    assert new_nr < 0.5 * old_nr and new_nr < 0.15
