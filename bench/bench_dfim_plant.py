"""Real-time factor of the DFIM simulator (docs/method.md §2.3): compiled RK4 (numba) vs plain numpy.

    .venv/bin/python bench/bench_dfim_plant.py [--duration 120] [--numpy-duration 2]

Prints simulated seconds per wall-clock second for a 120 s identification run at 1 kHz output
(RK4, h = 100 µs) on one core, the same for the plain-numpy implementation of the same model
on a shorter horizon, their ratio (both measured in this run), and the max difference between
the two over the numpy horizon.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dfim_fdi.plant import DfimSimulator, simulate_block_numpy  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0, help="compiled run length, s")
    ap.add_argument("--numpy-duration", type=float, default=2.0, help="numpy run length, s")
    ap.add_argument("--repeat", type=int, default=3, help="compiled repetitions (best is kept)")
    args = ap.parse_args()

    sim = DfimSimulator(seed=0, scenario="identification")
    sim.run(0.01)                                        # compile / load the numba cache
    best = np.inf
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        run = sim.run(args.duration)
        best = min(best, time.perf_counter() - t0)
    rtf_numba = args.duration / best

    K = int(round(args.numpy_duration / sim.sample_time))
    short = run.slice(0.0, args.numpy_duration)
    x0, i0 = np.array(run.meta["initial_state"]["x"]), run.meta["initial_state"]["integrator"]
    t0 = time.perf_counter()
    y_np, u_np, _, _ = simulate_block_numpy(x0, i0, sim.params, short.omega_ref, short.load_torque,
                                            short.noise + short.faults)
    t_np = time.perf_counter() - t0
    rtf_numpy = args.numpy_duration / t_np
    err = np.abs(y_np - short.y_true[:K]).max(axis=0)
    print(f"compiled RK4 (numba, h=100 us): {args.duration:.0f} s simulated in {best:.3f} s "
          f"-> real-time factor {rtf_numba:.0f}x")
    print(f"plain numpy RK4 (same model):  {args.numpy_duration:.1f} s simulated in {t_np:.2f} s "
          f"-> real-time factor {rtf_numpy:.1f}x")
    print(f"ratio compiled / numpy: {rtf_numba / rtf_numpy:.0f}x")
    print(f"max |numpy - compiled| over {args.numpy_duration:.1f} s (rpm, A, A): "
          + ", ".join(f"{e:.1e}" for e in err))


if __name__ == "__main__":
    main()
