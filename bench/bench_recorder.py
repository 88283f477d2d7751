"""Recorder throughput, as ratios measured in the same run.

Part A (in process, no DDS): the recorder's write path — the callback the recorder node
gives each raw subscription (``RecorderCore``: clock read, ``BagWriter.write``, counter) —
fed pre-serialised CDR bytes, against the ``rosbags`` MCAP writer (``rosbags.rosbag2.Writer``,
version 9) fed the same bytes.  Target: ratio >= 0.5.  ``BagWriter`` writes through the
public API of ``mcap.writer.Writer`` only (``add_message`` per message); the column "mcap
Writer alone" is that API called directly with the same bytes and chunk settings, i.e. the
ceiling of any writer built on it, so the recorder's own cost is the gap between the two.

Part B (``--dds``, across processes on loopback): a publisher process sends N messages
as fast as it can (reliable, keep-all) to (1) a process that only takes the raw samples and
counts them (the DDS reception ceiling) and (2) the recorder process writing the bag.  The
recorder rate is the number of recorded messages over the span of their log times; the
ratio to (1) is the cost of recording on top of reception, and every run checks that the
bag holds all N messages.

Usage::

    python bench/bench_recorder.py                 # part A
    python bench/bench_recorder.py --dds           # parts A and B
    python bench/bench_recorder.py --n 200000 --repeat 5
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np


def payloads(n: int, seed: int = 0) -> dict[str, list[bytes]]:
    """Pre-serialised CDR of two message sizes, like the DFIM node topics."""
    from fdi_monitor.bag.cdr import serialize
    from fdi_monitor.bag.schema import jazzy_typestore

    T = jazzy_typestore().types
    rng = np.random.default_rng(seed)
    vec, imu = [], []
    for i in range(n):
        h = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](i // 1000, i % 1000), "dfim")
        vec.append(serialize(T["geometry_msgs/msg/Vector3Stamped"](
            h, T["geometry_msgs/msg/Vector3"](*rng.normal(size=3)))))
    cov = np.zeros(9)
    for i in range(n):
        h = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](i // 1000, i % 1000), "sat")
        imu.append(serialize(T["sensor_msgs/msg/Imu"](
            h, T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0), cov,
            T["geometry_msgs/msg/Vector3"](*rng.normal(size=3)), cov,
            T["geometry_msgs/msg/Vector3"](*rng.normal(size=3)), cov)))
    return {"geometry_msgs/msg/Vector3Stamped": vec, "sensor_msgs/msg/Imu": imu}


def run_rosbags(path: Path, msgtype: str, data: list[bytes], compression: str) -> float:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from fdi_monitor.bag.schema import jazzy_typestore

    ts = jazzy_typestore()              # built once, outside the timed region
    t0 = time.perf_counter()
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == "zstd":  # rosbags' MCAP writer compresses chunks with zstd (STORAGE mode)
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    w.open()
    c = w.add_connection("/bench", msgtype, typestore=ts)
    write = w.write
    base = 1_700_000_000_000_000_000
    for i, d in enumerate(data):
        write(c, base + i * 1000, d)
    w.close()
    return len(data) / (time.perf_counter() - t0)


def run_ours(path: Path, msgtype: str, data: list[bytes], compression: str,
             snapshot: bool = False) -> float:
    from fdi_monitor.bag import BagWriter, QosProfile, SnapshotConfig, schema_from_typestore
    from fdi_monitor.nodes.recorder import RecorderCore

    t0 = time.perf_counter()
    writer = BagWriter(path, compression=compression)
    core = RecorderCore(writer, SnapshotConfig(pre_s=10.0, post_s=5.0) if snapshot else None,
                        path.parent / "snaps")
    cb = core.add_topic("/bench", schema_from_typestore(msgtype), [QosProfile()])
    for d in data:
        cb(d)
    core.close()
    return len(data) / (time.perf_counter() - t0)


def run_mcap_writer(path: Path, msgtype: str, data: list[bytes], compression: str) -> float:
    """``mcap.writer.Writer`` alone: register one schema and channel, ``add_message`` each
    message, ``finish`` (the ceiling of a writer on mcap's public API)."""
    from mcap.writer import CompressionType, Writer
    from fdi_monitor.bag import schema_from_typestore

    schema = schema_from_typestore(msgtype)
    t0 = time.perf_counter()
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD if compression == "zstd"
                   else CompressionType.NONE)
        w.start(profile="ros2")
        sid = w.register_schema(schema.name, "ros2msg", schema.definition.encode())
        cid = w.register_channel("/bench", "cdr", sid)
        add = w.add_message
        base = 1_700_000_000_000_000_000
        for i, d in enumerate(data):
            t = base + i * 1000
            add(cid, t, d, t)
        w.finish()
    return len(data) / (time.perf_counter() - t0)


