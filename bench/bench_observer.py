#!/usr/bin/env python3
"""Speed of the DFIM adaptive PI multiobserver (6 local models, 3 outputs; paper [DFIM] eq. (32)).

Measures, in one run and on one core:

* the plain reference implementation of eq. (32) (:func:`reference_step`, the test oracle);
* the streaming ``step`` (one Python call per sample, fresh result arrays every call);
* ``run_batch`` over a whole record (allocation of the outputs included);

for the channel-decoupled kernel (the channel-decoupled structure of the published models) and the general
kernel, with adaptive validities (eq. 31, σ = 30·[20, 5, 10]) and with membership validities.
Every figure is printed with its ratio to the reference measured in the same run, and the fast
paths are checked against the reference (max |difference| on the first samples).

CPU time (``time.process_time``) is reported next to wall time because the machine may be
shared; the best of ``--repeat`` runs is kept.

Usage::

    .venv/bin/python bench/bench_observer.py [--samples 200000] [--repeat 5] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from dfim_fdi.published_plant import (d1_faults, d1_input, plant_validities, published_gains,
                                      published_models, simulate_plant)
from fdi_monitor.observers.pi_multiobserver import PIMultiObserver

SIGMA = 30 * np.array([20.0, 5.0, 10.0])


def _timed(fn, repeat: int) -> tuple[float, float]:
    """Best (wall, cpu) seconds over ``repeat`` calls."""
    best_w, best_c = float("inf"), float("inf")
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        best_w = min(best_w, time.perf_counter() - w0)
        best_c = min(best_c, time.process_time() - c0)
    return best_w, best_c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=200_000, help="batch record length (default 200000)")
    ap.add_argument("--stream-samples", type=int, default=50_000, help="streaming samples timed (default 50000)")
    ap.add_argument("--ref-samples", type=int, default=2_000, help="reference samples timed (default 2000)")
    ap.add_argument("--repeat", type=int, default=5, help="best of this many runs (default 5)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)

    model = published_models(validity=True)
    gains = published_gains()
    t, u = d1_input(args.samples * 1e-3)
    Vs = plant_validities(model, u, switching=True)
    y = simulate_plant(model, u, Vs, d1_faults(t, "sinusoid"))
    K = len(t)
    nref = min(args.ref_samples, K)
    nst = min(args.stream_samples, K)
    rows = []

    def make(backend, validity):
        obs = PIMultiObserver(model, gains, validity=validity, adaptive={"sigma": SIGMA}, backend=backend)
        obs.reset(u[0], y[0])
        return obs

    results = {}
    for validity in ("adaptive", "membership"):
        ref = make("reference", validity)
        st0 = ref.get_state()

        def run_ref():
            ref.set_state(st0)
            for k in range(nref):
                ref.step(u[k], y[k])

        w, c = _timed(run_ref, max(1, args.repeat // 2))
        ref_us = c / nref * 1e6
        ref.set_state(st0)
        ref_out = ref.run_batch(u[:nref], y[:nref])
        results[(validity, "reference")] = {"step_us_cpu": ref_us, "step_us_wall": w / nref * 1e6}
        rows.append((validity, "reference", ref_us, ref_us, 1 / ref_us, None, 1.0, 1.0, 0.0))
        for backend in ("decoupled", "general"):
            obs = make(backend, validity)
            st = obs.get_state()
            out = obs.run_batch(u[:nref], y[:nref])           # also compiles / loads the kernels
            err = max(float(np.max(np.abs(getattr(out, f) - getattr(ref_out, f))))
                      for f in ("x_hat", "y_hat", "f_hat", "residual", "fault_signal", "validities"))
            uu, yy = list(u[:nst]), list(y[:nst])

            def run_stream():
                obs.set_state(st)
                step = obs.step
                for k in range(nst):
                    step(uu[k], yy[k])

            ws, cs = _timed(run_stream, args.repeat)

            def run_stream_read():
                obs.set_state(st)
                step = obs.step
                for k in range(nst):
                    r = step(uu[k], yy[k])
                    (r.x_hat, r.y_hat, r.f_hat, r.residual, r.fault_signal, r.validities)

            wr, cr = _timed(run_stream_read, args.repeat)

            def run_batch():
                obs.set_state(st)
                obs.run_batch(u, y)

            wb, cb = _timed(run_batch, args.repeat)
            step_us = cs / nst * 1e6
            batch_msps = K / cb / 1e6
            results[(validity, backend)] = {"step_us_cpu": step_us, "step_us_wall": ws / nst * 1e6,
                                            "step_read_all_us_cpu": cr / nst * 1e6,
                                            "batch_Msps_cpu": batch_msps, "batch_Msps_wall": K / wb / 1e6,
                                            "step_speedup_vs_reference": ref_us / step_us,
                                            "batch_speedup_vs_reference": batch_msps * ref_us,
                                            "max_abs_diff_vs_reference": err}
            rows.append((validity, backend, step_us, cr / nst * 1e6, batch_msps, K / wb / 1e6,
                         ref_us / step_us, batch_msps * ref_us, err))

    print(f"# PI multiobserver speed: N = 6 local models, p = 3 outputs, K = {K} samples "
          f"(load average {os.getloadavg()[0]:.1f}, {platform.processor() or platform.machine()})")
    print("| validity | implementation | step µs/sample (cpu) | step + read all fields µs (cpu) | batch M samples/s (cpu) "
          "| batch M/s (wall) | step ×ref | batch ×ref | max |Δ| vs reference |")
    print("|---|---|---|---|---|---|---|---|---|")
    for v, b, s, sw, bm, bw, rs, rb, e in rows:
        if b == "reference":
            print(f"| {v} | reference (eq. 32, numpy) | {s:.1f} | {s:.1f} | {bm:.4f} | – | 1 | 1 | – |")
        else:
            print(f"| {v} | {b} | {s:.2f} | {sw:.2f} | {bm:.2f} | {bw:.2f} | {rs:.0f} | {rb:.0f} | {e:.1e} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({f"{v}/{b}": r for (v, b), r in results.items()}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
