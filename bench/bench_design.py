"""Gain design time: the closed-form sensor-fault H2 design against today's full LMI
formulation, on the same model in the same run.

    nice python bench/bench_design.py [--model config/dfim_multimodel.yaml] [--skip-full]

Prints wall and CPU time (the first call, imports included: what `fdi-monitor design pi` costs), status, trace Z and the certificate's largest recomputed LMI eigenvalue of
each, and the ratio.  The full formulation takes about a minute on an idle core (several on
a shared machine).
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from fdi_monitor.multimodel import DecoupledMultiModel
from fdi_monitor.resources import config_path
from fdi_monitor.synthesis.pi_lmi import design_h2


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=str(config_path("dfim_multimodel.yaml")))
    ap.add_argument("--w-v", type=float, default=10.0)
    ap.add_argument("--skip-full", action="store_true", help="only the closed form")
    a = ap.parse_args()
    m = DecoupledMultiModel.load(a.model)
    print(f"model {a.model}: {m.n_models} local models, {m.n_outputs} outputs, state dims {m.state_dims}")
    rows = {}
    for name in (("sensor_faults",) if a.skip_full else ("sensor_faults", "full")):
        t, cpu = time.perf_counter(), time.process_time()
        g, c = design_h2(m, w_v=a.w_v, formulation=name)
        dt, dcpu = time.perf_counter() - t, time.process_time() - cpu
        rows[name] = dt
        gap = c.extra.get("optimality_gap")
        print(f"{name:14s} {dt:8.2f} s wall ({dcpu:.2f} s CPU)  status={c.status}  trace Z={c.objective:.6g}  "
              f"max LMI eig={max(c.vertex_max_eig):.3g}  certified alpha={c.extra['certified_alpha']:.4g}"
              + (f"  gap to lower bound={gap:.2e}" if gap is not None else "")
              + f"  K_I diag={np.round(np.diag(g.K_I), 6).tolist()}  max|K_P|={np.abs(np.vstack(g.K_P)).max():.2e}")
    if "full" in rows:
        print(f"speed-up full / closed form: {rows['full'] / rows['sensor_faults']:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
