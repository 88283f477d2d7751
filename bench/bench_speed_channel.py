"""The DFIM speed channel: the shipped monitor and the Kalman-filter speed channel side by side.

    .venv/bin/python bench/bench_speed_channel.py [--quick] [--mdf speed,i_rd,i_rq]
        [--monitor config/dfim_monitor.yaml] [--candidate config/dfim_monitor_speed_kf.yaml]

Both monitor files on the same simulated records, all held out from every design choice
(docs/speed_channel.md):

* fault-free: seeds 200–204 and 920–929, 15 × 120 s = 30 min (``--quick``: 200–202, 6 min):
  ERROR episodes per channel and the largest statistic / threshold;
* the reproduction's fault sinusoids of docs/method.md §4.8 (docs/seed000.md; speed 20 rpm at 0.05 Hz) on seeds
  300–302, one sensor at a time and all three together: the largest delay per channel and the
  false or cross-flag episodes;
* large current-sensor steps (i_rd 3 A, i_rq 1 A, the demo's sizes) on seeds 2120–2129
  (``--quick``: 2120–2122): speed ERROR episodes (cross flags) and the stepped channel's delay;
* fault-free with the sensor noise doubled on seeds 2120–2129 (10 × 20 s; ``--quick``:
  2120–2122; the noise-adaptive threshold's design used 2020–2029): ERROR episodes per
  channel, the speed channel's WARN time and its largest statistic / threshold;
* the minimal detectable §4.8 amplitude of the ``--mdf`` channels (bisection in log amplitude,
  detected in all three realisations within one period, as ``dfim_fdi.robustness``);
* the field-robustness conditions of :mod:`dfim_fdi.robustness` on its scoring seeds (710, 711;
  ``--quick``: 710 and the short matrix): delay, ERROR episodes per fault, cross flags and the
  NRMSE of the reported estimate.

The targets of the speed channel are printed as PASS/FAIL: minimal detectable speed fault
≤ 0.15 rpm with 0 held-out false alarms, §4.8 speed-sinusoid delay ≤ 0.12 s (alone and with all faults),
0 cross flags, current channels no worse than the shipped monitor's.  Nothing is timed.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HELDOUT_FREE_SEEDS = (200, 201, 202, 203, 204) + tuple(range(920, 930))
# large current-sensor steps (the demo's sizes: i_rd 3 A, i_rq 1 A), held out from the design
# seeds 2020–2029 of dfim_fdi.speed_channel's leak compensation
HELDOUT_LEAK_SEEDS = tuple(range(2120, 2130))
LARGE_CURRENT_STEPS = ((1, 3.0), (2, 1.0))


def _fault_free(monitors, seeds, processes):
    from dfim_fdi import monitor_design as md
    from dfim_fdi import robustness as rb
    from fdi_monitor import metrics

    runs = md.simulate_many([{"seed": s, "duration": md.RUN_DURATION} for s in seeds], processes)
    res = {}
    for name, mon in monitors.items():
        episodes, worst = np.zeros(3, dtype=int), np.zeros(3)
        for r in runs:
            out = rb.monitor_run(mon, r)
            k = r["t"] >= rb.SKIP
            episodes += metrics.alarm_episodes(out["detected"][k])
            mon.reset(r["u"][0], r["y"][0])
            sig = np.asarray(getattr(mon.observer.run_batch(r["u"], r["y"]), mon.source))
            ev = mon.evaluator.batch(sig, r["u"])
            worst = np.maximum(worst, np.max(np.asarray(ev.evaluation)[k] / np.asarray(ev.threshold)[k], axis=0))
        res[name] = {"episodes": episodes.tolist(), "worst_ratio": worst.tolist()}
    return res, len(runs) * md.RUN_DURATION / 60.0


def _b10(monitors, processes):
    from dfim_fdi import monitor_design as md
    from dfim_fdi import robustness as rb
    from fdi_monitor import metrics

    res = {name: {} for name in monitors}
    for case, on in (("speed", (1, 0, 0)), ("i_rd", (0, 1, 0)), ("i_rq", (0, 0, 1)), ("all", (1, 1, 1))):
        runs = md.simulate_many([{"seed": s, "duration": 40.0, "faults": md.sinusoid_faults(on=tuple(bool(x) for x in on))}
                                 for s in md.FAULT_SEEDS], processes)
        for name, mon in monitors.items():
            delays, other = [], 0
            for r in runs:
                D = rb.monitor_run(mon, r)["detected"]
                delays.append([metrics.detection_delay(r["t"], D[:, j], md.ONSET) if on[j] else math.nan
                               for j in range(3)])
                v = r["t"] >= rb.SKIP
                other += int(metrics.false_alarms(r["t"][v], D[v], (r["faults"] != 0)[v],
                                                  grace=rb.GRACE)["episodes"].sum())
            d = np.array(delays)
            res[name][case] = {"delay_max_s": [None if np.isnan(d[:, j]).all() else float(np.nanmax(d[:, j]))
                                               for j in range(3)], "false_or_cross": other}
    return res


def _large_current_steps(monitors, seeds, processes):
    """Speed ERROR episodes (cross flags) and the stepped channel's delay on the large current
    steps :data:`LARGE_CURRENT_STEPS` (4 s to 14 s of a 20 s run) on ``seeds``."""
    from dfim_fdi import robustness as rb
    from fdi_monitor import metrics

    res = {name: {} for name in monitors}
    for j, size in LARGE_CURRENT_STEPS:
        runs = rb.simulate_many([{"seed": int(s), "duration": rb.DURATION, "faults": rb._step(j, size)} for s in seeds],
                                processes)
        for name, mon in monitors.items():
            cross, delays = 0, []
            for r in runs:
                D = rb.monitor_run(mon, r)["detected"]
                k = r["t"] >= rb.SKIP
                cross += int(metrics.alarm_episodes(D[k])[0])
                delays.append(metrics.detection_delay(r["t"], D[:, j], rb.ONSET))
            res[name][f"{rb.CHANNELS[j]} {size:g} A"] = {"speed_episodes": cross, "delay_max_s": float(np.max(delays))}
    return res


def _noise_x2_free(monitors, seeds, processes):
    """Fault-free records with doubled sensor noise (20 s each) on ``seeds``: ERROR episodes
    per channel, speed WARN time (s) and the largest statistic / threshold per channel."""
    from dfim_fdi import robustness as rb
    from fdi_monitor import metrics

    runs = rb.simulate_many([{"seed": int(s), "duration": rb.DURATION, "noise_std": [2.0 * v for v in rb._NOISE]}
                             for s in seeds], processes)
    res = {}
    for name, mon in monitors.items():
        episodes, worst, warn_s, minutes = np.zeros(3, dtype=int), np.zeros(3), 0.0, 0.0
        for r in runs:
            out = rb.monitor_run(mon, r)
            k = r["t"] >= rb.SKIP
            episodes += metrics.alarm_episodes(out["detected"][k])
            warn_s += float(np.sum(out["level"][k, 0] == 1)) * mon.sample_time
            minutes += float(np.sum(k)) * mon.sample_time / 60.0
            mon.reset(r["u"][0], r["y"][0])
            sig = np.asarray(getattr(mon.observer.run_batch(r["u"], r["y"]), mon.source))
            ev = mon.evaluator.batch(sig, r["u"])
            worst = np.maximum(worst, np.max(np.asarray(ev.evaluation)[k] / np.asarray(ev.threshold)[k], axis=0))
        res[name] = {"episodes": episodes.tolist(), "worst_ratio": worst.tolist(), "speed_warn_s": warn_s,
                     "minutes": minutes}
    return res


def _mdf(mon, j, processes, steps):
    from dfim_fdi import monitor_design as md
    from dfim_fdi import robustness as rb
    from fdi_monitor import metrics

    lo, hi = math.log(0.002 * md.B10_AMPLITUDES[j]), math.log(0.1 * md.B10_AMPLITUDES[j])
    dur = md.ONSET + 1.0 / md.B10_FREQUENCIES[j]

    def detected_all(amp):
        amps, on = [0.0] * 3, [False] * 3
        amps[j], on[j] = amp, True
        runs = md.simulate_many([{"seed": s, "duration": dur, "faults": md.sinusoid_faults(amps, on)}
                                 for s in md.FAULT_SEEDS], processes)
        return all(not math.isnan(metrics.detection_delay(r["t"], rb.monitor_run(mon, r)["detected"][:, j], md.ONSET))
                   for r in runs)

    if not detected_all(math.exp(hi)):
        return math.inf
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if detected_all(math.exp(mid)):
            hi = mid
        else:
            lo = mid
    return math.exp(hi)


def _f(v, nd=3):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--monitor", default=str(ROOT / "config" / "dfim_monitor.yaml"))
    parser.add_argument("--candidate", default=str(ROOT / "config" / "dfim_monitor_speed_kf.yaml"))
    parser.add_argument("--quick", action="store_true", help="6 fault-free minutes, one robustness seed")
    parser.add_argument("--mdf", default="speed", help="channels whose minimal detectable fault to bisect")
    parser.add_argument("--bisection-steps", type=int, default=7)
    parser.add_argument("--processes", type=int, default=None, help="simulation processes (default ≤ 2)")
    args = parser.parse_args(argv)
    from dfim_fdi import monitor_design as md
    from dfim_fdi import robustness as rb
    from fdi_monitor.monitor import load_monitor

    t0 = time.time()
    paths = {"shipped": args.monitor, "speed_kf": args.candidate}
    monitors = {name: load_monitor(p) for name, p in paths.items()}
    names = list(monitors)
    for name, p in paths.items():
        print(f"{name:9s} {p}")
    seeds = HELDOUT_FREE_SEEDS[:3] if args.quick else HELDOUT_FREE_SEEDS
    free, minutes = _fault_free(monitors, seeds, args.processes)
    b10 = _b10(monitors, args.processes)
    large = _large_current_steps(monitors, HELDOUT_LEAK_SEEDS[:3] if args.quick else HELDOUT_LEAK_SEEDS,
                                 args.processes)
    noisy = _noise_x2_free(monitors, HELDOUT_LEAK_SEEDS[:3] if args.quick else HELDOUT_LEAK_SEEDS, args.processes)
    chans = [md.CHANNELS.index(c) for c in args.mdf.split(",") if c]
    mdf = {name: {md.CHANNELS[j]: _mdf(mon, j, args.processes, args.bisection_steps) for j in chans}
           for name, mon in monitors.items()}
    rseeds = rb.SCORING_SEEDS[:1] if args.quick else rb.SCORING_SEEDS
    conds = rb.conditions(args.quick)
    runs = rb.simulate_many([dict(c, seed=int(s)) for c in conds for s in rseeds], args.processes)
    rows = {name: rb.run_matrix(paths[name], rseeds, conds=conds, runs=runs, log=lambda *_: None) for name in names}
    summ = {name: {r["name"]: r for r in rb.summarise(rows[name])} for name in names}
    # per-channel delays of the conditions with faults on several sensors (the speed sinusoid
    # during a current step is the peer comparison of docs/detection.md)
    per_channel = {name: {} for name in names}
    for name in names:
        for r in rows[name]:
            if len(r.get("channels", [])) > 1:
                d = per_channel[name].setdefault(r["name"], {})
                for ch, v in zip(r["channels"], r["delay_s"]):
                    d[ch] = max(d.get(ch, 0.0), v) if not math.isnan(v) else math.nan

    print(f"\nheld-out fault-free, seeds {list(seeds)} ({minutes:.0f} min): ERROR episodes speed / i_rd / i_rq "
          f"(largest statistic / threshold)")
    for name in names:
        e, w = free[name]["episodes"], free[name]["worst_ratio"]
        print(f"  {name:9s} {e[0]} / {e[1]} / {e[2]}   ({w[0]:.3f} / {w[1]:.3f} / {w[2]:.3f})")
    print(f"\n§4.8 sinusoids, seeds {list(md.FAULT_SEEDS)}: largest delay speed / i_rd / i_rq (s), false or cross-flag episodes")
    for case in ("speed", "i_rd", "i_rq", "all"):
        for name in names:
            r = b10[name][case]
            print(f"  {case:6s} {name:9s} " + " / ".join(_f(d) for d in r["delay_max_s"]) + f"   {r['false_or_cross']}")
    print(f"\nlarge current steps, seeds {list(HELDOUT_LEAK_SEEDS[:3] if args.quick else HELDOUT_LEAK_SEEDS)}: "
          "speed ERROR episodes (cross flags), stepped channel's largest delay (s)")
    for case in large[names[0]]:
        for name in names:
            r = large[name][case]
            print(f"  {case:9s} {name:9s} {r['speed_episodes']}   {_f(r['delay_max_s'])}")
    print(f"\nfault-free, sensor noise x2, seeds {list(HELDOUT_LEAK_SEEDS[:3] if args.quick else HELDOUT_LEAK_SEEDS)}: "
          "ERROR episodes speed / i_rd / i_rq (per 10 min), speed WARN time, largest statistic / threshold")
    for name in names:
        r = noisy[name]
        e, w, per = r["episodes"], r["worst_ratio"], 10.0 / r["minutes"]
        print(f"  {name:9s} {e[0]} / {e[1]} / {e[2]} ({e[0] * per:.1f} / {e[1] * per:.1f} / {e[2] * per:.1f})   "
              f"WARN {r['speed_warn_s']:.1f} s of {r['minutes'] * 60:.0f} s   ({w[0]:.3f} / {w[1]:.3f} / {w[2]:.3f})")
    print(f"\nminimal detectable §4.8 amplitude ({args.bisection_steps} bisection steps, 3 of 3 realisations)")
    for name in names:
        print(f"  {name:9s} " + ", ".join(f"{c} {v:.3g} {md.UNITS[md.CHANNELS.index(c)]}" for c, v in mdf[name].items()))
    print(f"\nrobustness conditions, seeds {list(rseeds)}: delay max (s) | ERROR/fault | cross | NRMSE, "
          + " vs ".join(names))
    for c in conds:
        rows = [summ[n][c["name"]] for n in names]
        if "delay_max_s" not in rows[0]:
            print(f"  {c['name']:32s} " + "  vs  ".join(f"ERR/10min {_f(r['error_episodes_per_10min'], 2)}" for r in rows))
            continue
        print(f"  {c['name']:32s} " + "  vs  ".join(
            f"{_f(r['delay_max_s'])} | {r['error_episodes_per_fault_max']} | {r['cross_flags']} | "
            f"{_f(r['estimate_nrmse_mean'])}" for r in rows))
        if c["name"] in per_channel[names[0]]:
            print(f"  {'  delay per channel':32s} " + "  vs  ".join(
                ", ".join(f"{ch} {_f(v)}" for ch, v in per_channel[n][c["name"]].items()) for n in names))

    kf, sh = "speed_kf", "shipped"
    targets = []
    if "speed" in mdf[kf]:
        targets.append(("minimal detectable speed fault ≤ 0.15 rpm", mdf[kf]["speed"] <= 0.15,
                        f"{mdf[kf]['speed']:.3g} rpm"))
    targets.append(("0 held-out false alarms", sum(free[kf]["episodes"]) == 0, str(free[kf]["episodes"])))
    sinus = [v["speed"] for cname, v in per_channel[kf].items() if "sinusoid" in cname and "speed" in v]
    dmax = max([b10[kf]["speed"]["delay_max_s"][0], b10[kf]["all"]["delay_max_s"][0]] + sinus)
    targets.append(("speed sinusoid delay ≤ 0.12 s (§4.8 scenario alone, with all faults, during an i_rd step)",
                    dmax <= 0.12, f"{dmax:.3f} s"))
    cross = sum(b10[kf][c]["false_or_cross"] for c in b10[kf]) + sum(
        r.get("cross_flags", 0) for r in summ[kf].values() if "noise x2" not in r["name"])
    targets.append(("0 cross flags (§4.8 scenarios, robustness conditions at nominal noise)", cross == 0, str(cross)))
    big = sum(v["speed_episodes"] for v in large[kf].values())
    targets.append(("0 speed ERROR episodes on the large current steps (i_rd 3 A, i_rq 1 A)", big == 0, str(big)))
    nx2 = noisy[kf]["episodes"][0]
    targets.append(("0 speed ERROR episodes fault-free with the sensor noise doubled (held-out seeds)", nx2 == 0,
                    str(nx2)))
    worse = [f"{case} {md.CHANNELS[j]}" for case in b10[kf] for j in (1, 2)
             if b10[kf][case]["delay_max_s"][j] is not None
             and b10[kf][case]["delay_max_s"][j] > b10[sh][case]["delay_max_s"][j] + 1e-9]
    worse += [f"{c} MDF" for c in mdf[kf] if c != "speed" and mdf[kf][c] > mdf[sh][c] + 1e-12]
    targets.append(("current channels no worse than the shipped monitor", not worse, "; ".join(worse)))
    print()
    for t, ok, detail in targets:
        print(f"  [{'PASS' if ok else 'FAIL'}] {t}: {detail}")
    print(f"\n({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
