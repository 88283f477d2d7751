"""A fuzz of 10⁵ messages with increasing stamps through the observer pipeline
(:class:`fdi_monitor.pipeline.ObserverApp`, no middleware), on the shipped DFIM monitor.

Property checked after *every* message: whenever any number in the monitor's state is not
finite, the statuses last published and the statuses the diagnostics timer would publish
now are all WARN or worse; and a published status whose residual, evaluation, threshold or
fault estimate is not finite is never OK.  Afterwards, clean data with a 10 rpm
speed-sensor bias: it must be detected and isolated.

The messages: the two input topics of a fault-free simulator run, each message's values
kept (50 %), drawn from absurd values {±1e300, NaN, ±Inf, 1e150, 1e20, −1e8, 0} or
plausible-but-wrong ones (the true value scaled by −5…5); stamps go up by one sample time
(96 %), by a gap of 2–80 samples (3.5 %) or by a jump beyond ``time_jump_s`` (0.5 %); one of
the two messages of a pair goes missing at times (5 %).  Two monitors: the shipped one
(its plausibility check holds absurd values) and the same without its ``validity``
section (the divergence rule re-initialises it).

    .venv/bin/python bench/bench_fuzz.py [--messages 100000] [--seed 1]

Prints, per monitor: messages, seconds, how often the state was not finite, statuses
checked, the counters of the kinds of problems, and the detection delay afterwards.
test/test_reliability.py runs the same fuzz with fewer messages.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

MS = 1_000_000
NASTY = np.array([1e300, -1e300, np.nan, np.inf, -np.inf, 1e150, 1e20, -1e8, 0.0])


def finite_state(obj) -> bool:
    """Whether every float in a monitor state (nested dicts, lists, arrays) is finite."""
    if isinstance(obj, dict):
        return all(finite_state(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(finite_state(v) for v in obj)
    if isinstance(obj, (float, np.floating)):
        return bool(np.isfinite(obj))
    if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
        return bool(np.isfinite(obj).all())
    return True


def _status_numbers_finite(record) -> bool:
    for key, text in record.values:
        if key.split(" [")[0] in ("residual", "evaluation", "threshold", "fault_estimate"):
            try:
                if not np.isfinite(float(text)):
                    return False
            except ValueError:
                return False
    return True


def make_app(screened: bool):
    """The DFIM observer pipeline with the shipped monitor (``screened``) or the same
    monitor without its ``validity`` section."""
    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
    from fdi_monitor.resources import config_path

    mon = load_monitor(config_path("dfim_monitor.yaml"))
    if not screened:
        mon.validity = None
    return ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")), monitor=mon)


def _dfim(seed, n, faults=None):
    from dfim_fdi.registration import DfimAdapter

    return DfimAdapter(seed, "monitoring", faults or {}, None).next_block(n)


def run(messages: int = 100_000, seed: int = 1, screened: bool = True) -> dict:
    """The fuzz and the fault afterwards; raises AssertionError where the property fails.

    Returns
    -------
    dict
        ``messages``, ``seconds``, ``nonfinite_states`` (messages after which the state was
        not finite), ``statuses_checked``, ``counts`` (the guard's counters) and
        ``delay_s`` (detection delay of the fault afterwards).
    """
    from fdi_monitor.pipeline.status import ERROR, OK, WARN

    rng = np.random.default_rng(seed)
    app = make_app(screened)
    core = app.core
    n_rows = messages // 2 + 2000
    clean = _dfim(40 + seed, n_rows)
    convert = (app.mapping(0).convert, app.mapping(1).convert)
    stats = {"nonfinite_states": 0, "statuses_checked": 0}

    def offer(stream, t_ns, values):
        for smp in app.samples(stream, t_ns, convert[stream](values)):
            out = core.offer(*smp)
            if out.statuses is not None:
                stats["statuses_checked"] += len(out.statuses)
                for r in out.statuses:
                    assert r.level > OK or _status_numbers_finite(r), (t_ns, r)
        # (before the first accepted sample the plausibility check holds NaN as "no value
        # yet", and nothing but "waiting for valid input" can be reported)
        if not finite_state(app.monitor.get_state()):
            stats["nonfinite_states"] += 1
            assert all(r.level >= WARN for r in core.last_statuses or ()), (t_ns, core.last_statuses)
            stamp = core.last_stamp if core.last_stamp is not None else t_ns
            assert all(r.level >= WARN for r in core.compose(stamp)), t_ns

    start = time.perf_counter()
    t_ns, sent, row = 0, 0, 0
    while sent < messages:
        r = rng.random()
        step = 1 if r < 0.96 else (int(rng.integers(2, 81)) if r < 0.995 else int(rng.integers(10_001, 20_000)))
        t_ns += step * MS
        row = (row + 1) % n_rows
        values = [clean["y"][row].copy(), clean["u"][row].copy()]
        for v in values:
            if rng.random() < 0.5:
                pick = rng.random(v.shape)
                v[:] = np.where(pick < 0.5, rng.choice(NASTY, v.shape),
                                np.where(pick < 0.8, v * rng.uniform(-5.0, 5.0, v.shape), v))
        streams = (1, 0) if rng.random() < 0.95 else ((0,) if rng.random() < 0.5 else (1,))
        for s in streams:
            offer(s, t_ns, values[s])
            sent += 1
    seconds = time.perf_counter() - start
    # afterwards: fault-free data, then a 10 rpm speed-sensor bias from 4 s on
    t0 = t_ns + 20_000 * MS            # a new time base, as after a restart
    block = _dfim(50 + seed, 8000, {"speed": {"type": "step", "amplitude": 10.0, "start": 4.0}})
    stamps = t0 + np.round(block["t"] * 1e9).astype(np.int64)
    t_fault = t0 + 4000 * MS
    last_before, first_error = None, None
    for k in range(len(stamps)):
        for stream, values in ((1, block["u"][k]), (0, block["y"][k])):
            for smp in app.samples(stream, int(stamps[k]), convert[stream](values)):
                out = core.offer(*smp)
                if out.statuses is None or out.statuses[0].level != ERROR:
                    continue
                if stamps[k] < t_fault:
                    last_before = int(stamps[k])
                elif first_error is None and out.statuses[0].value("isolated") == "true":
                    first_error = int(stamps[k])
    # the monitor may report the aftermath of the plausible-but-wrong values (a sensor fault
    # of their own, held by the latch for its release time), but it must be over before the
    # injected fault begins
    assert last_before is None or last_before < t_fault - 300 * MS, \
        f"ERROR {(t_fault - last_before) * 1e-9:.3f} s before the fault, on fault-free data"
    assert first_error is not None, "the fault after the fuzz was not detected"
    delay = (first_error - t_fault) * 1e-9
    assert delay <= 2.0, f"the fault after the fuzz was detected {delay:.3f} s after it began"
    c = core.guard.counts
    return {"messages": sent, "seconds": seconds, "counts": {k: v for k, v in c.items() if v},
            "delay_s": delay, **stats}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for screened in (True, False):
        name = "shipped monitor (plausibility)" if screened else "without validity (divergence rule)"
        res = run(args.messages, args.seed, screened)
        print(f"{name}: {res['messages']} messages in {res['seconds']:.1f} s "
              f"({res['seconds'] / res['messages'] * 1e6:.0f} µs each, state checked after every one); "
              f"state not finite after {res['nonfinite_states']} messages, {res['statuses_checked']} statuses "
              f"checked: property holds; fault afterwards detected after {res['delay_s']:.3f} s")
        print(f"  counters: {res['counts']}")


if __name__ == "__main__":
    main()
