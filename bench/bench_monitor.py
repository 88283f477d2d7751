"""Throughput of the fault monitor (evaluation + isolation on top of the observer), streaming
and batch, on a simulated record with a shipped monitor: DFIM (config/dfim_monitor.yaml, PI
multi-observer, 1 kHz) or satellite (config/satellite_monitor.yaml, descriptor observer,
500 Hz).

Prints absolute figures for orientation and, as the comparable numbers, ratios measured in
this run: monitor step / observer step, the monitor's own per-sample overhead (monitor step
minus observer step), batch vs step, and the observer node's middleware-free per-sample path
(``ObserverCore.offer``: input guard + monitor step + diagnostics bookkeeping).

    .venv/bin/python bench/bench_monitor.py [--plant dfim|satellite] [--duration 20]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from _records import simulated_record   # bench/ is on sys.path when run as a script


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--plant", choices=("dfim", "satellite"), default="dfim")
    args = parser.parse_args()
    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.resources import config_path

    mon = load_monitor(config_path(f"{args.plant}_monitor.yaml"))
    t, U, Y = simulated_record(args.plant, args.duration)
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
    # the observer node's per-sample path without middleware: guard, monitor step, bookkeeping
    from fdi_monitor.pipeline.core import ObserverCore

    core = ObserverCore(mon, mon.channels, mon.sample_time)
    t_ns = np.round(np.asarray(t) * 1e9).astype(np.int64).tolist()
    for k in range(10):
        core.offer(t_ns[k], U[k], Y[k])
    t0 = time.perf_counter()
    for k in range(10, K):
        core.offer(t_ns[k], U[k], Y[k])
    tc = (time.perf_counter() - t0) / (K - 10)
    kind = f"{getattr(obs, 'backend', '')} {type(obs).__name__}".strip()
    print(f"plant {args.plant}: {K} samples ({kind}, {getattr(obs, 'n_models', '?')} local models)")
    print(f"monitor batch: {K / tb / 1e6:.2f} M samples/s; monitor step: {ts / K * 1e6:.1f} µs/sample; "
          f"observer step alone: {to / K * 1e6:.1f} µs/sample")
    print(f"monitor overhead per step (monitor − observer): {(ts - to) / K * 1e6:.1f} µs/sample")
    print(f"ratio monitor step / observer step: {ts / to:.2f}")
    print(f"ObserverCore.offer (node core, default diagnostics period): {tc * 1e6:.1f} µs/sample; "
          f"ratio to monitor step: {tc / (ts / K):.2f}")
    print(f"ratio monitor step time / monitor batch time per sample: {ts / tb:.0f}")


if __name__ == "__main__":
    main()
