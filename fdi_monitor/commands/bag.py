"""``fdi-monitor bag-info BAG`` and ``fdi-monitor bag-recover BAG``.

A mistake (a path that is not a bag, a file that is not MCAP, an output that exists) is
reported in one line on stderr with exit code 2 by :mod:`fdi_monitor.cli`; ``--debug`` or
``FDI_MONITOR_DEBUG=1`` shows the traceback instead.
"""
from __future__ import annotations

import argparse
import json
import time

INFO_DESCRIPTION = """\
Show what a bag holds: its files, whether it is complete (a killed recording is read up to
its last complete chunk), chunk compression, start and end time, duration, and per topic
the message count, type and offered QoS.  BAG is a bag directory (metadata.yaml and .mcap
files) or a bare .mcap file.
"""

RECOVER_DESCRIPTION = """\
Make a killed recording a complete bag again.  A recorder stopped by SIGKILL (or a crash)
leaves an .mcap file without summary and footer, and no metadata.yaml.  bag-recover keeps
every message of every complete chunk, rewrites the file with the same schemas, channels
(QoS, type hash), time stamps and compression, adds the summary and footer, and writes
metadata.yaml, so that ros2 bag, rosbags and the mcap tools read it.  In place by default
(the torn file is kept as <file>.truncated), or into a new bag with --output.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bag-info", help="topics, counts, times and QoS of a bag",
                              description=INFO_DESCRIPTION)
    p.add_argument("bag", help="bag directory or .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_info)

    p = subparsers.add_parser("bag-recover",
                              help="make a killed recording a complete bag again",
                              description=RECOVER_DESCRIPTION)
    p.add_argument("bag", help="bag directory or .mcap file (torn by SIGKILL)")
    p.add_argument("--output", "-o", default=None,
                   help="write the recovered bag here (must not exist) instead of in place")
    p.add_argument("--no-backup", action="store_true",
                   help="in place: delete the torn file instead of keeping <file>.truncated")
    p.set_defaults(func=_recover)


def _utc(ns: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(ns // 1_000_000_000)) + \
        f".{ns % 1_000_000_000 // 1_000_000:03d} UTC"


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
        "start_ns": r.start_ns,
        "end_ns": r.end_ns,
        "duration_s": r.duration_ns / 1e9,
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
    lines = [f"bag:          {out['path']}",
             f"files:        {', '.join(out['files'])}"]
    if out["complete"]:
        lines.append("complete:     yes")
    else:
        lines.append("complete:     no: " + r.truncation_message())
        lines += [f"  scan of {f} stopped: {why}" for f, why in out["scan_stop"].items()]
    lines.append(f"compression:  {out['compression']} (per chunk)")
    if r.message_count:
        lines += [f"start:        {_utc(r.start_ns)}  ({r.start_ns} ns)",
                  f"end:          {_utc(r.end_ns)}  ({r.end_ns} ns)",
                  f"duration:     {out['duration_s']:.3f} s"]
    lines.append(f"messages:     {out['message_count']}")
    width = max([len(n) for n in out["topics"]] + [5])
    for name, t in out["topics"].items():
        q = t["offered_qos_profiles"]
        qs = ", ".join(f"{p['reliability']}/{p['durability']}/{p['history']}:{p['depth']}"
                       for p in q) or "-"
        lines.append(f"  {name:<{width}}  {t['count']:>9}  {t['type']}  [{qs}]")
    for line in lines:
        print(line)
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
