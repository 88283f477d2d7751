"""``fdi-monitor validate --monitor MONITOR.yaml --bags BAG... --inject
CHANNEL:step|ramp|sine|pulse:AMPLITUDE[:START:END]... [--report R.json] [--plots DIR]``.

Adds sensor faults to recorded fault-free data and runs the monitor: detection delay, false
alarms, isolation, fault estimate against the injected fault, and the minimal detectable step
per channel (fdi_monitor.workflow.validate).  Limitation, stated in the report too: in
closed loop a real sensor fault also reaches the controller, which offline injection does not
reproduce.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("validate", help="inject sensor faults into recorded bags and score the monitor",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--monitor", required=True, type=Path, help="monitor file (from calibrate)")
    p.add_argument("--bags", required=True, nargs="+", help="fault-free bags to inject into")
    p.add_argument("--inject", required=True, nargs="+", metavar="CHANNEL:KIND:AMPLITUDE[:START:END]",
                   help="faults added together to every bag (START/END in s from the first sample; default 10:20)")
    p.add_argument("--report", type=Path, default=None, help="JSON report (default: validation.json)")
    p.add_argument("--plots", type=Path, default=None, help="directory for PNG figures")
    p.add_argument("--no-mdf", action="store_true", help="skip the minimal-detectable-fault search")
    p.set_defaults(func=_run)


def _run(a) -> int:
    import sys

    from fdi_monitor.workflow.identify import WorkflowError, write_report
    from fdi_monitor.workflow.validate import make_plots, parse_injection, validate_from_bags

    try:
        injections = [parse_injection(s) for s in a.inject]
        report, runs, channels = validate_from_bags(a.monitor, a.bags, injections, mdf=not a.no_mdf,
                                                    progress=lambda m: print(f"  {m}", file=sys.stderr))
    except (WorkflowError, ValueError, OSError) as exc:
        print(f"fdi-monitor validate: {exc}", file=sys.stderr)
        return 2
    if a.plots:
        report["plots"] = [str(p) for p in make_plots(runs, channels, a.plots)]
    path = write_report(report, a.report or Path("validation.json"))
    s = report["summary"]
    print(f"{s['runs']} bag(s); false alarms {s['false_alarms']} in {s['false_alarm_hours']:.3g} h")
    for inj, det, iso, d in zip(report["injections"], s["detected"], s["isolated"], s["delay_s"]):
        delay = "-" if d["mean"] is None else f"{d['mean']:.3g} s (max {d['max']:.3g} s)"
        print(f"  {inj['channel']} {inj['kind']} {inj['amplitude']:g} [{inj['start']:g}, {inj['end']:g}] s: "
              f"detected {det}/{s['runs']}, isolated {iso}/{s['runs']}, delay {delay}")
    for ch, m in (report.get("minimal_detectable_step") or {}).items():
        text = "none found" if m is None else f"{m['amplitude']:.4g}"
        print(f"  minimal detectable step {ch}: {text}")
    print(f"  note: {report['limitation']}")
    print(f"report: {path}")
    return 0
