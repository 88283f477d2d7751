"""The observer pipeline under bad input, without middleware: time jumps and restarts,
the time-bounded pairing queue, divergence (never blind behind a NaN), gaps and lossy
links without false alarms (docs/reliability.md lists every case)."""
import numpy as np
import pytest

from fdi_monitor.pipeline import ObserverApp, ObserverConfig, PairSync, preset_parameters
from fdi_monitor.pipeline.guard import InputGuard
from fdi_monitor.pipeline.status import ERROR, OK, WARN

MS = 1_000_000


# ---------------------------------------------------------------- time base
def test_a_stray_future_stamp_does_not_move_the_time_base():
    g = InputGuard(1e-3, time_jump_s=10.0, resync_samples=3)
    for k in range(10):
        assert g.check(k * MS).accepted
    v = g.check(2_147_483_647 * 1_000_000_000)          # 2038-01-19
    assert not v.accepted and v.kind == "time_jump"
    for k in range(10, 20):                              # the normal stream goes on
        v = g.check(k * MS)
        assert v.accepted and not v.reset, k
    assert g.counts["time_jump"] == 1 and g.counts["resynchronised"] == 0


@pytest.mark.parametrize("new_base", [0, 3 * MS, 100_000 * MS])   # restart, bag loop, jump ahead
def test_a_new_time_base_is_followed_after_a_few_consistent_samples(new_base):
    g = InputGuard(1e-3, time_jump_s=10.0, resync_samples=3)
    for k in range(20_000, 20_010):
        g.check(k * MS)
    verdicts = [g.check(new_base + k * MS) for k in range(6)]
    assert [v.accepted for v in verdicts] == [False, False, True, True, True, True]
    assert verdicts[2].reset and verdicts[2].kind == "resynchronised"
    assert not any(v.reset for v in verdicts[3:])
    assert g.counts["resynchronised"] == 1


def test_pairing_follows_a_restarted_publisher_and_bounds_its_queue_by_stamp_time():
    s = PairSync(window_ns=50 * MS, max_pending=1000, jump_ns=10_000 * MS, resync=3)
    out = []
    for k in range(100):
        out += s.add(1, k * MS, ("u", k))
        out += s.add(0, k * MS, ("y", k))
    assert [kind for kind, _ in out] == ["pair"] * 100
    # both publishers restart at 0: a few messages are lost, then pairs form again
    out = []
    for k in range(10):
        out += s.add(1, k * MS, ("u", k))
        out += s.add(0, k * MS, ("y", k))
    kinds = [kind for kind, _ in out]
    assert kinds.count("pair") >= 7 and set(kinds) <= {"pair", "out_of_order", "unpaired"}
    # only one stream arrives: its messages wait no longer than the window (stamp time)
    out = []
    for k in range(10, 200):
        out += s.add(0, k * MS, ("y", k))
    assert s.waiting(0) <= 51
    assert sum(kind == "unpaired" for kind, _ in out) >= 130
    # overload: a memory bound in messages, drops counted as overload
    s = PairSync(window_ns=10_000 * MS, max_pending=10)
    out = [r for k in range(20) for r in s.add(0, k * MS, k)]
    assert [kind for kind, _ in out].count("overload") == 10 and s.waiting(0) == 10


# ---------------------------------------------------------------- DFIM data
def _dfim(seed, n, faults=None):
    from dfim_fdi.registration import DfimAdapter

    return DfimAdapter(seed, "monitoring", faults or {}, None).next_block(n)


def _app(**params):
    p = preset_parameters("dfim")
    p.update(params)
    return ObserverApp(ObserverConfig.from_params(p))


def _offer_block(app, block, keep=None, t0_ns=0):
    """Feed a plant block through pairing and the core, one message at a time (the live path)."""
    ts = t0_ns + np.round(block["t"] * 1e9).astype(np.int64) - int(round(block["t"][0] * 1e9))
    outs = []
    for k in range(len(ts)) if keep is None else np.flatnonzero(keep):
        for stream, values in ((1, block["u"][k]), (0, block["y"][k])):
            for smp in app.samples(stream, int(ts[k]), app.mapping(stream).convert(values)):
                outs.append(app.core.offer(*smp))
    return outs


