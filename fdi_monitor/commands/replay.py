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
    p.add_argument("--out", required=True, help="output bag directory (must not exist, unless --force)")
    p.add_argument("--force", action="store_true", help="replace an existing output bag")
    p.add_argument("--json", action="store_true", help="print the counters as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys
    import time

    from fdi_monitor.commands._checks import check_plant_topics, claim_output, warn_if_truncated
    from fdi_monitor.replay import replay_bag
    from fdi_monitor.resources import user_file

    reader = warn_if_truncated(args.bag)
    check_plant_topics(reader.topics, args.plant, args.bag)
    config = str(user_file(args.config, "--config")) if args.config else None
    params_file = str(user_file(args.params_file, "--params-file")) if args.params_file else None
    claim_output(args.out, args.force)
    t0 = time.monotonic()
    print(f"replaying {reader.message_count} messages ({reader.duration_ns / 1e9:.1f} s) of "
          f"{args.bag} ...", file=sys.stderr, flush=True)
    res = replay_bag(args.bag, args.out, preset=args.plant, params_file=params_file,
                     monitor_file=config,
                     progress=lambda line: print(f"  {line}", file=sys.stderr, flush=True))
    wall = time.monotonic() - t0
    info = {"out": str(res.out_path), "samples": int(res.t_ns.size),
            "diagnostics": len(res.diagnostics), "counters": res.counts,
            "truncated_input": bool(reader.truncated), "wall_s": round(wall, 3)}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        c = res.counts
        print(f"replayed {c['received']} samples in {wall:.1f} s: {c['accepted']} accepted, "
              f"{c['rejected']} rejected, {c['gap']} gaps, {c['reinitialised']} "
              f"re-initialisations -> {res.out_path}"
              + (" (input bag truncated: see the warning above)" if reader.truncated else ""))
    return 0
