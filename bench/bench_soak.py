"""Soak: sustained input rate into the DFIM observer node, with memory and loss figures.

Run:  ``ROS_DOMAIN_ID=<yours> .venv/bin/python bench/bench_soak.py [--duration 600]
[--pairs-per-s 10000] [--warmup 60]``

This process publishes the DFIM observer's two inputs (``/dfim/input`` and
``/dfim/measurement``, reliable keep-all) at ``--pairs-per-s`` sample pairs per second
(default 10 000 pairs/s = 20 000 msg/s, ten times the plant's 1 kHz, stamps 1 ms apart as
the plant's) for ``--duration`` seconds (default 10 minutes), paced in 10 ms ticks; the
observer runs as its own OS process with its default parameters (``stale_timeout_s`` 5 s
so that start-up is not STALE, and ``time_jump_s`` 20 s × the rate / 1 kHz: the stamps
run that much faster than the wall clock, so the gap left by a dropped backlog of about
``max_input_lag_s`` of wall time is that many seconds of stamps, not a time jump).  It
counts the observer's fault-estimate outputs (one per accepted pair) and samples the observer's resident memory (``/proc/<pid>/status`` VmRSS)
every second.  Printed at the end:

* pairs sent, the achieved send rate (the sender is flow-controlled: reliable keep-all
  writers slow down instead of dropping when the observer falls behind), outputs received;
* **not output** = pairs sent − outputs: every pair the observer did not turn into an
  output (unpaired, rejected, or lost in transport), and the observer's own summary line
  with its ``received / accepted / rejected`` counters;
* **RSS growth after warm-up**: (RSS at the end − RSS at ``--warmup`` s) / RSS at warm-up.

The inputs are the synthetic steady operating point ``bench/bench_nodes.py`` uses
(measurement (10 + 0.1 sin(k·10⁻³), 1, −12), input (45, 0, 0)).  Nothing is asserted.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

TICK_S = 0.01
SAMPLE_NS = 1_000_000          # the DFIM plant's sample period (1 kHz stamps)


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _encoded(msgs, values) -> bytearray:
    m = msgs.geometry_msgs.Vector3Stamped()
    m.header.frame_id = "dfim"
    m.vector.x, m.vector.y, m.vector.z = values
    return bytearray(m.serialize(use_version_2=False))      # XCDR1, as the DDS backend writes


def _stamp(buf: bytearray, t_ns: int) -> bytes:
    # Header.stamp (int32 sec, uint32 nanosec) is the first field of a stamped message:
    # bytes 4..12 after the 4-byte XCDR1 encapsulation header
    struct.pack_into("<iI", buf, 4, *divmod(t_ns, 1_000_000_000))
    return bytes(buf)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of sustained input")
    ap.add_argument("--pairs-per-s", type=float, default=10_000.0)
    ap.add_argument("--warmup", type=float, default=None,
                    help="seconds before the reference RSS (default: 10 %% of the duration, "
                         "at least 10 s)")
    args = ap.parse_args(argv)
    if not args.duration > 0 or not args.pairs_per_s > 0:
        ap.error("--duration and --pairs-per-s must be > 0")
    warmup = args.warmup if args.warmup is not None else max(10.0, 0.1 * args.duration)
    if warmup >= args.duration:
        ap.error(f"--warmup {warmup} must be shorter than --duration {args.duration}")

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from fdi_monitor import runtime

    runtime.select_backend("dds")
    runtime.init(["bench_soak"])
    node = runtime.create_node("bench_soak")
    msgs = runtime.messages()
    V = msgs.geometry_msgs.Vector3Stamped
    q = runtime.qos.RELIABLE_KEEP_ALL
    pub_u = node.create_publisher(V, "/dfim/input", q)
    pub_y = node.create_publisher(V, "/dfim/measurement", q)
    outputs = [0]
    # input lag seen from outside: when an output arrives, how long ago the pair it stands
    # for was sent (the send schedule is known from the stamp: pair k at t0 + (k - k0)/rate)
    lag = {"max": 0.0, "late_max": 0.0, "t0": None}

    def on_output(data):
        outputs[0] += 1
        if lag["t0"] is None or outputs[0] % 100:
            return
        sec, nsec = struct.unpack_from("<iI", data, 4)
        k = (sec * 1_000_000_000 + nsec) // SAMPLE_NS
        behind = time.monotonic() - (lag["t0"] + (k - k0) / args.pairs_per_s)
        lag["max"] = max(lag["max"], behind)
        if time.monotonic() - lag["t0"] >= warmup:
            lag["late_max"] = max(lag["late_max"], behind)
    k0 = 10_000
    node.create_subscription(V, "/dfim/observer/fault_estimate", on_output, q, raw=True)
    # /diagnostics: how many arrays at each worst level, the reasons of the WARNs, and the
    # counters of the last status (accepted, rejected, dropped_by_middleware)
    from fdi_monitor.pipeline import status as dg

    diag = {"levels": [0, 0, 0, 0], "reasons": {}, "last": None}

    def on_diag(msg):
        _, records = dg.from_msg(msg)
        if not records:
            return
        diag["levels"][max(r.level for r in records)] += 1
        for r in records:
            if r.level in (dg.WARN, dg.ERROR):
                why = f"{dg.LEVEL_NAMES[r.level]} {r.name.split(':')[-1].strip()}: {r.message[:70]}"
                diag["reasons"][why] = diag["reasons"].get(why, 0) + 1
        diag["last"] = records[0]
    node.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics", on_diag, q)
    log_path = f"/tmp/bench_soak_observer_{os.getpid()}.log"
    log = open(log_path, "w")
    obs = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.entry", "dfim_observer",
                            "--ros-args", "-p", "stale_timeout_s:=5.0",
                            # the stamps run --pairs-per-s / 1000 times faster than the wall
                            # clock: a backlog the overload guard drops (max_input_lag_s, 1 s
                            # of wall time) is that many seconds of stamps, not a time jump
                            "-p", f"time_jump_s:={max(10.0, 20.0 * args.pairs_per_s / 1000.0):.1f}"],
                           stdout=log, stderr=subprocess.STDOUT,
                           env=dict(os.environ, FDI_MONITOR_BACKEND="dds"))
    try:
        if not runtime.spin_until(lambda: pub_u.get_subscription_count() > 0
                                  and pub_y.get_subscription_count() > 0, node, 60.0):
            print("the observer's subscriptions did not match within 60 s", file=sys.stderr)
            return 1
        runtime.spin_until(lambda: False, node, 2.0)
        u_buf = _encoded(msgs, (45.0, 0.0, 0.0))
        y_buf = _encoded(msgs, (10.0, 1.0, -12.0))
        sent = 0
        rss = []                       # (seconds since start, KiB)
        t0 = time.monotonic()
        lag["t0"] = t0
        next_rss = 0.0
        per_tick = args.pairs_per_s * TICK_S
        while True:
            now = time.monotonic() - t0
            if now >= args.duration:
                break
            if now >= next_rss:
                rss.append((now, _rss_kib(obs.pid)))
                next_rss += 1.0
            # what the schedule asks for by now (a late tick catches up, by at most 20 ticks)
            owed = max(0, min(int(args.pairs_per_s * now) - sent, int(20 * per_tick)))
            for _ in range(owed):
                k = k0 + sent
                t_ns = k * SAMPLE_NS
                pub_u.publish(_stamp(u_buf, t_ns))
                # vector.x: the first of the three doubles that end the message
                struct.pack_into("<d", y_buf, len(y_buf) - 24, 10.0 + 0.1 * math.sin(k * 1e-3))
                pub_y.publish(_stamp(y_buf, t_ns))
                sent += 1
            runtime.spin_once(node, timeout_sec=0.0)
            sleep = (sent / args.pairs_per_s) - (time.monotonic() - t0)
            if sleep > 0:
                runtime.spin_until(lambda: False, node, min(sleep, TICK_S))
        t_send = time.monotonic() - t0
        rss.append((t_send, _rss_kib(obs.pid)))
        # the rest of the backlog: until every pair is out or no output came for 3 s
        # (pairs the overload guard discarded never come)
        last = [outputs[0], time.monotonic()]

        def settled():
            if outputs[0] != last[0]:
                last[:] = [outputs[0], time.monotonic()]
            return outputs[0] >= sent or time.monotonic() - last[1] > 3.0
        runtime.spin_until(settled, node, 60.0)
    finally:
        if obs.poll() is None:
            obs.send_signal(signal.SIGINT)
            try:
                obs.wait(timeout=30)
            except subprocess.TimeoutExpired:
                obs.kill()
        log.close()
        runtime.shutdown()
    summary = [ln.strip() for ln in Path(log_path).read_text().splitlines()
               if "samples received" in ln or "unpaired" in ln][-3:]
    ref = next(((t, kib) for t, kib in rss if t >= warmup and kib), None)
    end = rss[-1]
    print(f"soak: {args.duration:.0f} s at {args.pairs_per_s:,.0f} pairs/s requested "
          f"({2 * args.pairs_per_s:,.0f} msg/s), warm-up {warmup:.0f} s")
    print(f"  sent {sent} pairs in {t_send:.1f} s = {sent / t_send:,.0f} pairs/s "
          f"({2 * sent / t_send:,.0f} msg/s achieved)")
    print(f"  outputs {outputs[0]}; not output (unpaired + rejected + lost): {sent - outputs[0]}")
    if ref and end[1]:
        print(f"  observer RSS {ref[1] / 1024:.1f} MiB at {ref[0]:.0f} s -> {end[1] / 1024:.1f} MiB "
              f"at {end[0]:.0f} s: growth after warm-up {100 * (end[1] - ref[1]) / ref[1]:+.2f} %")
    print(f"  input lag at the outputs (send -> output): max {lag['max']:.2f} s, "
          f"max after warm-up {lag['late_max']:.2f} s")
    lv = diag["levels"]
    print(f"  /diagnostics arrays by worst level: OK {lv[0]}, WARN {lv[1]}, ERROR {lv[2]}, STALE {lv[3]}")
    for reason, n in sorted(diag["reasons"].items(), key=lambda kv: -kv[1])[:8]:
        print(f"    x{n}: {reason}")
    last = diag["last"]
    if last is not None:
        keys = ("accepted", "rejected", "gaps", "missing_samples", "reinitialised", dg.MIDDLEWARE_DROPPED_KEY,
                dg.OVERLOAD_DROPPED_KEY)
        print("  last status: " + ", ".join(f"{k} {last.value(k)}" for k in keys))
    for line in summary:
        print(f"  observer: {line}")
    print(f"  observer log: {log_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
