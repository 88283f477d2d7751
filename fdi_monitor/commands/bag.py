"""``fdi-monitor bag-info BAG`` and ``fdi-monitor bag-recover BAG``.

``bag-info`` prints the topics, types, QoS and message counts of a bag (directory or bare
``.mcap``), saying whether the file was complete or had to be scanned (killed recording).
``bag-recover`` rewrites a killed recording into a complete bag (summary, footer,
``metadata.yaml``); see ``docs/recorder.md``.
"""
from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bag-info", help="topics, types, QoS and counts of a bag",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="bag directory or .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_info)

    p = subparsers.add_parser("bag-recover",
                              help="make a killed recording a complete bag again",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="bag directory or .mcap file (torn by SIGKILL)")
    p.add_argument("--output", "-o", default=None,
                   help="write the recovered bag here instead of in place")
    p.add_argument("--no-backup", action="store_true",
                   help="in place: delete the torn file instead of keeping <file>.truncated")
    p.set_defaults(func=_recover)


def _info(args: argparse.Namespace) -> int:
    from fdi_monitor.bag import BagReader

    r = BagReader(args.bag)
    out = {
        "path": str(r.path),
        "files": [str(f) for f in r.files],
        "complete": not r.truncated,
        "scan_stop": {str(k): v for k, v in r.scan_stop.items()},
        "compression": r.compression or "none",
        "message_count": r.message_count,
        "topics": {name: {"type": t.type, "count": t.message_count,
                          "serialization_format": t.serialization_format,
                          "type_description_hash": t.type_description_hash,
                          "offered_qos_profiles": [q.to_rosbag2() for q in
                                                   t.offered_qos_profiles]}
                   for name, t in sorted(r.topics.items())},
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"bag:          {out['path']}")
    print(f"files:        {', '.join(out['files'])}")
    print(f"complete:     {'yes' if out['complete'] else 'no (scanned up to the last complete chunk; run fdi-monitor bag-recover)'}")
    for f, why in out["scan_stop"].items():
        print(f"  scan of {f} stopped: {why}")
    print(f"compression:  {out['compression']} (per chunk)")
    print(f"messages:     {out['message_count']}")
    width = max([len(n) for n in out["topics"]] + [5])
    for name, t in out["topics"].items():
        q = t["offered_qos_profiles"]
        qs = ", ".join(f"{p['reliability']}/{p['durability']}/{p['history']}:{p['depth']}"
                       for p in q) or "-"
        print(f"  {name:<{width}}  {t['count']:>9}  {t['type']}  [{qs}]")
    return 0


def _recover(args: argparse.Namespace) -> int:
    from fdi_monitor.bag import recover_bag

    report = recover_bag(args.bag, args.output, backup=not args.no_backup)
    if not report.recovered_files:
        print(f"{args.bag}: nothing to recover (all files complete)")
        return 0
    for f in report.recovered_files:
        print(f"recovered {f}: {report.stop_reasons.get(f, '')}")
    print(f"{report.messages} messages in {report.chunks} complete chunks kept, "
          f"{report.lost_bytes} bytes of torn tail dropped -> {report.output}")
    return 0
