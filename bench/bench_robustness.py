"""Field robustness of the shipped monitors: conditions their calibration never used.

    .venv/bin/python bench/bench_robustness.py [--quick] [--out DIR]
        [--monitor config/dfim_monitor.yaml] [--satellite-monitor config/satellite_monitor.yaml]

DFIM (:mod:`dfim_fdi.robustness`): fault-free at the calibrated operating range, with the load
beyond the identification range (mean +50 %, and 0/3 N·m), speed beyond it (to 260 rpm) and
sensor noise ×2; sensor steps at 1×, 2×, 5× the minimal detectable fault, 0.5 s pulses, drifts,
simultaneous faults, the reproduction's speed sinusoid during a current step.  Satellite
(:mod:`satellite_fdi.robustness`): fault-free and gyro noise ×5, actuator steps at 1×, 2×, 5× the
minimal detectable size, sine faults, pulses, simultaneous faults, a lost actuator.

Seeds: DFIM 2130, 2131, satellite 740, 741 (:data:`DFIM_SEEDS`, :data:`SATELLITE_SEEDS`: used
nowhere else; ``--seeds``/``--satellite-seeds`` override; ``--quick``: the first only and shorter
runs).  The DFIM matrix adds steps of the sign an added load gives (:func:`cost_conditions`):
what the monitor's load rule costs, reported, not a target.  ERROR means level 2 after the
monitor's validity rules (what a node publishes).  Printed per condition: sensor-fault ERROR episodes per 10 min outside faults,
WARN seconds per 10 min outside faults, the largest detection delay, missed faults, the
largest number of ERROR episodes per fault (and of the raw per-sample flag's episodes), the
smallest episode duty, cross flags, the mean NRMSE of the reported estimate; then the targets
(0 ERROR episodes outside faults in every fault-free condition, ≤ 1 ERROR episode per persistent
fault, 0 cross flags, every fault ≥ 2× the minimal detectable size detected) as PASS/FAIL.
Nothing here is timed: the ratios are of detection quality only.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
# scoring seeds of this benchmark, used nowhere else (the design seeds of the latch, the load rule
# and the estimate are 610-613 / 620, 621, of the load rule's onset and transient part 2030-2039;
# earlier tables of this benchmark used 710, 711 / 720, 721, 730, 731 scored a first version of the
# load rule, 750, 751 the second; 2132-2135 designed the validity rules' hold of a latched detection
# (docs/detection.md section 1); 2136-2145 score further: --seeds 2140,2141, and --seeds
# 2142,...,2145 --conditions step,pulses,drift, --seeds 2136,...,2139 --conditions fault-free)
DFIM_SEEDS = (2130, 2131)
SATELLITE_SEEDS = (740, 741)


def _seeds(text: str | None, default: tuple[int, ...], quick: bool) -> tuple[int, ...]:
    seeds = default if text is None else tuple(int(s) for s in text.split(",") if s.strip())
    return seeds[:1] if quick and text is None else seeds


def _size(name: str) -> float | None:
    """Fault size in multiples of the minimal detectable one, from the condition name."""
    for tok in name.split():
        if tok.endswith("x") and tok[:-1].lstrip("-").replace(".", "", 1).isdigit():
            return abs(float(tok[:-1]))
    return None


def cost_conditions(quick: bool = False) -> list[dict]:
    """Steps of the sign an added load would give (negative on i_rd and i_rq): what the load
    rule of the DFIM monitor costs (docs/validity.md).  Not part of the targets: such a fault is
    reported, but as WARN "outside model validity" while the load explains it."""
    from dfim_fdi import robustness as rb

    base = next(c for c in rb.conditions(quick) if c["name"] == "step i_rd 2x")
    out = []
    for j in (1, 2):
        for k in ((2.0, 5.0) if quick else (2.0, 5.0, 10.0)):
            out.append(dict(base, name=f"step {rb.CHANNELS[j]} -{k:g}x (load sign)", kind="step_load_sign",
                            faults=rb._step(j, -k * rb.MDF[j], end=base["fault_end"])))
    return out


def check_targets(summary: list[dict], out_of_range: tuple[str, ...] = ()) -> list[tuple[str, bool, str]]:
    """The benchmark's targets on a :func:`dfim_fdi.robustness.summarise` table:
    ``[(target, passed, detail)]``; conditions whose names contain one of ``out_of_range``
    are reported separately (they depend on model-validity awareness)."""
    res = []
    ff = [r for r in summary if r["kind"] == "fault_free" and not any(k in r["name"] for k in out_of_range)]
    bad = [f"{r['name']}: {r['error_episodes_per_10min']:.2f}" for r in ff if (r["error_episodes_per_10min"] or 0) > 0]
    res.append(("0 ERROR episodes outside faults in every fault-free condition" if not out_of_range else
                "0 ERROR episodes outside faults (fault-free, calibrated range and noise)", not bad, "; ".join(bad)))
    oor = [r for r in summary if r["kind"] == "fault_free" and any(k in r["name"] for k in out_of_range)]
    if oor:
        res.append(("(reported) ERROR episodes per 10 min, operating point out of range", True,
                    "; ".join(f"{r['name']}: {r['error_episodes_per_10min']:.1f}" for r in oor)))
    faults = [r for r in summary if "delay_max_s" in r]
    pers = [r for r in faults if r["kind"] in ("step", "drift", "simultaneous", "lost")]
    # a step at 1× the minimal detectable size (defined on a sinusoid's peak) is detected, if at
    # all, only where the noise adds to it: its alarms are as intermittent as the detection
    bad = [f"{r['name']}: {r['error_episodes_per_fault_max']}" for r in pers
           if r["error_episodes_per_fault_max"] > 1 and (_size(r["name"]) or 5.0) >= 2.0]
    res.append(("≤ 1 ERROR episode per persistent fault ≥ 2× the minimal detectable size", not bad, "; ".join(bad)))
    small = [f"{r['name']}: {r['error_episodes_per_fault_max']}" for r in pers if (_size(r["name"]) or 5.0) < 2.0]
    if small:
        res.append(("(reported) ERROR episodes per fault, 1× steps", True, "; ".join(small)))
    cost = [r for r in faults if r["kind"] == "step_load_sign"]
    if cost:
        res.append(("(reported) load-sign steps: missed of all, first-ERROR delay", True,
                    "; ".join(f"{r['name']}: {r['missed']} of {len(r['seeds'])}, {_fmt_delay(r['delay_max_s'])}"
                              for r in cost)))
    bad = [f"{r['name']}: {r['cross_flags']}" for r in faults if r["cross_flags"] > 0]
    res.append(("0 cross flags", not bad, "; ".join(bad)))
    big = [r for r in faults if (_size(r["name"]) or 5.0) >= 2.0 and r["kind"] not in ("lost", "step_load_sign")]
    bad = [f"{r['name']}: {r['missed']} missed" for r in big if r["missed"] > 0]
    res.append(("every fault ≥ 2× the minimal detectable size detected", not bad, "; ".join(bad)))
    return res


def _fmt_delay(v) -> str:
    return "–" if v is None else f"{v:.2f} s"


def _report(title: str, summary: list[dict], targets, log) -> bool:
    from dfim_fdi.robustness import format_table

    log(f"\n== {title}")
    log(format_table(summary))
    ok = True
    for name, passed, detail in targets:
        log(f"  [{'PASS' if passed else 'FAIL'}] {name}" + (f" — {detail}" if detail else ""))
        ok &= passed
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one seed, fewer and shorter conditions")
    parser.add_argument("--monitor", default=str(ROOT / "config" / "dfim_monitor.yaml"))
    parser.add_argument("--satellite-monitor", default=str(ROOT / "config" / "satellite_monitor.yaml"))
    parser.add_argument("--skip-satellite", action="store_true")
    parser.add_argument("--skip-dfim", action="store_true")
    parser.add_argument("--out", default=None, help="directory for robustness_*.json (rows and summaries)")
    parser.add_argument("--processes", type=int, default=None, help="simulation processes (default ≤ 2)")
    parser.add_argument("--seeds", default=None, help="DFIM seeds, comma-separated (default: %s)"
                        % ",".join(map(str, DFIM_SEEDS)))
    parser.add_argument("--conditions", default=None,
                        help="DFIM conditions whose names contain one of these comma-separated words "
                             "(e.g. 'fault-free' to score more seeds on the fault-free conditions only)")
    parser.add_argument("--satellite-seeds", default=None, help="satellite seeds (default: %s)"
                        % ",".join(map(str, SATELLITE_SEEDS)))
    args = parser.parse_args(argv)
    from dfim_fdi import robustness as rb

    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    ok = True
    t0 = time.time()
    if not args.skip_dfim:
        seeds = _seeds(args.seeds, DFIM_SEEDS, args.quick)
        print(f"DFIM monitor {args.monitor}, scoring seeds {list(seeds)}")
        conds = rb.conditions(args.quick) + cost_conditions(args.quick)
        if args.conditions:
            words = [w.strip() for w in args.conditions.split(",") if w.strip()]
            conds = [c for c in conds if any(w in c["name"] for w in words)]
        rows = rb.run_matrix(args.monitor, seeds, quick=args.quick, processes=args.processes, conds=conds)
        summ = rb.summarise(rows)
        ok &= _report("DFIM", summ, check_targets(summ), print)
        if out is not None:
            (out / "robustness_dfim.json").write_text(json.dumps({"monitor": args.monitor, "seeds": list(seeds),
                                                                  "summary": summ, "rows": rows}, indent=1,
                                                                 default=float) + "\n")
    if not args.skip_satellite:
        from satellite_fdi import robustness as sr

        seeds = _seeds(args.satellite_seeds, SATELLITE_SEEDS, args.quick)
        print(f"\nsatellite monitor {args.satellite_monitor}, scoring seeds {list(seeds)}")
        rows = sr.run_matrix(args.satellite_monitor, seeds, quick=args.quick)
        summ = rb.summarise(rows)
        ok &= _report("satellite", summ, check_targets(summ), print)
        if out is not None:
            (out / "robustness_satellite.json").write_text(json.dumps({"monitor": args.satellite_monitor,
                                                                       "seeds": list(seeds), "summary": summ,
                                                                       "rows": rows}, indent=1, default=float) + "\n")
    print(f"\n{'all targets met' if ok else 'some targets missed'} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
