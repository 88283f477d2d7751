"""The DFIM monitor's transient after a warm start mid-run, and the hold-off rule that hides it.

After a re-initialisation (a gap longer than ``max_gap_samples``, a new time base: a bag played
in a loop, a restarted publisher) the observer core warm-starts the monitor from one sample
taken mid-run.  This script measures, on fault-free DFIM simulator runs, the transient of the
statistic ``s/τ`` (evaluation over threshold, per channel) that follows such a warm start, and
scores hold-off rules against it (docs/reliability.md, "Hold-off after a re-initialisation"):

* ERROR held off for ``settle_s`` after the warm start, then further while the channel's
  statistic stays above its release level (``hysteresis × τ``), at most ``settle_max_s``;
* after the hold an ERROR needs fresh evidence, ``s > τ`` (the core's rule).

So a rule raises a false ERROR when ``s/τ > 1`` on a sample after the hold's end.  For every
warm start the script reports the peak of ``s/τ``, the time of its last exceedance of 1, and
per rule the false ERRORs and how far the hold reached beyond ``settle_s``.  It also separates
the causes: the same warm starts with the observer's state from the uninterrupted run
(``--oracle observer``), with the threshold's activity state from it (``--oracle threshold``),
or both; and the observer's other warm start (``--warm-start output``).

Usage::

    python bench/design_warm_start.py design      # seeds 2000-2009: the choice
    python bench/design_warm_start.py score       # seeds 2100-2109: never used for it
    python bench/design_warm_start.py design --warm-start output --oracle threshold
    python bench/design_warm_start.py score --through-core 0.3 0.5   # the core's statuses

Each seed is 20 s of the simulator's ``monitoring`` scenario; a warm start every 0.1 s from
1 s to 18.4 s (175 per seed), each followed for 1.5 s.
"""
from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DESIGN_SEEDS = tuple(range(2000, 2010))
SCORE_SEEDS = tuple(range(2100, 2110))
RUN_S, FIRST_S, LAST_S, EVERY_S, FOLLOW_S = 20.0, 1.0, 18.4, 0.1, 1.5
SETTLE_S = 0.3
# (settle_s, settle_max_s): settle_max_s = settle_s is the hold-off of settle_s alone; None unbounded
RULES = [(SETTLE_S, m) for m in (SETTLE_S, 0.4, 0.5, 0.6, 0.8, 1.0, None)]


def transients(seed: int, warm_start: str, oracle: str) -> list[np.ndarray]:
    """``s/τ`` (FOLLOW samples, channels) after each warm start of one fault-free run."""
    from dfim_fdi.registration import DfimAdapter
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters

    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")))
    mon = app.monitor
    ts = mon.sample_time
    n = int(round(RUN_S / ts))
    b = DfimAdapter(seed, "monitoring", None, None).next_block(n)
    t, U, Y = b["t"], b["u"] * app.u_map.scales, b["y"] * app.y_map.scales
    follow = int(round(FOLLOW_S / ts))
    starts = np.arange(int(round(FIRST_S / ts)), int(round(LAST_S / ts)) + 1, int(round(EVERY_S / ts)))
    configured = mon.observer.warm_start
    out = []
    mon.reset(U[0], Y[0])
    done = 0
    for k0 in starts.tolist():
        if oracle != "none":
            # the uninterrupted run's state at k0
            mon.run_batch(t[done:k0], U[done:k0], Y[done:k0])
            done = k0
            state = mon.get_state()
        mon.observer.warm_start = warm_start
        mon.reset(U[k0], Y[k0])
        mon.observer.warm_start = configured
        if oracle in ("observer", "both"):
            mon.observer.set_state(state["observer"])
        if oracle in ("threshold", "both"):
            ev = mon.evaluator.get_state()
            mon.evaluator.set_state(dict(ev, threshold=state["evaluator"]["threshold"]))
        o = mon.run_batch(t[k0:k0 + follow], U[k0:k0 + follow], Y[k0:k0 + follow])
        out.append(np.asarray(o.evaluation, float) / np.asarray(o.threshold, float))
        if oracle != "none":
            mon.set_state(state)
    release = np.broadcast_to(np.asarray(mon.evaluator.decision.release, float), (3,))
    return out, release, ts


def hold_end(r: np.ndarray, release: np.ndarray, ts: float, settle_s: float, max_s: float | None) -> np.ndarray:
    """Per channel, the first sample index past the hold (the rule of the module docstring)."""
    k_settle = int(round(settle_s / ts))
    k_max = r.shape[0] if max_s is None else int(round(max_s / ts))
    ends = np.empty(r.shape[1], np.int64)
    for j in range(r.shape[1]):
        below = np.flatnonzero(r[k_settle:, j] <= release[j])
        ends[j] = min(k_max, k_settle + (int(below[0]) if below.size else r.shape[0]))
    return ends


