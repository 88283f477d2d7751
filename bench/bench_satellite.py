"""Speed of the satellite descriptor observers and their LMI synthesis (docs/method.md §5.6).

    .venv/bin/python bench/bench_satellite.py [--duration 120] [--steps 20000] [--repeat 3]

Prints, all measured in this run on one core:

* LMI (21) + disk synthesis time for the 8-rule model: PMID q = 1, PMID q = 2, PD
  (best of ``--repeat``; build = cvxpy problem construction, solve = Clarabel);
* the streaming ``DescriptorObserver.step`` cost per sample and the ``run_batch``
  throughput, each also as a ratio to a *plain reference step* measured in the same run:
  one Python-level numpy update ``x = A @ x + B @ v`` with a 9×9 ``A`` and 9×6 ``B`` (the
  cheapest conceivable interpreted observer step of the same size);
* the same for the plant (``SatellitePlant.step`` / ``run``) and the real-time factors at the
  2 ms gyro rate.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fdi_monitor.observers.descriptor import DescriptorObserver  # noqa: E402
from fdi_monitor.synthesis.descriptor_lmi import design_descriptor_observer  # noqa: E402
from satellite_fdi.faults import eq31_scenario  # noqa: E402
from satellite_fdi.model import build_ts_model  # noqa: E402
from satellite_fdi.params import SatelliteParameters  # noqa: E402
from satellite_fdi.plant import SatellitePlant  # noqa: E402


def _best(fn, repeat):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        dt = time.perf_counter() - t0
        if dt < best:
            best, out = dt, res
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0, help="batch record length, s")
    ap.add_argument("--steps", type=int, default=20000, help="streaming steps timed")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions (best is kept)")
    args = ap.parse_args()

    model = build_ts_model()
    print("LMI synthesis, 8 rules, disk r = 20, min gamma (Clarabel):")
    designs = {}
    for name, (s, q) in {"PMID q=1": ("pmid", 1), "PMID q=2": ("pmid", 2), "PD": ("pd", 1)}.items():
        design_descriptor_observer(model, s, q)                        # warm imports
        t, (g, c) = _best(lambda: design_descriptor_observer(model, s, q), args.repeat)
        designs[name] = g
        print(f"  {name:9s}: {t:6.3f} s total (build {c.extra['time_build_s']:.3f} s, solve "
              f"{c.extra['time_solve_s']:.3f} s), n_bar = {c.extra['n_bar']}, gamma = {c.gamma:.4f}")

    rec = SatellitePlant(SatelliteParameters(gyro_noise_std=1e-4), eq31_scenario()).run(args.duration)
    K = len(rec)

    # plain reference step: one interpreted numpy update of the same size as PMID q = 2
    rng = np.random.default_rng(0)
    A = rng.normal(size=(9, 9)) * 0.01
    B = rng.normal(size=(9, 6))
    x = np.zeros(9)
    V = np.hstack([rec.u, rec.y])
    n_ref = min(args.steps, K)

    def ref_loop():
        xx = x.copy()
        for k in range(n_ref):
            xx = A @ xx + B @ V[k]
        return xx

    t_ref, _ = _best(ref_loop, args.repeat)
    ref = t_ref / n_ref
    print(f"\nplain reference step (x = A@x + B@v, 9x9, numpy): {ref * 1e6:.2f} us")

    print(f"\nobserver ({K} samples = {args.duration:.0f} s at 2 ms):")
    for name, g in designs.items():
        obs = DescriptorObserver(model, g, 0.002)
        obs.run_batch(rec.u[:10], rec.y[:10])                          # compile / load cache
        n = min(args.steps, K)

        def stream():
            obs.reset()
            for k in range(n):
                obs.step(rec.u[k], rec.y[k])

        def batch():
            obs.reset()
            return obs.run_batch(rec.u, rec.y)

        t_s, _ = _best(stream, args.repeat)
        t_b, _ = _best(batch, args.repeat)
        step = t_s / n
        per = t_b / K
        print(f"  {name:9s}: step {step * 1e6:7.2f} us = {step / ref:5.1f}x reference; batch "
              f"{K / t_b / 1e6:6.2f} M samples/s = {per / ref:6.3f}x reference per sample; "
              f"real-time factor at 2 ms: step {0.002 / step:7.0f}x, batch {0.002 / per:9.0f}x")

    plant = SatellitePlant(SatelliteParameters(gyro_noise_std=1e-4), eq31_scenario())
    plant.run(0.01)
    n = min(args.steps, K)

    def pstep():
        plant.reset()
        for _ in range(n):
            plant.step()

    def prun():
        plant.reset()
        plant.run(args.duration)

    t_s, _ = _best(pstep, args.repeat)
    t_r, _ = _best(prun, args.repeat)
    print(f"\nplant (RK4, dt = 2 ms): step {t_s / n * 1e6:.2f} us = {t_s / n / ref:.1f}x reference; "
          f"run {args.duration:.0f} s in {t_r:.3f} s = {t_r / K / ref:.3f}x reference per sample "
          f"(real-time factor {args.duration / t_r:.0f}x)")


if __name__ == "__main__":
    main()