def _finite_state(obj) -> bool:
    if isinstance(obj, dict):
        return all(_finite_state(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_finite_state(v) for v in obj)
    if isinstance(obj, (float, int, np.floating, np.integer)) and not isinstance(obj, bool):
        return bool(np.isfinite(obj))
    if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        return bool(np.isfinite(obj).all())
    return True


@pytest.mark.parametrize("screened", [True, False], ids=["plausibility", "divergence_only"])
def test_fuzzed_values_never_leave_the_monitor_blind_and_a_later_fault_is_detected(screened):
    """With the shipped monitor the plausibility check holds the absurd values; without it
    (a monitor file with no ``validity`` section) the divergence rule is the safety net."""
    rng = np.random.default_rng(7)
    if screened:
        app = _app()
    else:
        from fdi_monitor.monitor import load_monitor
        from fdi_monitor.resources import config_path

        mon = load_monitor(config_path("dfim_monitor.yaml"))
        mon.validity = None
        app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")), monitor=mon)
    clean = _dfim(30, 3000)
    # first a clean second, then values from a fuzzer (increasing stamps)
    _offer_block(app, {k: v[:1000] for k, v in clean.items()})
    nasty = np.array([1e300, -1e300, np.nan, np.inf, -np.inf, 1e150, 1e20, -1e8, 0.0])
    n_nonfinite_state = 0
    for k in range(1000, 3000):
        row_y, row_u = clean["y"][k].copy(), clean["u"][k].copy()
        if rng.random() < 0.5:
            row_y = np.where(rng.random(3) < 0.5, rng.choice(nasty, 3), row_y * rng.uniform(-5, 5, 3))
        if rng.random() < 0.1:
            row_u = rng.choice(nasty, 1)
        for stream, values in ((1, row_u), (0, row_y)):
            for smp in app.samples(stream, k * MS, app.mapping(stream).convert(values)):
                app.core.offer(*smp)
                if not _finite_state(app.monitor.get_state()):
                    n_nonfinite_state += 1
                    assert all(r.level >= WARN for r in app.core.last_statuses)
                    assert all(r.level >= WARN for r in app.core.compose(app.core.last_stamp))
    if screened:
        assert app.core.guard.counts["diverged"] == 0   # nothing absurd reached the observer
    else:
        assert app.core.guard.counts["diverged"] > 0
    # clean data with a 10 rpm speed-sensor bias from 4 s on: detected and isolated
    block = _dfim(31, 8000, {"speed": {"type": "step", "amplitude": 10.0, "start": 4.0}})
    outs = _offer_block(app, block, t0_ns=3000 * MS)
    t_err = [o.stamp_ns for o in outs if o.statuses is not None and o.statuses[0].level == ERROR]
    t_fault = 3000 * MS + 4000 * MS
    if screened:
        # the fuzz's plausible-but-wrong values (scaled by up to ±5) do reach the observer; once
        # they stop, the monitor may report the wrong values' aftermath for a while (it was a
        # sensor fault; the latch holds it for its release time) but then nothing until the
        # injected fault (docs/reliability.md)
        before = [t for t in t_err if t < t_fault]
        assert not before or before[-1] < t_fault - 300 * MS, before[-1]
        t_err = [t for t in t_err if t >= t_fault]
    assert t_err, "the fault after the fuzz was not detected"
    assert t_fault <= t_err[0] <= t_fault + 2000 * MS
    speed = [o.statuses[0] for o in outs if o.statuses is not None and o.stamp_ns == t_err[0]][0]
    assert speed.value("isolated") == "true"


def test_a_simulator_restart_costs_a_few_samples_and_a_later_fault_is_detected():
    app = _app()
    _offer_block(app, _dfim(32, 3000))
    # the simulator restarts: stamps back to 0, a speed-sensor fault from 2 s on
    block = _dfim(33, 6000, {"speed": {"type": "step", "amplitude": 10.0, "start": 2.0}})
    outs = _offer_block(app, block, t0_ns=0)
    c = app.core.guard.counts
    assert c["resynchronised"] == 1 and c["rejected"] <= 6   # 2 per stream (pairing) + 2 (guard)
    assert any(o.statuses and "resynchronised" in o.statuses[0].message for o in outs)
    t_err = [o.stamp_ns for o in outs if o.statuses is not None and o.statuses[0].level == ERROR]
    assert t_err and 2000 * MS <= t_err[0] <= 4000 * MS


def test_a_non_finite_statistic_is_never_ok():
    from fdi_monitor.evaluation import DecisionLogic, FixedThreshold, LowPass, ResidualEvaluator

    ev = ResidualEvaluator(LowPass(2, 1e-3, tau=0.01), FixedThreshold([1.0, 1.0]), DecisionLogic(2))
    r = ev.batch(np.array([[np.nan, 0.0], [np.inf, 0.0], [0.0, 0.0]]))
    assert (r.level[:2, 0] > OK).all() and r.level[2, 1] == OK


# ---------------------------------------------------------------- gaps without false alarms
# The hold-off (settle_s) was chosen on seeds 10 and 11 (docs/reliability.md); these seeds
# were not used for that choice.
@pytest.mark.parametrize("seed", [20, 21])
def test_gaps_and_lossy_links_raise_no_false_error_on_fault_free_data(seed):
    n = 12_000
    block = _dfim(seed, n)
    cases = {}
    for g, start in zip((10, 20, 30, 40, 51), (2500, 4200, 6100, 8300, 10400)):
        keep = np.ones(n, bool)
        keep[start:start + g] = False
        cases[f"gap of {g}"] = keep
    cases["every 2nd pair missing"] = np.arange(n) % 2 == 0
    cases["every 10th pair missing"] = np.arange(n) % 10 != 9
    ts = np.round(block["t"] * 1e9).astype(np.int64)
    for name, keep in cases.items():
        app = _app()
        idx = np.flatnonzero(keep)
        outs = app.core.process_batch(ts[idx].tolist(), block["u"][idx] * app.u_map.scales,
                                      block["y"][idx] * app.y_map.scales)
        errors = [o.stamp_ns for o in outs if o.statuses and any(r.level == ERROR for r in o.statuses)]
        assert not errors, f"{name}: ERROR at {errors[:3]}"
    # every 4th measurement missing: its input is then unpaired, the pair is missing
    app = _app()
    outs = []
    for k in range(n):
        for stream, values in ((1, block["u"][k]), (0, block["y"][k])):
            if stream == 0 and k % 4 == 3:
                continue
            for smp in app.samples(stream, int(ts[k]), app.mapping(stream).convert(values)):
                outs.append(app.core.offer(*smp))
    errors = [o.stamp_ns for o in outs if o.statuses and any(r.level == ERROR for r in o.statuses)]
    assert not errors, f"every 4th measurement missing: ERROR at {errors[:3]}"
    assert app.core.guard.counts["unpaired"] >= n // 4 - 2


def test_a_bad_sample_never_completes_a_new_time_base():
    """The sample that would move the time base re-initialises the monitor from its values:
    one with a bad value (a NaN after a restart) is rejected for it, and the next good one
    moves the base (the fuzz of bench/bench_fuzz.py found the monitor reset from nothing)."""
    g = InputGuard(1e-3, time_jump_s=10.0, resync_samples=3)
    for k in range(20_000, 20_010):
        g.check(k * MS)
    verdicts = [g.check(0), g.check(MS), g.check(2 * MS, "non_finite", "y: nan"), g.check(3 * MS)]
    assert [v.accepted for v in verdicts] == [False, False, False, True]
    assert verdicts[2].kind == "non_finite" and verdicts[3].reset and verdicts[3].kind == "resynchronised"


@pytest.mark.parametrize("screened", [True, False], ids=["plausibility", "divergence_only"])
def test_fuzzed_messages_with_increasing_stamps_never_show_ok_behind_a_non_finite_state(screened):
    """The fuzz of bench/bench_fuzz.py (10⁵ messages there; the property is checked after
    every message and the fault afterwards must be detected) with fewer messages."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "bench_fuzz.py"
    spec = importlib.util.spec_from_file_location("bench_fuzz", path)
    bench_fuzz = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_fuzz)
    res = bench_fuzz.run(messages=2500, seed=2, screened=screened)
    assert res["messages"] >= 2500 and res["statuses_checked"] > 0
    c = res["counts"]
    assert c["non_finite"] > 0 and c["gap"] > 0 and c["unpaired"] > 0 and c["resynchronised"] > 0
    if not screened:
        assert res["nonfinite_states"] > 0 and c["diverged"] > 0   # the property was put to the test


@pytest.mark.parametrize("stray, streams", [(0, (0, 1)), (2_147_483_647 * 1_000_000_000, (0,)),
                                            (2_147_483_647 * 1_000_000_000, (0, 1))],
                         ids=["pair_stamped_0", "measurement_stamped_2038", "pair_stamped_2038"])
@pytest.mark.parametrize("run", [1, 50, 400])
def test_one_stray_stamp_costs_the_pairing_nothing_but_itself(stray, streams, run):
    """Delivered in runs of one topic and then the other (an executor draining a backlog),
    one stray stamp far from the time base, back or ahead, neither moves a topic's base nor
    gives up the messages waiting for their partner (the middleware suite found one stray
    pair stamped 0 costing 800 messages)."""
    s = PairSync(window_ns=10_000 * MS, max_pending=100_000, jump_ns=10_000 * MS, resync=3)
    base = 150_000 * MS
    seqs = {k: [base + i * MS for i in range(340)] + ([stray] if k in streams else [])
            + [base + i * MS for i in range(340, 420)] for k in (0, 1)}
    out, turn = [], 0
    while seqs[0] or seqs[1]:
        for t in seqs[turn][:run]:
            out += s.add(turn, t, t)
        del seqs[turn][:run]
        turn = 1 - turn
    kinds = [kind for kind, _ in out]
    assert 420 <= kinds.count("pair") <= 421                    # the stray pair may pair itself
    assert len(kinds) - kinds.count("pair") <= len(streams)    # only the stray messages lost
    assert s.waiting(0) == s.waiting(1) == 0
