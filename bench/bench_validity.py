"""What the validity rule (operating envelope + plausibility, docs/validity.md) costs per
sample: the shipped DFIM monitor without and with a ``validity`` section, streaming
(``FaultMonitor.step``) and batch (``run_batch``), on one simulated record.

Prints absolute figures for orientation and, as the comparable numbers, ratios measured in
this run (interleaved repetitions, the best of each).

    .venv/bin/python bench/bench_validity.py [--duration 5] [--repeat 3]
"""
from __future__ import annotations

import argparse
import copy
import time

import yaml

from _records import simulated_record   # bench/ is on sys.path when run as a script

VARIANTS = {"plain": None,
            "plausibility": {"envelope": None},
            "envelope": {"envelope": "from_model", "margin": 0.3, "hold_s": 1.0, "plausibility": None},
            "both": {"envelope": "from_model", "margin": 0.3, "hold_s": 1.0}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from fdi_monitor.monitor import monitor_from_config
    from fdi_monitor.resources import config_path

    path = config_path("dfim_monitor.yaml")
    base = yaml.safe_load(path.read_text())
    monitors = {}
    for name, validity in VARIANTS.items():
        doc = copy.deepcopy(base)
        doc.pop("validity", None)
        if validity is not None:
            doc["validity"] = validity
        monitors[name] = monitor_from_config(doc, path.parent)
    t, U, Y = simulated_record("dfim", args.duration)
    K = len(t)
    for mon in monitors.values():   # warm-up (numba compilation)
        mon.reset(U[0], Y[0])
        mon.run_batch(t[:10], U[:10], Y[:10])
        for k in range(10):
            mon.step(t[k], U[k], Y[k])
    step = {n: float("inf") for n in monitors}
    batch = {n: float("inf") for n in monitors}
    for _ in range(args.repeat):
        for name, mon in monitors.items():
            mon.reset(U[0], Y[0])
            t0 = time.perf_counter()
            for k in range(K):
                mon.step(t[k], U[k], Y[k])
            step[name] = min(step[name], (time.perf_counter() - t0) / K)
            mon.reset(U[0], Y[0])
            t0 = time.perf_counter()
            mon.run_batch(t, U, Y)
            batch[name] = min(batch[name], (time.perf_counter() - t0) / K)
    print(f"DFIM monitor, {K} samples, best of {args.repeat}")
    for name in monitors:
        print(f"  {name:13s} step {step[name] * 1e6:7.1f} us/sample ({step[name] / step['plain']:4.2f} x plain)"
              f"   batch {batch[name] * 1e6:6.2f} us/sample ({batch[name] / batch['plain']:4.2f} x plain)")


if __name__ == "__main__":
    main()