def part_a(n: int, repeat: int) -> list[tuple]:
    data = payloads(n)
    rows = []
    for msgtype, items in data.items():
        size = len(items[0])
        for comp in ("none", "zstd"):
            ref, ours, snap, floor = [], [], [], []
            for r in range(repeat):
                d = Path(tempfile.mkdtemp(prefix="bench_rec_"))
                try:
                    # interleave the writers so that drift of the machine hits both alike
                    ref.append(run_rosbags(d / "rosbags", msgtype, items, comp))
                    ours.append(run_ours(d / "ours", msgtype, items, comp))
                    snap.append(run_ours(d / "ours_snap", msgtype, items, comp, snapshot=True))
                    floor.append(run_mcap_writer(d / "mcap.mcap", msgtype, items, comp))
                finally:
                    shutil.rmtree(d, ignore_errors=True)
            rr, ro, rs, rf = (statistics.median(x) for x in (ref, ours, snap, floor))
            rows.append((msgtype.split("/")[-1], size, comp, rr, ro, ro / rr, rs / rr, rf / rr))
    print(f"\nPart A: write path, {n} pre-serialised messages, median of {repeat} runs")
    print(f"{'type':<16}{'bytes':>6} {'chunks':<6}{'rosbags msg/s':>15}{'recorder msg/s':>16}"
          f"{'ratio':>7}{'ratio w/ snapshot ring':>24}{'mcap Writer alone':>19}")
    for t, size, comp, rr, ro, ratio, rsr, rfr in rows:
        print(f"{t:<16}{size:>6} {comp:<6}{rr:>15,.0f}{ro:>16,.0f}{ratio:>7.2f}{rsr:>24.2f}"
              f"{rfr:>19.2f}")
    return rows


_PUB = textwrap.dedent("""
    import sys, time
    from fdi_monitor import runtime
    n, subs = int(sys.argv[1]), int(sys.argv[2])
    runtime.init(["bench_pub"])
    M = runtime.messages()
    node = runtime.create_node("bench_pub")
    pub = node.create_publisher(M.geometry_msgs.Vector3Stamped, "/bench/vec",
                                runtime.qos.RELIABLE_KEEP_ALL)
    end = time.monotonic() + 30
    while pub.get_subscription_count() < subs and time.monotonic() < end:
        time.sleep(0.02)
    m = M.geometry_msgs.Vector3Stamped()
    m.header.frame_id = "dfim"
    data = m.serialize(use_version_2=False)
    t0 = time.perf_counter()
    for i in range(n):
        pub.publish(data)
    pub.wait_for_acknowledgments(60.0)
    print("rate", n / (time.perf_counter() - t0), flush=True)
    runtime.shutdown()
""")

