"""Design of the DFIM monitor's self-releasing latch (docs/detection.md section 1).

On the design records only (seeds 610-613: dfim_fdi.robustness.DESIGN_SEEDS and two more used
nowhere else; the persistent design conditions plus steps of 20x the minimal detectable size),
for each hysteresis and release time: the most ERROR episodes per persistent fault
(faults >= 2x the minimal detectable size, and 1x steps apart), the longest release lag after
a fault's end, and how many latches are still set at the end of a run.
Usage: ``python bench/design_latch.py [--quick]`` (``--quick``: hysteresis 0.8 only).
"""
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from dfim_fdi import robustness as rb  # noqa: E402
from fdi_monitor.monitor import monitor_from_config  # noqa: E402
from fdi_monitor.resources import config_path  # noqa: E402

SEEDS = tuple(rb.DESIGN_SEEDS) + (612, 613)
quick = "--quick" in sys.argv
path = config_path("dfim_monitor.yaml")
doc = yaml.safe_load(path.read_text())
conds = [c for c in rb.design_conditions() if c["persistent"]]
# plus large steps (20x the minimal detectable size), as a demo-like design case
for j in range(3):
    conds.append(dict(conds[0], name=f"step 20x {rb.CHANNELS[j]}", kind="step", faults=rb._step(j, 20 * rb.MDF[j]),
                      persistent=True))
jobs = [dict(c, seed=int(s)) for c in conds for s in SEEDS]
runs = rb.simulate_many(jobs, processes=1)
print(len(runs), "design runs, seeds", list(SEEDS), file=sys.stderr)


def size(name):
    for tok in name.split():
        if tok.endswith("x") and tok[:-1].replace(".", "", 1).isdigit():
            return float(tok[:-1])
    return 5.0


grid = [(0.8, r, None) for r in (1.0, 1.5, 2.0, 3.0)]
if not quick:
    grid = [(h, r, None) for h in (0.7, 0.9) for r in (1.0, 1.5, 2.0, 3.0)] + grid
for h, r, m in grid:
    ev = dict(doc["evaluation"], latch=True, release_after_s=r, hysteresis=h)
    mon = monitor_from_config(dict(doc, evaluation=ev), path.parent)
    worst_ep, worst_small, worst_lag, worst_lag_big, stuck, outside = 0, 0, 0.0, 0.0, 0, 0
    for job, run in zip(jobs, runs):
        out = rb.monitor_run(mon, run)
        t = run["t"]
        D = np.asarray(out["detected"], bool)
        sc = rb.score_run(job, run, out, r)
        outside += sc["error_episodes_outside"]
        for name, spec in job["faults"].items():
            j = rb.CHANNELS.index(name)
            a, b = spec.get("start", rb.ONSET), spec.get("end", rb.FAULT_END)
            win = (t >= a) & (t < b + 3.0 + r)
            ep = int(rb._rises(D[:, j])[win].sum())
            if size(job["name"]) >= 2.0:
                worst_ep = max(worst_ep, ep)
            else:
                worst_small = max(worst_small, ep)
            after = D[:, j] & (t >= b)
            if after.any():
                lag = t[after][-1] - b
                if D[-1, j]:
                    stuck += 1
                worst_lag = max(worst_lag, lag)
                if size(job["name"]) >= 5.0:
                    worst_lag_big = max(worst_lag_big, lag)
    print(f"hysteresis {h:.1f} release_after {r:.1f}: max episodes/fault >= 2x {worst_ep}, "
          f"1x {worst_small}; max release lag {worst_lag:.2f} s (faults >= 5x: {worst_lag_big:.2f} s); "
          f"still latched at run end {stuck}; ERROR episodes outside faults {outside}", flush=True)
