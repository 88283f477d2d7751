"""Observer node benchmark, across processes over DDS on loopback (2-core machine).

Run:  ``.venv/bin/python bench/bench_nodes.py [--plant dfim|satellite] [--samples 5000] [--floor] [--realtime 20]
[--cpu-latency 0]``

1. **Latency, sensor → /diagnostics at 1 kHz.**  This process publishes the observer's two
   input messages (input, then measurement) every millisecond; the observer node (its own
   process, ``diagnostics_period_s = 0`` so every sample yields a DiagnosticArray) answers
   on ``/diagnostics`` stamped with the sample's stamp.  Latency = receive time of that
   DiagnosticArray − send time of the measurement.  In the same run, at the same rate, a
   *raw DDS hop* goes through a relay process that republishes the bytes it receives
   (``/bench/ping`` → ``/bench/pong``): the same two process crossings with no work.
   Printed: p50/p99 of both and the ratios (targets: p50 ratio ≤ 2, observer p99 ≤ 2 ms), and
   the CPU time the observer and the relay processes used per sample.
   With ``--floor``, the same phase runs a second time with a *floor node* in place of the
   observer: a process on the same runtime with the observer's I/O (both input topics in,
   a ``DiagnosticArray`` of the observer's size and four ``Vector3Stamped`` out per sample,
   paired by stamp) and no other work.  Its latency is what any observer node costs at
   least on this machine and runtime; the observer's figures next to it show what the
   monitoring work adds.
2. **Loss-free input rate.**  A fresh observer (default diagnostics period) is fed
   ``--burst`` samples back to back with reliable keep-all QoS (flow control: a slow
   reader slows the writer down, nothing is dropped); rate = input messages (2 per sample)
   per second from the first send to the last fault-estimate output received, and the
   outputs are counted (must equal the samples: loss-free).  Target ≥ 20 000 msg/s.

Nothing is asserted; the figures go to docs/nodes.md with this command.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from _machine import hold_cpu_latency, idle_summary   # bench/ is on sys.path when run as a script

RELAY = """
import gc
from fdi_monitor import runtime
runtime.init([])
node = runtime.create_node("bench_relay")
V = runtime.messages().geometry_msgs.Vector3Stamped
pub = node.create_publisher(V, "/bench/pong", runtime.qos.RELIABLE_KEEP_ALL)
node.create_subscription(V, "/bench/ping", lambda data: pub.publish(data), runtime.qos.RELIABLE_KEEP_ALL, raw=True)
gc.collect()
gc.freeze()   # as the observer node does: no full collection of the start-up heap mid-run
runtime.spin(node)
runtime.shutdown()
"""


# The floor node: the observer's inputs and outputs, no work in between.  Its status array and
# output vector are ones the observer really published in phase 1 (passed in as hex), with the
# sample's stamp copied from the measurement's header (same CDR offset in every stamped message).
# Paired by stamp in either arrival order, as the observer's PairSync does.
FLOOR = """
import gc, sys
from fdi_monitor import runtime
y_topic, y_type, u_topic, u_type, diag_topic, diag_hex, vec_hex, out_topics = sys.argv[1:9]
runtime.init([])
node = runtime.create_node("bench_floor")
msgs = runtime.messages()
q = runtime.qos.RELIABLE_KEEP_ALL
V = msgs.geometry_msgs.Vector3Stamped
diag = node.create_publisher(msgs.diagnostic_msgs.DiagnosticArray, diag_topic, q)
outs = [node.create_publisher(V, t, q) for t in out_topics.split(",")]
status = bytes.fromhex(diag_hex)
vec = bytes.fromhex(vec_hex)
waiting = ({}, {})   # stamps of measurements / inputs still without a partner
def emit(stamp):
    diag.publish(status[:4] + stamp + status[12:])
    v = vec[:4] + stamp + vec[12:]
    for o in outs:
        o.publish(v)
def on(stream, data):
    stamp = data[4:12]
    if waiting[1 - stream].pop(stamp, None):
        emit(stamp)
    else:
        waiting[stream][stamp] = True