def through_core(seed: int, settle_max_s: float) -> tuple[int, int, int]:
    """The rule as the observer core applies it: the same warm starts, each one a
    re-initialisation after a gap of 5 s of stamps, through :class:`ObserverCore`
    (statuses as published).  Returns (warm starts, those with a published ERROR, ERROR
    statuses)."""
    from dfim_fdi.registration import DfimAdapter
    from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
    from fdi_monitor.pipeline.status import ERROR

    params = dict(preset_parameters("dfim"), settle_max_s=settle_max_s)
    app = ObserverApp(ObserverConfig.from_params(params))
    ts = app.monitor.sample_time
    n = int(round(RUN_S / ts))
    b = DfimAdapter(seed, "monitoring", None, None).next_block(n)
    t = np.round(b["t"] * 1e9).astype(np.int64)
    U, Y = b["u"] * app.u_map.scales, b["y"] * app.y_map.scales
    follow = int(round(FOLLOW_S / ts))
    starts = np.arange(int(round(FIRST_S / ts)), int(round(LAST_S / ts)) + 1, int(round(EVERY_S / ts)))
    offset, bad, errors = 0, 0, 0
    for k0 in starts.tolist():
        sel = slice(k0, k0 + follow)
        run = app.core.process_columns(t[sel] + offset, U[sel], Y[sel])
        n_err = sum(r.level == ERROR for _, _, recs in run.statuses for r in recs)
        bad += n_err > 0
        errors += n_err
        offset += int(round((FOLLOW_S + 5.0) * 1e9))
    return len(starts), bad, errors


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("which", choices=("design", "score"))
    ap.add_argument("--warm-start", default="steady_state", choices=("steady_state", "output"))
    ap.add_argument("--oracle", default="none", choices=("none", "observer", "threshold", "both"))
    ap.add_argument("--seeds", type=int, nargs="*", help="instead of the design/score seeds")
    ap.add_argument("--through-core", type=float, nargs="*", metavar="SETTLE_MAX_S",
                    help="instead: the warm starts through the observer core with these settle_max_s")
    a = ap.parse_args()
    seeds = a.seeds or (DESIGN_SEEDS if a.which == "design" else SCORE_SEEDS)
    if a.through_core is not None:
        for m in a.through_core or [SETTLE_S, 0.5]:
            res = np.array([through_core(seed, m) for seed in seeds])
            print(f"{a.which} seeds {seeds[0]}-{seeds[-1]}, through the observer core, settle_s {SETTLE_S} s, "
                  f"settle_max_s {m} s: {res[:, 0].sum()} warm starts, {res[:, 1].sum()} with a published ERROR "
                  f"({res[:, 2].sum()} ERROR statuses)")
        return
    peaks, last_over, total = [], [], 0
    false = {rule: 0 for rule in RULES}
    false_starts = {rule: set() for rule in RULES}
    beyond = {rule: [] for rule in RULES}
    for seed in seeds:
        runs, release, ts = transients(seed, a.warm_start, a.oracle)
        for i, r in enumerate(runs):
            total += 1
            peaks.append(r.max())
            over = np.flatnonzero((r > 1.0).any(axis=1))
            last_over.append((over[-1] + 1) * ts if over.size else 0.0)
            for rule in RULES:
                ends = hold_end(r, release, ts, *rule)
                beyond[rule].append((ends.max() * ts) - rule[0])
                bad = [j for j in range(r.shape[1]) if (r[ends[j]:, j] > 1.0).any()]
                if bad:
                    false[rule] += 1
                    false_starts[rule].add((seed, i))
        print(f"seed {seed}: {len(runs)} warm starts, peak s/τ {max(x.max() for x in runs):.2f}", file=sys.stderr)
    peaks, last_over = np.array(peaks), np.array(last_over)
    print(f"{a.which} seeds {seeds[0]}-{seeds[-1]}, warm start {a.warm_start}, oracle {a.oracle}: {total} warm starts")
    print(f"peak s/τ: median {np.median(peaks):.2f}, 95 % {np.quantile(peaks, 0.95):.2f}, max {peaks.max():.2f}; "
          f"warm starts with s/τ > 1 at all: {(peaks > 1).sum()}")
    print(f"last s/τ > 1 after the warm start: 95 % {np.quantile(last_over, 0.95):.3f} s, max {last_over.max():.3f} s; "
          f"beyond {SETTLE_S} s: {(last_over > SETTLE_S).sum()}")
    print("rule (settle_s, settle_max_s) | warm starts with a false ERROR | hold beyond settle_s: 95 %, max")
    for rule in RULES:
        b = np.array(beyond[rule])
        print(f"  {rule[0]:.1f} s, {'unbounded' if rule[1] is None else f'{rule[1]:.1f} s':>10} | "
              f"{false[rule]:4d} | {np.quantile(b, 0.95):.3f} s, {b.max():.3f} s")


if __name__ == "__main__":
    main()
