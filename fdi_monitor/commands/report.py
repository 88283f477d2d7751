"""``fdi-monitor report BAG --out DIR``: PNG figures (outputs vs estimates, fault estimates vs
truth, residuals vs thresholds, flags timeline), ``report.md`` and ``summary.json``."""
from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="figures and a markdown summary of a bag",
                              description=__doc__)
    p.add_argument("bag", help="recorded bag with the simulator's truth topics")
    from fdi_monitor.plants import plant_names

    p.add_argument("--plant", choices=plant_names(), required=True,
                   help="registered plant the bag was recorded from; its presets give the topics, "
                        "fields and units")
    p.add_argument("--outputs", default=None, help="bag with the observer outputs (default: BAG)")
    p.add_argument("--out", required=True, help="directory for report.md, summary.json, *.png")
    p.add_argument("--grace", type=float, default=5.0, help="see `fdi-monitor evaluate` (default 5)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fdi_monitor.commands._checks import check_bag_for_evaluation
    from fdi_monitor.report import write_report

    check_bag_for_evaluation(args.bag, args.plant, args.outputs)
    path = write_report(args.bag, args.out, args.plant, args.outputs, grace_s=args.grace)
    print(f"wrote {path}")
    return 0
