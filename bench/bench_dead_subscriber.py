"""How long a killed subscriber holds the simulator's reliable writers back.

Run:  ``ROS_DOMAIN_ID=<yours> .venv/bin/python bench/bench_dead_subscriber.py``
(about 40 s per victim on 2 cores; ``--victims observer`` for one).

For each victim node (the DFIM observer, the recorder) this script starts the DFIM
simulator at real time (1 kHz) as an OS process, the victim, and a probe subscription in
this process on ``/dfim/measurement`` (reliable keep-all, as the observer's input).  After
``--before`` seconds it SIGKILLs the victim and keeps receiving for ``--after`` seconds.
Printed per victim: the longest gap between two consecutive samples at the probe before
the kill (the baseline) and in the ``--after`` seconds after it (the stall), in ms, and
how many samples the probe lost (sequence by stamp).  A stall is what a live subscriber
sees while the publisher waits for the dead one; ``docs/runtime.md`` ("Dead subscribers")
explains the settings that bound it.  Nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
TOPICS = ["/dfim/measurement", "/dfim/input", "/dfim/truth/output", "/dfim/truth/fault",
          "/dfim/observer/residual", "/diagnostics"]


def _env():
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["FDI_MONITOR_BACKEND"] = "dds"
    return env


def _victim_cmd(name: str, tmp: str) -> list:
    if name == "observer":
        return [str(BIN / "dfim_observer")]
    return [str(BIN / "recorder"), "--ros-args", "-p", f"output:={tmp}/bag",
            "-p", "topics:=[" + ",".join(TOPICS) + "]"]


def run_one(victim: str, before_s: float, after_s: float) -> dict:
    from fdi_monitor import runtime

    runtime.init(["bench_dead_subscriber"])
    node = runtime.create_node("stall_probe")
    msgs = runtime.messages()
    arrivals, stamps = [], []

    def on_msg(msg):
        arrivals.append(time.monotonic())
        stamps.append(runtime.time_from_msg(msg.header.stamp))

    node.create_subscription(msgs.geometry_msgs.Vector3Stamped, "/dfim/measurement", on_msg,
                             runtime.qos.RELIABLE_KEEP_ALL)
    # the simulator waits for two subscriptions on the input topic too (victim and probe)
    node.create_subscription(msgs.geometry_msgs.Vector3Stamped, "/dfim/input", lambda _m: None,
                             runtime.qos.RELIABLE_KEEP_ALL)
    with tempfile.TemporaryDirectory() as tmp:
        vic = subprocess.Popen(_victim_cmd(victim, tmp), env=_env(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        sim = subprocess.Popen([str(BIN / "dfim_simulator"), "--ros-args",
                                "-p", "wait_for_subscribers:=2", "-p", "wait_timeout_s:=30.0",
                                "-p", f"duration_s:={before_s + after_s + 5.0}"],
                               env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            runtime.spin_until(lambda: len(arrivals) > 0, node, 40.0)
            t_first = time.monotonic()
            runtime.spin_until(lambda: time.monotonic() - t_first >= before_s, node, before_s + 5)
            vic.send_signal(signal.SIGKILL)
            t_kill = time.monotonic()
            vic.wait(timeout=10)
            runtime.spin_until(lambda: time.monotonic() - t_kill >= after_s, node, after_s + 5)
        finally:
            for proc in (sim, vic):
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(timeout=15)
                    except subprocess.TimeoutExpired:
                        proc.kill()
    runtime.shutdown()
    pre = [b - a for a, b in zip(arrivals, arrivals[1:]) if b < t_kill]
    post = [b - a for a, b in zip(arrivals, arrivals[1:]) if a >= t_kill - 0.05 and b <= t_kill + after_s]
    step = min((b - a for a, b in zip(stamps, stamps[1:]) if b > a), default=1)
    expected = (stamps[-1] - stamps[0]) // step + 1 if stamps else 0
    return {"victim": victim, "samples": len(arrivals), "lost": int(expected - len(set(stamps))),
            "baseline_max_gap_ms": 1e3 * max(pre, default=float("nan")),
            "stall_ms": 1e3 * max(post, default=float("nan"))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--victims", nargs="+", default=["observer", "recorder"],
                    choices=["observer", "recorder"])
    ap.add_argument("--before", type=float, default=5.0, help="seconds before the kill")
    ap.add_argument("--after", type=float, default=12.0, help="seconds observed after it")
    args = ap.parse_args(argv)
    print(f"dead-subscriber stall, ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}")
    for victim in args.victims:
        r = run_one(victim, args.before, args.after)
        print(f"  SIGKILL {r['victim']:8s}: stall {r['stall_ms']:7.1f} ms "
              f"(longest gap before the kill {r['baseline_max_gap_ms']:6.1f} ms), "
              f"{r['samples']} samples at the probe, {r['lost']} lost", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
