"""Throughput of the fault monitor (evaluation + isolation on top of the observer), streaming
and batch, on a simulated DFIM record with the shipped monitor (config/dfim_monitor.yaml).

Prints absolute figures for orientation and, as the comparable numbers, ratios measured in
this run: monitor step / observer step, and batch vs step.

    .venv/bin/python bench/bench_monitor.py [--duration 20]
"""
from __future__ import annotations

import argparse
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds (1 kHz)")
    args = parser.parse_args()
    from dfim_fdi import monitor_design as md
    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.resources import config_path

    mon = load_monitor(config_path("dfim_monitor.yaml"))
    run = md.simulate({"seed": 5, "duration": args.duration})
    t, U, Y = run["t"], run["u"], run["y"]
    K = len(t)
    # warm-up (numba compilation) on a few samples of both paths
    mon.reset(U[0], Y[0])
    mon.run_batch(t[:10], U[:10], Y[:10])
    for k in range(10):
        mon.step(t[k], U[k], Y[k])
    mon.observer.step(U[0], Y[0])

    mon.reset(U[0], Y[0])
    t0 = time.perf_counter()
    mon.run_batch(t, U, Y)
    tb = time.perf_counter() - t0
    mon.reset(U[0], Y[0])
    t0 = time.perf_counter()
    for k in range(K):
        mon.step(t[k], U[k], Y[k])
    ts = time.perf_counter() - t0
    obs = mon.observer
    obs.reset(U[0], Y[0])
    t0 = time.perf_counter()
    for k in range(K):
        obs.step(U[k], Y[k])
    to = time.perf_counter() - t0
    print(f"samples: {K} ({obs.backend} observer backend, {obs.n_models} local models)")
    print(f"monitor batch: {K / tb / 1e6:.2f} M samples/s; monitor step: {ts / K * 1e6:.1f} µs/sample; "
          f"observer step alone: {to / K * 1e6:.1f} µs/sample")
    print(f"ratio monitor step / observer step: {ts / to:.1f}")
    print(f"ratio monitor step time / monitor batch time per sample: {ts / tb:.0f}")


if __name__ == "__main__":
    main()
