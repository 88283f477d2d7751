"""``fdi-monitor smoke``: talker and listener as two OS processes over DDS on loopback.

Prints what arrived and exits 0 only if every message arrived, in order, with the values
sent (the listener checks them against :func:`fdi_monitor.nodes.smoke.expected_values`).
"""
from __future__ import annotations

import os
import random
import subprocess
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "smoke", help="two-process talker/listener check over DDS on loopback",
        description="Start the smoke talker and listener as two processes (Cyclone DDS or "
                    "rclpy, loopback discovery) and check that every message arrives in "
                    "order with the values sent.")
    p.add_argument("--count", type=int, default=20, help="messages to send (default 20)")
    p.add_argument("--rate", type=float, default=50.0, help="messages per second (default 50)")
    p.add_argument("--timeout", type=float, default=60.0,
                   help="seconds before the listener gives up (default 60)")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID for both processes (default: $ROS_DOMAIN_ID, else a "
                        "random id in 100-200 so that concurrent runs do not mix)")
    p.add_argument("--topic", default="smoke/vector", help="topic name (default smoke/vector)")
    p.add_argument("--quiet", action="store_true", help="print only the summary line")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.count < 1:
        print("error: --count must be >= 1", file=sys.stderr)
        return 2
    if not args.rate > 0:
        print("error: --rate must be > 0", file=sys.stderr)
        return 2
    env = dict(os.environ)
    # Loopback only unless the user explicitly asked for another discovery range.
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    elif not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(100, 200))
    env["PYTHONUNBUFFERED"] = "1"
    common = ["-p", f"count:={args.count}", "-p", f"topic:={args.topic}"]
    module = [sys.executable, "-m", "fdi_monitor.nodes.smoke"]
    listener = subprocess.Popen(
        module + ["listener", "--ros-args", "-p", f"expected:={args.count}",
                  "-p", f"topic:={args.topic}",
                  "-p", f"timeout:={float(args.timeout)}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    talker = subprocess.Popen(
        module + ["talker", "--ros-args", *common, "-p", f"rate:={float(args.rate)}",
                  "-p", f"start_timeout:={float(args.timeout)}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        listener_out, _ = listener.communicate(timeout=args.timeout + 30)
    except subprocess.TimeoutExpired:
        listener.kill()
        listener_out, _ = listener.communicate()
    try:
        talker_out, _ = talker.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        talker.terminate()
        talker_out, _ = talker.communicate()
    backend_note = (f"domain {env['ROS_DOMAIN_ID']}, discovery "
                    f"{env['ROS_AUTOMATIC_DISCOVERY_RANGE']}")
    lines = listener_out.splitlines()
    summary = next((ln for ln in reversed(lines) if ln.startswith("SMOKE ")), None)
    if not args.quiet:
        print(f"# talker (pid {talker.pid}, exit {talker.returncode})")
        print(talker_out.rstrip())
        print(f"# listener (pid {listener.pid}, exit {listener.returncode}), {backend_note}")
        print("\n".join(ln for ln in lines if not ln.startswith("SMOKE ")))
    ok = listener.returncode == 0 and talker.returncode == 0 and summary is not None \
        and summary.startswith("SMOKE OK")
    print(summary or "SMOKE FAIL: listener printed no summary")
    if not ok and talker.returncode != 0:
        print(f"talker exited with {talker.returncode}")
    return 0 if ok else 1
