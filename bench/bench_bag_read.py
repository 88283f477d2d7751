"""Offline bag reading: a bag's two input topics to numpy columns, as ratios measured in one
run.

The bag: ``--n`` samples (default 60 000, one minute at 1 kHz) of the DFIM observer's two
inputs, ``geometry_msgs/msg/Vector3Stamped`` measurements and inputs, interleaved as the
recorder stores them, zstd chunks of 1 MiB (the recorder's defaults), written with
``BagWriter`` from messages made by ``encode_columns`` (whose speed is printed too).

Timed, each the median of ``--repeat`` runs:

* **mcap reader** — the reference: ``mcap.reader.make_reader(f).iter_messages(
  log_time_order=False)`` (its fastest mode) over the bag, touching each message's bytes
  and nothing else (no decoding);
* **read_topic_columns** — both topics in one pass, decoded to ``TopicColumns`` (header
  stamps, log times, the three vector fields);
* **read_columns x 2** — the same, one call per topic (two passes over the file);
* **rosbags deserialise** — the raw iteration plus ``rosbags``' per-message
  ``deserialize_cdr`` and the three fields, i.e. what a per-message decoder costs.

Samples/s counts samples of one topic (a sample = one measurement + one input message).
Target: read_columns on both topics >= 100 000 samples/s end to end.

Usage::

    python bench/bench_bag_read.py [--n 60000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TOPICS = ("/dfim/measurements", "/dfim/inputs")
TYPE = "geometry_msgs/msg/Vector3Stamped"
FIELDS = ("vector.x", "vector.y", "vector.z")


def make_bag(path: Path, n: int, seed: int = 0) -> float:
    """Write the benchmark bag; returns the seconds ``encode_columns`` took for both
    topics."""
    from fdi_monitor.bag import BagWriter, QosProfile
    from fdi_monitor.bag.columns import encode_columns

    rng = np.random.default_rng(seed)
    stamp = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    t0 = time.perf_counter()
    meas = encode_columns(TYPE, "dfim", stamp, rng.normal(size=(n, 3)), FIELDS)
    inp = encode_columns(TYPE, "dfim", stamp, rng.normal(size=(n, 3)), FIELDS)
    t_enc = time.perf_counter() - t0
    with BagWriter(path, compression="zstd", max_chunk_age_s=None) as w:
        cm = w.add_topic(TOPICS[0], TYPE, [QosProfile()])
        ci = w.add_topic(TOPICS[1], TYPE, [QosProfile()])
        for k in range(n):
            t = int(stamp[k])
            w.write(ci, t + 20_000, inp[k])
            w.write(cm, t + 30_000, meas[k])
    return t_enc


def run_mcap(path: Path) -> float:
    from mcap.reader import make_reader

    f = next(path.glob("*.mcap"))
    t0 = time.perf_counter()
    total = 0
    with open(f, "rb") as fh:
        # the bag holds only the two topics; no topic filter and storage order: the
        # fastest way the mcap reader has to hand out every message
        for _schema, _channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            total += len(msg.data)
    assert total > 0
    return time.perf_counter() - t0


def run_rosbags(path: Path) -> float:
    from mcap.reader import make_reader

    from fdi_monitor.bag.schema import jazzy_typestore

    store = jazzy_typestore()
    f = next(path.glob("*.mcap"))
    t0 = time.perf_counter()
    rows = []
    with open(f, "rb") as fh:
        for _schema, _channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            m = store.deserialize_cdr(msg.data, TYPE)
            rows.append((m.header.stamp.sec, m.header.stamp.nanosec, m.vector.x, m.vector.y,
                         m.vector.z))
    np.asarray(rows)
    return time.perf_counter() - t0


def run_columns_once(path: Path) -> float:
    from fdi_monitor.bag.columns import read_topic_columns

    t0 = time.perf_counter()
    cols = read_topic_columns(path, {t: FIELDS for t in TOPICS})
    assert all(c.values.shape[1] == 3 for c in cols.values())
    return time.perf_counter() - t0


def run_columns_twice(path: Path) -> float:
    from fdi_monitor.bag.columns import read_columns

    t0 = time.perf_counter()
    for t in TOPICS:
        read_columns(path, t, FIELDS)
    return time.perf_counter() - t0


def check(path: Path, n: int) -> None:
    """The columns equal what rosbags decodes, message for message (a benchmark of wrong
    numbers would be worthless)."""
    from mcap.reader import make_reader

    from fdi_monitor.bag.columns import read_topic_columns
    from fdi_monitor.bag.schema import jazzy_typestore

    store = jazzy_typestore()
    cols = read_topic_columns(path, {t: FIELDS for t in TOPICS})
    f = next(path.glob("*.mcap"))
    for topic in TOPICS:
        with open(f, "rb") as fh:
            ref = [(msg.log_time, store.deserialize_cdr(msg.data, TYPE))
                   for _s, _c, msg in make_reader(fh).iter_messages(topics=[topic])]
        if True:
            c = cols[topic]
            assert len(c) == len(ref) == n, (len(c), len(ref), n)
            assert np.array_equal(c.log_time_ns, [t for t, _ in ref])
            assert np.array_equal(c.stamp_ns, [m.header.stamp.sec * 10**9
                                               + m.header.stamp.nanosec for _, m in ref])
            assert np.array_equal(c.values, [[m.vector.x, m.vector.y, m.vector.z]
                                             for _, m in ref])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=60_000, help="samples per topic")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench_bag_read_"))
    try:
        bag = work / "bag"
        t_enc = make_bag(bag, args.n)
        check(bag, args.n)
        runs: dict[str, list[float]] = {k: [] for k in
                                        ("mcap", "once", "twice", "rosbags")}
        for _ in range(args.repeat):  # interleaved so that drift of the machine hits all
            runs["mcap"].append(run_mcap(bag))
            runs["once"].append(run_columns_once(bag))
            runs["twice"].append(run_columns_twice(bag))
            runs["rosbags"].append(run_rosbags(bag))
        med = {k: statistics.median(v) for k, v in runs.items()}
        n = args.n
        print(f"bag: {n} samples x 2 topics ({TYPE}), zstd; median of {args.repeat} runs")
        print(f"{'reader':<34}{'seconds':>9}{'samples/s':>12}{'vs mcap reader':>16}")
        labels = {"mcap": "mcap reader, raw bytes only",
                  "once": "read_topic_columns (1 pass)",
                  "twice": "read_columns x 2 topics",
                  "rosbags": "mcap reader + rosbags deserialise"}
        for k in ("mcap", "once", "twice", "rosbags"):
            print(f"{labels[k]:<34}{med[k]:>9.3f}{n / med[k]:>12,.0f}"
                  f"{med['mcap'] / med[k]:>15.2f}x")
        print(f"encode_columns: {2 * n} messages in {t_enc:.3f} s "
              f"({2 * n / t_enc:,.0f} msg/s)")
        worst = n / max(med["once"], med["twice"])
        print(f"read_columns on both topics: {worst:,.0f} samples/s (target >= 100,000)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
