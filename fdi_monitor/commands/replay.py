"""``fdi-monitor replay BAG``: offline, deterministic replay of a recorded bag through the
observer core (batch path), writing an output bag with the observer's topics.

See :mod:`fdi_monitor.replay`; live and replay agree sample for sample.
"""
from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="replay a bag offline through the observer core",
                              description=__doc__)
    p.add_argument("bag", help="recorded bag (directory or .mcap) with the observer's input topics")
    from fdi_monitor.plants import plant_names

    p.add_argument("--plant", choices=plant_names(), default=None,
                   help="registered plant whose observer preset gives topics, fields, units "
                        "(default: the generic parameters, e.g. from --params-file)")
    p.add_argument("--config", default=None,
                   help="monitor file (default: the preset's monitor_file parameter)")
    p.add_argument("--params-file", default=None,
                   help="ROS 2 parameters file; the <plant>_observer entry is applied")
    p.add_argument("--out", required=True, help="output bag directory (must not exist)")
    p.add_argument("--json", action="store_true", help="print the counters as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from fdi_monitor.replay import replay_bag

    res = replay_bag(args.bag, args.out, preset=args.plant, params_file=args.params_file,
                     monitor_file=args.config)
    info = {"out": str(res.out_path), "samples": int(res.t_ns.size),
            "diagnostics": len(res.diagnostics), "counters": res.counts}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        c = res.counts
        print(f"replayed {c['received']} samples: {c['accepted']} accepted, {c['rejected']} rejected, "
              f"{c['gap']} gaps, {c['reinitialised']} re-initialisations -> {res.out_path}")
    return 0