_COUNT = textwrap.dedent("""
    import sys, time
    from fdi_monitor import runtime
    n = int(sys.argv[1])
    runtime.init(["bench_count"])
    M = runtime.messages()
    node = runtime.create_node("bench_count")
    times = []
    node.create_subscription(M.geometry_msgs.Vector3Stamped, "/bench/vec",
                             lambda d: times.append(time.time_ns()),
                             runtime.qos.RELIABLE_KEEP_ALL, raw=True)
    runtime.spin_until(lambda: len(times) >= n, node, timeout_sec=120)
    span = (times[-1] - times[0]) / 1e9 if len(times) > 1 else float("nan")
    print("count", len(times), (len(times) - 1) / span, flush=True)
    runtime.shutdown()
""")


def _env() -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    return env


def _dds_once(n: int, mode: str, workdir: Path) -> tuple[float, float, int]:
    """Returns (publisher rate, receiver rate, messages received)."""
    env = _env()
    if mode == "count":
        rx = subprocess.Popen([sys.executable, "-c", _COUNT, str(n)], env=env,
                              stdout=subprocess.PIPE, text=True)
    else:
        rx = subprocess.Popen([sys.executable, "-m", "fdi_monitor.nodes.recorder",
                               "--ros-args", "-p", "output:=bag", "-p", "topics:=['/bench/vec']",
                               "-p", "discovery_period:=0.1"], cwd=workdir, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pub = subprocess.run([sys.executable, "-c", _PUB, str(n), "1"], env=env,
                         capture_output=True, text=True, timeout=300)
    pub_rate = float(pub.stdout.split()[-1])
    if mode == "count":
        out, _ = rx.communicate(timeout=120)
        _, count, rate = out.split()
        return pub_rate, float(rate), int(count)
    rx.send_signal(signal.SIGINT)
    rx.communicate(timeout=120)
    from fdi_monitor.bag import BagReader

    ts = [m.timestamp for m in BagReader(workdir / "bag").messages()]
    return pub_rate, (len(ts) - 1) / ((ts[-1] - ts[0]) / 1e9), len(ts)


def part_b(n: int, repeat: int, rosbags_rate: float) -> None:
    rows = {"count": [], "record": []}
    for r in range(repeat):
        for mode in ("count", "record"):
            d = Path(tempfile.mkdtemp(prefix="bench_rec_dds_"))
            try:
                rows[mode].append(_dds_once(n, mode, d))
            finally:
                shutil.rmtree(d, ignore_errors=True)
    print(f"\nPart B: across processes over DDS (loopback), {n} Vector3Stamped, "
          f"median of {repeat} runs")
    med = {k: [statistics.median(x[i] for x in v) for i in range(3)] for k, v in rows.items()}
    for mode, (pub_rate, rx_rate, count) in med.items():
        label = "raw take + count" if mode == "count" else "recorder (bag)"
        print(f"  {label:<18} publisher {pub_rate:>9,.0f} msg/s   receiver {rx_rate:>9,.0f} msg/s"
              f"   received {int(count)}/{n}")
    lossless = all(int(x[2]) == n for x in rows["record"])
    print(f"  recorder / raw-take ratio: {med['record'][1] / med['count'][1]:.2f}   "
          f"recorder / rosbags-writer ratio: {med['record'][1] / rosbags_rate:.2f}   "
          f"every message recorded in every run: {lossless}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100_000, help="messages per run (part A)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dds", action="store_true", help="also run part B (processes over DDS)")
    ap.add_argument("--dds-n", type=int, default=50_000, help="messages per run (part B)")
    args = ap.parse_args(argv)
    rows = part_a(args.n, args.repeat)
    worst = min(r[5] for r in rows)
    verdict = "met" if worst >= 0.5 else f"missed by {0.5 - worst:.2f}"
    print(f"worst recorder/rosbags ratio: {worst:.2f} (target >= 0.5: {verdict}; mcap's public "
          f"Writer API alone reaches {min(r[7] for r in rows):.2f} at worst)")
    if args.dds:
        ref = next(r[3] for r in rows if r[0] == "Vector3Stamped" and r[2] == "none")
        part_b(args.dds_n, args.repeat, ref)
    return 0


if __name__ == "__main__":
    sys.exit(main())
