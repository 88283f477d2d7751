"""The observer core's batch path (ObserverCore.process_columns / process_batch) against its
per-sample path (offer) on a recording with every event the batch path must not smooth over:
plain stretches interrupted by jittered steps, a step of exactly 1.5 sample times (no gap for
the guard, one filled sample for the gap filler), short and long gaps, hold-offs after them,
rejected samples, a time jump and a new time base, warnings expiring inside plain stretches and
a diverging sample; given whole and in uneven pieces."""
import numpy as np
import pytest

from fdi_monitor.pipeline.core import ObserverCore
from fdi_monitor.pipeline.guard import InputGuard
from _small_monitor import small_monitor

TS = 1e-3
MS = 1_000_000


def _recording(K=4000, seed=1):
    """(t_ns, u, y, problem, detail, bad) samples with faults and every kind of event."""
    rng = np.random.default_rng(seed)
    _, mm = small_monitor()
    u = np.repeat(rng.uniform(0.5, 3.5, size=K // 400 + 1), 400)[:K, None]
    V = mm.validity.validities(u, np.zeros((K, 2)))
    f = np.zeros((K, 2))
    f[900:1500, 0] = 5.0
    f[2600:3000, 1] = 4.0
    y, _ = mm.simulate(u, V, f=f)
    y = y + 0.02 * rng.normal(size=y.shape)
    seq, t, offset = [], 0, 0
    for k in range(K):
        step = MS
        if k in (150, 151, 1200):
            step = 1_300_000                 # jitter: no gap
        if k in (260, 1800):
            step = 1_500_000                 # exactly 1.5 T_s: no gap, one filled sample
        if k == 3300:
            offset = -20_000 * MS            # a new time base (a restarted publisher)
        t += step
        if 400 <= k < 405 or 2000 <= k < 2080:
            continue                         # a short gap, then one that re-initialises
        tk = t + offset
        if k == 700:
            seq.append((tk, None, None, "non_finite", "non-finite value in b", (1,)))
            continue
        if k == 1000:
            seq.append((tk + 15_000 * MS, u[k], y[k], None, "", ()))   # a stray stamp: time jump
            continue
        yk = y[k].copy()
        if k == 2400:
            yk[0] = 1e12                     # diverges: re-initialised from the next sample
        seq.append((tk, u[k], yk, None, "", ()))
        if k == 1100:
            seq.append((tk, u[k], yk, None, "", ()))       # duplicate
        if k == 1300:
            seq.append((None, None, None, "malformed", "undecodable", ()))
    return seq


def _core(**kw):
    args = dict(node_name="obs", hardware_id="test", max_gap_samples=50, warn_hold_s=0.2,
                diagnostics_period_s=0.05, settle_s=0.03, state_limit=1e6)
    args.update(kw)
    return ObserverCore(small_monitor()[0], ("a", "b"), TS, **args)


def _columns(seq):
    U = np.array([s[1] if s[1] is not None else [0.0] for s in seq])
    Y = np.array([s[2] if s[2] is not None else [0.0, 0.0] for s in seq])
    return [s[0] for s in seq], U, Y, [(s[3], s[4], s[5]) for s in seq]


def _same(a, b):
    assert a.verdict == b.verdict
    assert a.stamp_ns == b.stamp_ns
    assert (a.step is None) == (b.step is None)
    if a.step is not None:
        for name in ("y_hat", "residual", "fault_estimate", "evaluation", "threshold", "level", "detected"):
            np.testing.assert_array_equal(np.asarray(getattr(a.step, name)), np.asarray(getattr(b.step, name)))
    assert (a.statuses is None) == (b.statuses is None)
    if a.statuses is not None:
        assert [(s.name, s.level, s.message, s.values) for s in a.statuses] == \
            [(s.name, s.level, s.message, s.values) for s in b.statuses]


@pytest.mark.parametrize("gap_fill", [True, False])
@pytest.mark.parametrize("pieces", [1, 7])
def test_batch_path_equals_the_per_sample_path(gap_fill, pieces):
    seq = _recording()
    live = _core(gap_fill=gap_fill)
    expected = [live.offer(*s) for s in seq]
    batch = _core(gap_fill=gap_fill)
    t, U, Y, problems = _columns(seq)
    cuts = np.linspace(0, len(seq), pieces + 1).astype(int)
    got = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        got += batch.process_batch(t[a:b], U[a:b], Y[a:b], problems[a:b])
    assert len(got) == len(expected)
    for a, b in zip(expected, got):
        _same(a, b)
    assert live.guard.counts == batch.guard.counts
    c = live.guard.counts
    # the recording does hold what it is meant to test
    assert c["gap"] >= 2 and c["reinitialised"] == 1 and c["resynchronised"] == 1
    assert c["time_jump"] >= 1 and c["duplicate"] == 1 and c["non_finite"] == 1 and c["diverged"] == 1
    assert sum(o.statuses is not None for o in expected) > 50
    assert any(o.step is not None and np.any(o.step.detected) for o in expected)


def test_columns_view_of_a_batch_run():
    seq = _recording()
    live = _core()
    expected = [live.offer(*s) for s in seq]
    t, U, Y, problems = _columns(seq)
    run = _core().process_columns(t, U, Y, {k: p for k, p in enumerate(problems) if p[0] is not None})
    acc = [k for k, o in enumerate(expected) if o.step is not None]
    np.testing.assert_array_equal(run.accepted(), acc)
    np.testing.assert_array_equal(run.stamps(), [expected[k].stamp_ns for k in acc])
    np.testing.assert_array_equal(run.column("fault_estimate"),
                                  np.array([expected[k].step.fault_estimate for k in acc]))
    published = [(k, o.stamp_ns, [(s.level, s.message, s.values) for s in o.statuses])
                 for k, o in enumerate(expected) if o.statuses is not None]
    assert [(k, st, [(s.level, s.message, s.values) for s in recs]) for k, st, recs in run.statuses] == published


def test_guard_accept_run_equals_check_one_by_one():
    t = np.cumsum(np.r_[0, np.full(20, MS), 1_500_000, MS, 1_600_000, np.full(5, MS)]).astype(np.int64)
    one, run = InputGuard(TS, 3), InputGuard(TS, 3)
    assert run.accept_run(t) == 0                      # the first sample is a reset, not plain
    verdicts = [one.check(int(x)) for x in t]
    run.check(int(t[0]))
    n = run.accept_run(t[1:])
    assert n == 22                                     # up to the 1.6 T_s step: a gap
    assert all(v.accepted and not v.reset and v.kind is None for v in verdicts[1:n + 1])
    assert verdicts[n + 1].kind == "gap"
    for x in t[n + 1:]:
        run.check(int(x))
    assert run.counts == one.counts