on_y = lambda data: on(0, data)
on_u = lambda data: on(1, data)
node.create_subscription(runtime.message_class(y_type), y_topic, on_y, q, raw=True)
node.create_subscription(runtime.message_class(u_type), u_topic, on_u, q, raw=True)
gc.collect()
gc.freeze()
runtime.spin(node)
runtime.shutdown()
"""

_CHILDREN: list[subprocess.Popen] = []


def _observer(plant: str, extra: list[str]) -> subprocess.Popen:
    log = open(f"/tmp/bench_nodes_observer_{os.getpid()}_{len(_CHILDREN)}.log", "w")
    p = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.entry", f"{plant}_observer",
                          "--ros-args", *extra], stdout=log, stderr=subprocess.STDOUT)
    _CHILDREN.append(p)
    return p


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is not None:
        return
    p.send_signal(2)
    try:
        p.wait(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def _vector3_cdr(msgs, sec: int, ns: int, frame: str, x: float, y: float, z: float) -> bytes:
    """A Vector3Stamped as CDR bytes, encoded by the active backend's message class."""
    from fdi_monitor import runtime

    m = msgs.geometry_msgs.Vector3Stamped()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, ns, frame
    m.vector.x, m.vector.y, m.vector.z = x, y, z
    return runtime.serialize_message(m)


