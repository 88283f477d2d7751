"""Offline workflow throughput on one induction-motor bag: raw MCAP reading, decoded aligned
columns (``fdi_monitor.workflow.records.read_record``), and the batch monitor on them.

    nice python bench/bench_workflow.py [--duration 120] [--monitor MONITOR.yaml]

Prints samples/s of each stage and the ratio of the decoded read to reading the same bag's raw
messages with the ``mcap`` reader alone (one sample = one input + one measurement message).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dfim_fdi.im_bags import INPUTS, OUTPUTS, record_bags
from fdi_monitor.workflow import columns
from fdi_monitor.workflow.records import read_record, signals_from_spec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=120.0, help="bag length, s (500 samples/s)")
    ap.add_argument("--monitor", default=None, help="monitor file to run in batch on the columns (optional)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        bag = record_bags(d, [7], a.duration)[0]
        mcap = next(Path(bag).glob("*.mcap"))
        from mcap.reader import make_reader

        t = time.perf_counter()
        with open(mcap, "rb") as fh:
            n_raw = sum(1 for _ in make_reader(fh).iter_messages(topics=["/im/input", "/im/measurement"]))
        t_raw = time.perf_counter() - t
        columns._CACHE.clear()
        t = time.perf_counter()
        rec = read_record(bag, signals_from_spec(INPUTS), signals_from_spec(OUTPUTS))
        t_rec = time.perf_counter() - t
        K = len(rec)
        print(f"bag {a.duration:g} s, {K} samples ({n_raw} input+measurement messages)")
        print(f"  mcap reader alone     {t_raw:7.3f} s  {K / t_raw:10.0f} samples/s")
        print(f"  decoded, aligned      {t_rec:7.3f} s  {K / t_rec:10.0f} samples/s  "
              f"(x{t_rec / t_raw:.2f} the raw read)")
        if a.monitor:
            from fdi_monitor.monitor import load_monitor

            mon = load_monitor(a.monitor)
            t = time.perf_counter()
            mon.reset(rec.u[0], rec.y[0])
            mon.run_batch(rec.t, rec.u, rec.y)
            t_mon = time.perf_counter() - t
            print(f"  batch monitor         {t_mon:7.3f} s  {K / t_mon:10.0f} samples/s")
            print(f"  end to end            {t_rec + t_mon:7.3f} s  {K / (t_rec + t_mon):10.0f} samples/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
