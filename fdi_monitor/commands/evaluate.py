"""``fdi-monitor evaluate BAG``: per-channel detection delay, false alarms, missed detections,
isolation accuracy and fault-estimate NRMSE of a monitored run, from its truth topics.

The observer's outputs are read from the same bag (a live recording) or from
``--outputs`` (a replay's output bag).  See :mod:`fdi_monitor.report`.
"""
from __future__ import annotations

import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="detection/isolation/estimation metrics of a bag",
                              description=__doc__)
    p.add_argument("bag", help="recorded bag with the simulator's truth topics")
    from fdi_monitor.plants import plant_names

    p.add_argument("--plant", choices=plant_names(), required=True,
                   help="registered plant the bag was recorded from; its presets give the topics, "
                        "fields and units")
    p.add_argument("--outputs", default=None, help="bag with the observer outputs (default: BAG)")
    p.add_argument("--grace", type=float, default=5.0,
                   help="seconds after a fault ends during which detections still count and "
                        "flags are not false alarms (default 5)")
    p.add_argument("--json", default=None, help="also write the summary to this JSON file")
    p.set_defaults(func=run)


def run(args) -> int:
    from fdi_monitor.commands._checks import check_bag_for_evaluation
    from fdi_monitor.report import evaluate_bag, summary_table

    check_bag_for_evaluation(args.bag, args.plant, args.outputs)
    summary = evaluate_bag(args.bag, args.plant, args.outputs, grace_s=args.grace)
    print(summary_table(summary, markdown=False))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0
