"""What waking from idle costs on this machine: the observer node's per-sample work, hot
and after the CPU idled for a while.

At 1 kHz a node idles between two samples.  On a virtual machine whose idle vCPU halts
(and hands the physical core back to the host), the same work then takes several times
longer than in a hot loop (its code and data out of the caches, most likely).
This benchmark measures that factor, in one run, for two workloads:

* ``python op``: ``sum(range(50))``, a few hundred bytecodes of pure interpreter work;
* ``node core``: ``ObserverCore.offer`` on the shipped monitor of ``--plant`` (input guard,
  monitor step, diagnostics bookkeeping: the observer node's work per sample without the
  middleware), fed a simulated record.

Each workload runs ``--samples`` times back to back (hot), and as often with a pause before
every sample: ``time.sleep`` of 10 µs, 100 µs, 300 µs and 1 ms (the CPU may idle), and a
1 ms busy wait (the CPU never idles).  The phases take turns in 20 rounds, so a drift of the
host's load affects them alike.  Printed: the median wall time per sample and its ratio to
the hot figure.  Nothing is asserted; the figures go to docs/nodes.md with this command.

    .venv/bin/python bench/bench_wakeup.py [--plant dfim|satellite] [--samples 2000] [--cpu-latency 0]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from _machine import hold_cpu_latency, idle_summary   # bench/ is on sys.path when run as a script
from _records import simulated_record


def _pause_sleep(seconds: float):
    return lambda: time.sleep(seconds)


def _pause_busy(seconds: float):
    ns = int(seconds * 1e9)

    def wait():
        end = time.perf_counter_ns() + ns
        while time.perf_counter_ns() < end:
            pass
    return wait


def _times_ns(work, pause, samples: int) -> np.ndarray:
    """Wall time of ``work()`` in ns for ``samples`` calls, ``pause()`` before each."""
    clock = time.perf_counter_ns
    times = np.empty(samples)
    for k in range(samples):
        if pause is not None:
            pause()
        t0 = clock()
        work()
        times[k] = clock() - t0
    return times


def _node_core(plant: str, samples: int):
    """``ObserverCore.offer`` of the shipped monitor over a simulated record, one sample per call."""
    from fdi_monitor.monitor import load_monitor
    from fdi_monitor.pipeline.core import ObserverCore
    from fdi_monitor.resources import config_path

    mon = load_monitor(config_path(f"{plant}_monitor.yaml"))
    # enough simulated samples for every phase: 6 phases + warm-up
    duration = (7 * samples + 100) * mon.sample_time
    t, U, Y = simulated_record(plant, duration)
    mon.reset(U[0], Y[0])
    core = ObserverCore(mon, mon.channels, mon.sample_time)
    t_ns = np.round(np.asarray(t) * 1e9).astype(np.int64).tolist()
    U, Y = np.asarray(U), np.asarray(Y)
    k = [0]

    def offer():
        i = k[0]
        core.offer(t_ns[i], U[i], Y[i])
        k[0] = i + 1
    for _ in range(100):   # numba compilation and first-call costs out of the figures
        offer()
    return offer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plant", choices=("dfim", "satellite"), default="dfim")
    parser.add_argument("--samples", type=int, default=2000, help="samples per phase")
    parser.add_argument("--cpu-latency", type=int, default=None, metavar="US",
                        help="hold a PM QoS CPU latency request of US microseconds for the run "
                             "(/dev/cpu_dma_latency; 0 = idle CPUs poll instead of halting; needs root)")
    args = parser.parse_args()
    rounds = 20   # the phases take turns in short rounds (see below)
    if args.samples < rounds:
        parser.error(f"--samples {args.samples}: expected at least {rounds}")
    qos_request = None   # held open until the process exits
    if args.cpu_latency is not None:
        try:
            qos_request = hold_cpu_latency(args.cpu_latency)
        except (OSError, ValueError) as exc:
            parser.error(f"--cpu-latency {args.cpu_latency}: {exc}")
    workloads = {"python op": lambda: sum(range(50)), "node core": _node_core(args.plant, args.samples)}
    pauses = [("back to back (hot)", None), ("after sleep 10 us", _pause_sleep(1e-5)),
              ("after sleep 100 us", _pause_sleep(1e-4)), ("after sleep 300 us", _pause_sleep(3e-4)),
              ("after sleep 1 ms", _pause_sleep(1e-3)), ("after busy wait 1 ms", _pause_busy(1e-3))]
    per_round = args.samples // rounds
    print(f"machine: {idle_summary()}" + ("" if qos_request is None else " (held by this run)"))
    print(f"median wall time per sample, {per_round * rounds} samples per phase in {rounds} rounds "
          f"(node core: ObserverCore.offer, {args.plant} shipped monitor)")
    print(f"  {'':<22}" + "".join(f"{name:>22}" for name in workloads))
    # the phases take turns, so that all of them see the same host load (on a shared machine
    # it drifts over seconds)
    times = {(label, name): [] for label, _ in pauses for name in workloads}
    for _ in range(rounds):
        for label, pause in pauses:
            for name, work in workloads.items():
                times[label, name].append(_times_ns(work, pause, per_round))
    hot = {}
    for label, _ in pauses:
        row = []
        for name in workloads:
            us = float(np.median(np.concatenate(times[label, name]))) * 1e-3
            hot.setdefault(name, us)
            row.append(f"{us:8.1f} us ({us / hot[name]:4.1f}x)")
        print(f"  {label:<22}" + "".join(f"{cell:>22}" for cell in row), flush=True)


if __name__ == "__main__":
    main()
