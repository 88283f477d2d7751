"""``fdi-monitor calibrate --model MODEL.yaml --gains GAINS.yaml --bags BAG... --far PER_HOUR
--out MONITOR.yaml [--report REPORT.json] [--tau 0.1]``.

Thresholds of the PI-multiobserver monitor from fault-free bags for a target false-alarm
rate (alarms per hour), extrapolated by a Gumbel fit of block maxima and checked by
leave-one-bag-out cross-validation (achieved rate and its exact Poisson 95 % interval in the
report).  The bags are read with the signal mapping recorded in the model by
``fdi-monitor identify bag`` (fdi_monitor.workflow.calibrate).
"""
from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="thresholds from fault-free bags for a false-alarm rate",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, type=Path, help="multi-model YAML (from identify bag)")
    p.add_argument("--gains", required=True, type=Path, help="gains YAML (from design pi)")
    p.add_argument("--bags", required=True, nargs="+", help="fault-free bags")
    p.add_argument("--far", required=True, type=float, help="target false-alarm rate, alarms per hour")
    p.add_argument("--out", required=True, type=Path, help="monitor file to write")
    p.add_argument("--report", type=Path, default=None, help="JSON report (default: OUT with .json)")
    p.add_argument("--tau", type=float, default=0.1, help="low pass of the fault signal, s (0.1)")
    p.add_argument("--skip", type=float, default=1.0, help="warm-up excluded at the start of each bag, s (1)")
    p.add_argument("--block", type=float, default=10.0, help="block length of the tail fit, s (10)")
    p.set_defaults(func=_run)


def _run(a) -> int:
    import sys

    from fdi_monitor.plaindata import write_yaml
    from fdi_monitor.workflow.calibrate import calibrate_from_bags
    from fdi_monitor.workflow.identify import WorkflowError, write_report

    try:
        out = calibrate_from_bags(a.model, a.gains, a.bags, a.far, a.out, tau=a.tau, skip_s=a.skip,
                                  block_s=a.block, progress=lambda m: print(f"  {m}", file=sys.stderr))
    except (WorkflowError, ValueError, OSError) as exc:
        print(f"fdi-monitor calibrate: {exc}", file=sys.stderr)
        return 2
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_yaml(a.out, out.document, f"Monitor calibrated by fdi-monitor calibrate for {a.far:g} alarms/hour "
                                    f"on {len(a.bags)} fault-free bag(s)")
    report_path = a.report or a.out.with_suffix(".json")
    write_report(out.report, report_path)
    ach = out.report["cross_validation"]["achieved"]
    print(f"monitor: {a.out}; thresholds {[float(f'{h:.4g}') for h in out.thresholds]}")
    if "rate_per_hour" in ach:
        lo, hi = ach["ci95_per_hour"]
        print(f"  held-out (leave one bag out): {ach['alarms']} alarm(s) in {ach['hours']:.3g} h = "
              f"{ach['rate_per_hour']:.3g}/h, 95 % interval [{lo:.3g}, {hi:.3g}]/h (target {a.far:g}/h)")
    else:
        print(f"  {ach['note']}")
    print(f"report: {report_path}")
    return 0
