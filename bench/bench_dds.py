"""DDS backend benchmark: one-way latency and loss-free rate between two processes.

Run:  ``.venv/bin/python bench/bench_dds.py`` (loopback discovery, ~1 min on 2 cores).

For ``geometry_msgs/Vector3Stamped`` and a ``diagnostic_msgs/DiagnosticArray`` shaped like
the monitor's output (3 statuses × 3 key/values), this script (the sender) starts a receiver
process and measures

* **1 kHz**: one-way latency p50/p99/max (send time in ``header.stamp``, CLOCK_MONOTONIC is
  shared by processes on Linux) and the number of messages lost, reliable keep-all QoS;
* **burst**: N messages written back-to-back, reliable keep-all: delivered rate and latency;
* **max loss-free rate**: with reliable keep-all (flow-controlled, the QoS of observer and
  recorder inputs) nothing is lost, so it is the rate the burst is delivered at; for
  keep-last readers (``qos.DEFAULT`` depth 10, ``qos.SENSOR_DATA`` best effort depth 5) the
  highest paced rate (stepped ×~1.6 from 1 kHz) at which every message still arrives: a
  keep-last reader loses samples whenever the receiving Python process is descheduled for
  longer than depth × period, so this figure depends on CPU contention.

Figures are printed; nothing is asserted (see docs/runtime.md for recorded numbers).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.abspath(__file__)


def _make_msg(msgs, kind: str, seq: int, now_ns: int):
    stamp = msgs.builtin_interfaces.Time(sec=now_ns // 1_000_000_000, nanosec=now_ns % 1_000_000_000)
    if kind == "vector":
        m = msgs.geometry_msgs.Vector3Stamped()
        m.header.stamp = stamp
        m.header.frame_id = "bench"
        m.vector.x, m.vector.y, m.vector.z = float(seq), 1.0, 2.0
        return m
    S, KV = msgs.diagnostic_msgs.DiagnosticStatus, msgs.diagnostic_msgs.KeyValue
    statuses = [S(level=S.OK, name=f"fdi_monitor: {ch}", message="no fault", hardware_id="dfim",
                  values=[KV(key="residual", value=f"{0.001 * seq:.6g}"),
                          KV(key="threshold", value="0.25"), KV(key="fault_estimate", value="0")])
                for ch in ("speed", "i_rd", "i_rq")]
    m = msgs.diagnostic_msgs.DiagnosticArray(status=statuses)
    m.header.stamp = stamp
    m.header.frame_id = str(seq)
    return m


def _seq_of(kind, msg) -> int:
    return int(msg.vector.x) if kind == "vector" else int(msg.header.frame_id)


# ------------------------------------------------------------------ receiver process
def receiver(args) -> int:
    from fdi_monitor import runtime

    runtime.init(["bench_receiver"])
    msgs = runtime.messages()
    cls = msgs.geometry_msgs.Vector3Stamped if args.kind == "vector" else msgs.diagnostic_msgs.DiagnosticArray
    node = runtime.create_node("bench_receiver")
    lat, seqs, recv = [], [], []
    last = [None]

    def on_msg(m):
        now = time.monotonic_ns()
        lat.append(now - (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec))
        seqs.append(_seq_of(args.kind, m))
        recv.append(now)
        last[0] = time.monotonic()

    node.create_subscription(cls, "bench", on_msg, runtime.qos.profile(args.qos))
    t0 = time.monotonic()
    runtime.spin_until(lambda: len(seqs) >= args.count or (last[0] is not None and time.monotonic() - last[0] > 1.0)
                       or time.monotonic() - t0 > args.timeout, node, args.timeout + 1)
    runtime.shutdown()
    span = (recv[-1] - recv[0]) / 1e9 if len(recv) > 1 else float("nan")
    print(json.dumps({"lat": lat, "seqs": seqs, "delivered_rate": (len(recv) - 1) / span if span else 0.0}))
    return 0


# ------------------------------------------------------------------ sender side
def _trial(kind: str, qos_name: str, count: int, rate: float | None) -> dict:
    """One receiver process; send ``count`` messages at ``rate`` (None: burst)."""
    from fdi_monitor import runtime

    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    proc = subprocess.Popen([sys.executable, HERE, "--role", "receiver", "--kind", kind, "--qos", qos_name,
                             "--count", str(count), "--timeout", "60"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runtime.init(["bench_sender"])
    try:
        msgs = runtime.messages()
        cls = msgs.geometry_msgs.Vector3Stamped if kind == "vector" else msgs.diagnostic_msgs.DiagnosticArray
        node = runtime.create_node("bench_sender")
        pub = node.create_publisher(cls, "bench", runtime.qos.profile(qos_name))
        if not runtime.spin_until(lambda: pub.get_subscription_count() > 0, node, 30.0):
            raise RuntimeError("receiver did not match")
        time.sleep(0.3)  # let the reader side finish matching too
        period = None if rate is None else 1e9 / rate
        t_start = time.monotonic_ns()
        for seq in range(count):
            if period is not None:
                target = t_start + int(seq * period)
                while True:
                    now = time.monotonic_ns()
                    if now >= target:
                        break
                    if target - now > 200_000:
                        time.sleep((target - now - 100_000) / 1e9)
            pub.publish(_make_msg(msgs, kind, seq, time.monotonic_ns()))
        t_end = time.monotonic_ns()
        pub.wait_for_acknowledgments(10.0)
    finally:
        runtime.shutdown()
    out, err = proc.communicate(timeout=90)
    if proc.returncode != 0:
        raise RuntimeError(f"receiver failed: {err}")
    data = json.loads(out.strip().splitlines()[-1])
    lat = np.array(data["lat"], dtype=float) / 1e3  # µs
    seqs = data["seqs"]
    in_order = seqs == sorted(seqs)
    return {"sent": count, "received": len(seqs), "lost": count - len(set(seqs)), "in_order": in_order,
            "delivered_rate": data["delivered_rate"],
            "send_rate": count / ((t_end - t_start) / 1e9),
            "p50_us": float(np.percentile(lat, 50)) if lat.size else float("nan"),
            "p99_us": float(np.percentile(lat, 99)) if lat.size else float("nan"),
            "max_us": float(lat.max()) if lat.size else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", default="sender", choices=["sender", "receiver"])
    ap.add_argument("--kind", default="vector", choices=["vector", "diagnostics"])
    ap.add_argument("--qos", default="reliable_keep_all")
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--quick", action="store_true", help="fewer messages and rate steps")
    args = ap.parse_args(argv)
    if args.role == "receiver":
        return receiver(args)

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    n1k = 500 if args.quick else 2000
    nburst = 1000 if args.quick else 5000
    rates = [1000, 1600, 2500, 4000, 6300, 10000, 16000] if not args.quick else [1000, 4000, 16000]
    print(f"# bench_dds: Cyclone DDS backend, two processes on loopback, "
          f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}, "
          f"load average {os.getloadavg()[0]:.2f} (figures depend on CPU contention)")
    from fdi_monitor.runtime import dds_msgs

    codec_msgs = dds_msgs.packages()
    for kind, label in (("vector", "Vector3Stamped"), ("diagnostics", "DiagnosticArray(3x3)")):
        m = _make_msg(codec_msgs, kind, 7, time.monotonic_ns())
        data = m.serialize(use_version_2=False)
        reps = 2000
        t0 = time.perf_counter()
        for _ in range(reps):
            m.serialize(use_version_2=False)
        t1 = time.perf_counter()
        for _ in range(reps):
            type(m).deserialize(data)
        t2 = time.perf_counter()
        print(f"{label:22s} codec (this process): {len(data)} bytes, serialise {(t1 - t0) / reps * 1e6:.1f} µs, "
              f"deserialise {(t2 - t1) / reps * 1e6:.1f} µs")
    for kind, label in (("vector", "Vector3Stamped"), ("diagnostics", "DiagnosticArray(3x3)")):
        r = _trial(kind, "reliable_keep_all", n1k, 1000.0)
        print(f"{label:22s} 1 kHz  reliable keep-all: sent {r['sent']}, received {r['received']}, "
              f"lost {r['lost']}, in order {r['in_order']}; latency p50 {r['p50_us']:.0f} µs, "
              f"p99 {r['p99_us']:.0f} µs, max {r['max_us']:.0f} µs")
        r = _trial(kind, "reliable_keep_all", nburst, None)
        print(f"{label:22s} burst  reliable keep-all: {r['sent']} msgs written at {r['send_rate']:.0f}/s, "
              f"received {r['received']} (delivered {r['delivered_rate']:.0f}/s), lost {r['lost']}, "
              f"in order {r['in_order']}; latency p50 {r['p50_us']:.0f} µs, p99 {r['p99_us']:.0f} µs"
              f"  => max loss-free rate (reliable keep-all) {r['delivered_rate']:.0f} msg/s")
        for qos_name in ("default", "sensor_data"):
            best = None
            for rate in rates:
                r = _trial(kind, qos_name, max(500, int(rate * (0.25 if args.quick else 0.5))), float(rate))
                ok = r["lost"] == 0 and r["send_rate"] >= 0.95 * rate
                print(f"{label:22s} {qos_name:12s} target {rate:6d}/s achieved {r['send_rate']:7.0f}/s: "
                      f"lost {r['lost']:5d}/{r['sent']}, p50 {r['p50_us']:.0f} µs, p99 {r['p99_us']:.0f} µs"
                      f"{'' if ok else '  <- not loss-free or not reached'}")
                if not ok:
                    break
                best = r["send_rate"]
            print(f"{label:22s} {qos_name:12s} max loss-free paced rate ≥ {best or 0:.0f} msg/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