class Feeder:
    """Builds the observer's input messages as CDR bytes for a plant preset."""

    def __init__(self, plant: str, msgs):
        self.plant = plant
        self.msgs = msgs
        self.enc = lambda sec, ns, frame, x, y, z: _vector3_cdr(msgs, sec, ns, frame, x, y, z)
        if plant == "satellite":
            self.imu = msgs.sensor_msgs.Imu()
            self.wr = msgs.geometry_msgs.WrenchStamped()
        self.ts_ns = 1_000_000 if plant == "dfim" else 2_000_000

    def pair(self, k: int) -> tuple[bytes, bytes]:
        t = k * self.ts_ns
        sec, ns = divmod(t, 1_000_000_000)
        if self.plant == "dfim":
            w = 10.0 + 0.1 * np.sin(k * 1e-3)
            return (self.enc(sec, ns, "dfim", 45.0, 0.0, 0.0),
                    self.enc(sec, ns, "dfim", w, 1.0, -12.0))
        self.wr.header.stamp.sec, self.wr.header.stamp.nanosec = sec, ns
        self.imu.header.stamp.sec, self.imu.header.stamp.nanosec = sec, ns
        self.imu.angular_velocity.x = 0.01 * np.sin(k * 1e-3)
        from fdi_monitor import runtime

        return runtime.serialize_message(self.wr), runtime.serialize_message(self.imu)


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process (Linux /proc), None where unavailable."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _context_switches(pid: int) -> int | None:
    """Voluntary + involuntary context switches of all threads of a process (Linux /proc)."""
    try:
        total = 0
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                for line in f:
                    if line.startswith(("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")):
                        total += int(line.split()[1])
        return total
    except (OSError, ValueError):
        return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", choices=["dfim", "satellite"], default=None,
                    help="observer preset (default: dfim if its monitor file exists, else satellite)")
    ap.add_argument("--samples", type=int, default=5000, help="1 kHz samples for the latency phase")
    ap.add_argument("--burst", type=int, default=20000, help="samples for the rate phase")
    ap.add_argument("--monitor", default=None, help="monitor file (default: the preset's shipped one)")
    ap.add_argument("--max-batch", type=int, default=None,
                    help="observer parameter max_batch for both phases (default: the node's, 256)")
    ap.add_argument("--realtime", type=int, default=0, metavar="PRIORITY",
                    help="run this harness, the relay and the observer under SCHED_FIFO at PRIORITY "
                         "(1-99; the children inherit it, so both paths get the same scheduling; "
                         "needs CAP_SYS_NICE; default 0 = the normal scheduler)")
    ap.add_argument("--cpu-latency", type=int, default=None, metavar="US",
                    help="hold a PM QoS CPU latency request of US microseconds for the whole run "
                         "(/dev/cpu_dma_latency, as cyclictest does; 0 = idle CPUs poll instead of "
                         "halting, on the whole machine; needs root; default: the machine as configured)")
    ap.add_argument("--floor", action="store_true",
                    help="repeat the latency phase with a floor node (the observer's I/O, no work) "
                         "in place of the observer")
    ap.add_argument("--save", default=None, metavar="FILE.npz",
                    help="also save the per-sample latencies (ms, by sample stamp; NaN = not received) "
                         "of both paths, to look at where the outliers fall")
    args = ap.parse_args()
    if args.realtime:
        if not 1 <= args.realtime <= 99:
            ap.error(f"--realtime {args.realtime}: expected a SCHED_FIFO priority in 1..99")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
        except PermissionError:
            ap.error(f"--realtime {args.realtime}: SCHED_FIFO not permitted here (needs CAP_SYS_NICE or root)")
    qos_request = None   # held open until the process exits: the kernel drops it then
    if args.cpu_latency is not None:
        try:
            qos_request = hold_cpu_latency(args.cpu_latency)
        except (OSError, ValueError) as exc:
            ap.error(f"--cpu-latency {args.cpu_latency}: {exc}")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    from fdi_monitor import runtime
    from fdi_monitor.bag.cdr import header_stamp_ns
    from fdi_monitor.pipeline import preset_parameters
    from fdi_monitor.resources import share_dir

    plant = args.plant or ("dfim" if (share_dir() / "config" / "dfim_monitor.yaml").is_file() else "satellite")
    p = preset_parameters(plant)
    sched = f"SCHED_FIFO priority {args.realtime}" if args.realtime else "normal scheduler"
    print(f"plant preset: {plant} (topics {p['input_topic']} + {p['measurement_topic']}); "
          f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}; {sched} (harness, relay, observer)", flush=True)
    print(f"machine: {idle_summary()}" + ("" if qos_request is None else " (held by this run)"), flush=True)

    relay = subprocess.Popen([sys.executable, "-c", RELAY], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    _CHILDREN.append(relay)
    mon = ["-p", f"monitor_file:={os.path.abspath(args.monitor)}"] if args.monitor else []
    if args.max_batch is not None:
        mon += ["-p", f"max_batch:={args.max_batch}"]
    obs = _observer(plant, ["-p", "diagnostics_period_s:=0.0", "-p", "stale_timeout_s:=30.0"] + mon)
    runtime.init([])
    msgs = runtime.messages()
    node = runtime.create_node("bench_nodes")
    q = runtime.qos.RELIABLE_KEEP_ALL
    feeder = Feeder(plant, msgs)
    V = msgs.geometry_msgs.Vector3Stamped
    cls = {"geometry_msgs/msg/Vector3Stamped": V, "sensor_msgs/msg/Imu": msgs.sensor_msgs.Imu,
           "geometry_msgs/msg/WrenchStamped": msgs.geometry_msgs.WrenchStamped}
    pub_u = node.create_publisher(cls[p["input_type"]], p["input_topic"], q)
    pub_y = node.create_publisher(cls[p["measurement_type"]], p["measurement_topic"], q)
    pub_ping = node.create_publisher(V, "/bench/ping", q)
    sent_y: dict[int, int] = {}
    sent_ping: dict[int, int] = {}
    lat_obs: list[float] = []
    lat_raw: list[float] = []
    by_stamp_obs: dict[int, float] = {}
    by_stamp_raw: dict[int, float] = {}

    last_diag = [None]

    def on_diag(data):
        t = time.monotonic_ns()
        last_diag[0] = data
        st = header_stamp_ns(data)
        t0 = sent_y.pop(st, None)
        if t0 is not None:
            lat_obs.append((t - t0) * 1e-6)
            by_stamp_obs[st] = lat_obs[-1]

    def on_pong(data):
        t = time.monotonic_ns()
        st = header_stamp_ns(data)
        t0 = sent_ping.pop(st, None)
        if t0 is not None:
            lat_raw.append((t - t0) * 1e-6)
            by_stamp_raw[st] = lat_raw[-1]

    node.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics", on_diag, q, raw=True)
    node.create_subscription(V, "/bench/pong", on_pong, q, raw=True)
    ok = runtime.spin_until(lambda: pub_y.get_subscription_count() > 0 and pub_u.get_subscription_count() > 0
                            and pub_ping.get_subscription_count() > 0, [node], timeout_sec=60)
    if not ok:
        print("error: observer or relay did not match within 60 s", file=sys.stderr)
        return 1
    runtime.spin_until(lambda: False, [node], timeout_sec=3.0)   # observer warm-up and matching

    # the harness's own start-up heap out of the cyclic collector (both paths are timed by
    # this process: a full collection here would add the same stall to both)
    import gc

    gc.collect()
    gc.freeze()
    # ---- phase 1: latency at 1 kHz -------------------------------------------------------
    period = 1_000_000  # ns
    warm = 200
    n = args.samples + warm
    # every message built before the timed loop (the satellite's Imu goes through the generic
    # serialiser, ~20 µs): the harness does as little as possible between two samples
    phase1 = [feeder.pair(k) for k in range(n)]
    pings = [feeder.enc(st // 1_000_000_000, st % 1_000_000_000, "", 0.0, 0.0, 0.0)
             for st in (k * feeder.ts_ns for k in range(n))]

    def latency_phase(proc: subprocess.Popen, label: str) -> None:
        """1 kHz through ``proc`` (observer or floor node) and the relay; prints the figures."""
        sent_y.clear()
        sent_ping.clear()
        t_next = time.monotonic_ns()
        for k in range(n):
            while True:
                now = time.monotonic_ns()
                if now >= t_next:
                    break
                runtime.spin_once(node, timeout_sec=(t_next - now) * 1e-9)
            u, y = phase1[k]
            st = k * feeder.ts_ns
            pub_u.publish(u)
            sent_y[st] = time.monotonic_ns()
            pub_y.publish(y)
            sent_ping[st] = time.monotonic_ns()
            pub_ping.publish(pings[k])
            t_next += period
            if k == warm - 1:
                runtime.spin_until(lambda: False, [node], timeout_sec=0.5)
                lat_obs.clear()
                lat_raw.clear()
                by_stamp_obs.clear()
                by_stamp_raw.clear()
                cpu0 = (_cpu_seconds(proc.pid), _cpu_seconds(relay.pid))
                csw0 = (_context_switches(proc.pid), _context_switches(relay.pid))
                # restart the 1 kHz clock after the pause: without this the loop would publish
                # the 500 samples it "missed" back to back and measure that burst's queueing
                t_next = time.monotonic_ns() + period
        runtime.spin_until(lambda: not sent_y and not sent_ping, [node], timeout_sec=10.0)
        cpu1 = (_cpu_seconds(proc.pid), _cpu_seconds(relay.pid))
        csw1 = (_context_switches(proc.pid), _context_switches(relay.pid))
        _stop(proc)
        lo, lr = np.array(lat_obs), np.array(lat_raw)
        name = f"sensor -> /diagnostics ({label})"
        print(f"\nlatency at 1 kHz over {lo.size} samples ({label}) / {lr.size} (raw hop):")
        print(f"  {name:<{w}} p50 {np.percentile(lo, 50):.3f} ms  p99 {np.percentile(lo, 99):.3f} ms"
              f"  max {lo.max():.3f} ms")
        print(f"  {'raw DDS hop (relay)':<{w}} p50 {np.percentile(lr, 50):.3f} ms  p99 {np.percentile(lr, 99):.3f} ms"
              f"  max {lr.max():.3f} ms")
        print(f"  {'ratio ' + label + '/raw':<{w}} p50 {np.percentile(lo, 50) / np.percentile(lr, 50):.2f}x  "
              f"p99 {np.percentile(lo, 99) / np.percentile(lr, 99):.2f}x   (targets: p50 <= 2x, p99 <= 2 ms)",
              flush=True)
        if args.save:
            stamps = [k * feeder.ts_ns for k in range(warm, n)]
            path = args.save if label == "observer" else args.save.replace(".npz", "") + f"_{label}.npz"
            np.savez(path, stamp_ns=np.array(stamps, dtype=np.int64),
                     observer_ms=np.array([by_stamp_obs.get(st, np.nan) for st in stamps]),
                     raw_ms=np.array([by_stamp_raw.get(st, np.nan) for st in stamps]))
            print(f"  per-sample latencies saved to {path}")
        if None not in cpu0 + cpu1:
            per = [(b - a) / args.samples * 1e6 for a, b in zip(cpu0, cpu1)]
            print(f"  CPU per sample (all threads, clock-tick resolution): {label} {per[0]:.0f} us, "
                  f"relay {per[1]:.0f} us", flush=True)
        if None not in csw0 + csw1:
            per = [(b - a) / args.samples for a, b in zip(csw0, csw1)]
            print(f"  context switches per sample (all threads): {label} {per[0]:.1f}, relay {per[1]:.1f}",
                  flush=True)

    w = len("sensor -> /diagnostics (observer)")
    latency_phase(obs, "observer")
    if args.floor:
        # the floor node publishes what the observer published: its last status array and
        # an output vector of the observer's frame (sizes as in phase 1)
        status = last_diag[0] or b""
        vec = _vector3_cdr(runtime.messages(), 0, 0, p["plant"], 0.0, 0.0, 0.0)
        outs = ",".join(p[k + "_topic"] for k in ("estimate", "residual", "fault", "evaluation"))
        floor = subprocess.Popen([sys.executable, "-c", FLOOR, p["measurement_topic"], p["measurement_type"],
                                  p["input_topic"], p["input_type"], p["diagnostics_topic"],
                                  bytes(status).hex(), vec.hex(), outs],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        _CHILDREN.append(floor)
        runtime.spin_until(lambda: pub_y.get_subscription_count() > 0 and pub_u.get_subscription_count() > 0,
                           [node], timeout_sec=60)
        runtime.spin_until(lambda: False, [node], timeout_sec=2.0)
        latency_phase(floor, "floor")

    # ---- phase 2: loss-free input rate ------------------------------------------------------
    obs = _observer(plant, ["-p", "stale_timeout_s:=5.0"] + mon)
    outs = [0]
    last_out = [0]

    def on_fault(data):
        outs[0] += 1
        last_out[0] = time.monotonic_ns()

    node.create_subscription(V, p["fault_topic"], on_fault, q, raw=True)
    pub_y2, pub_u2 = pub_y, pub_u
    runtime.spin_until(lambda: pub_y2.get_subscription_count() > 0 and pub_u2.get_subscription_count() > 0,
                       [node], timeout_sec=60)
    runtime.spin_until(lambda: False, [node], timeout_sec=3.0)
    N = args.burst
    pairs = [feeder.pair(10_000 + k) for k in range(N)]
    t_start = [time.monotonic_ns()]
    # one thread: send in chunks and read the outputs in between (a sender blocked in a
    # flow-controlled write while holding the GIL could not read, and the observer, blocked
    # on its own outputs to us, would stop reading its input: a deadlock of two processes)
    for i in range(0, N, 100):
        for u, y in pairs[i:i + 100]:
            pub_u2.publish(u)
            pub_y2.publish(y)
        runtime.spin_once(node, timeout_sec=0.0)
    runtime.spin_until(lambda: outs[0] >= N, [node], timeout_sec=120.0)
    t_wait = time.monotonic_ns()
    _stop(obs)
    _stop(relay)
    runtime.shutdown()
    dt = (last_out[0] - t_start[0]) * 1e-9
    if outs[0] < N and last_diag[0] is not None:
        from fdi_monitor.pipeline.status import from_msg
        from fdi_monitor.replay import decode

        st, recs = from_msg(decode("diagnostic_msgs/msg/DiagnosticArray", last_diag[0]))
        print("last observer status:", recs[0].message, dict(recs[0].values))
    print(f"\nloss-free input rate: {N} samples ({2 * N} input messages) -> {outs[0]} outputs in {dt:.2f} s"
          f" (waited {(t_wait - t_start[0]) * 1e-9:.1f} s)")
    print(f"  {2 * N / dt:,.0f} input msg/s = {N / dt:,.0f} samples/s   (target >= 20,000 msg/s); "
          f"lost: {N - outs[0]}")
    return 0


if __name__ == "__main__":
    try:
        code = main()
    finally:
        for child in _CHILDREN:  # never leave a node behind, whatever happened
            _stop(child)
    sys.exit(code)
