"""Design of the DFIM monitor's self-releasing latch (docs/detection.md section 1).

On the design records only (dfim_fdi.robustness.DESIGN_SEEDS, the persistent design conditions
plus steps of 20x the minimal detectable size), for each hysteresis and release time: the most
ERROR episodes per persistent fault, the longest release lag after a fault's end, and how many
latches are still set at the end of a run.  Usage: ``python bench/design_latch.py``.
"""
import sys
import numpy as np, yaml
from dfim_fdi import robustness as rb
from fdi_monitor.monitor import monitor_from_config
from fdi_monitor.resources import config_path

path = config_path("dfim_monitor.yaml"); doc = yaml.safe_load(path.read_text())
conds = [c for c in rb.design_conditions() if c["persistent"]]
# plus large steps (20x the minimal detectable size), as a demo-like design case
for j in range(3):
    conds.append(dict(conds[0], name=f"step 20x {rb.CHANNELS[j]}", kind="step", faults=rb._step(j, 20 * rb.MDF[j]), persistent=True))
jobs = [dict(c, seed=int(s)) for c in conds for s in rb.DESIGN_SEEDS]
runs = rb.simulate_many(jobs, processes=1)
print(len(runs), "design runs", file=sys.stderr)
for h in (0.5, 0.7, 0.8, 0.9, 1.0):
    for r in (0.5, 1.0, 1.5, 2.0, 3.0):
        ev = dict(doc["evaluation"], latch=True, release_after_s=r, hysteresis=h)
        mon = monitor_from_config(dict(doc, evaluation=ev), path.parent)
        worst_ep, worst_lag, stuck = 0, 0.0, 0
        for job, run in zip(jobs, runs):
            out = rb.monitor_run(mon, run)
            t = run["t"]; D = np.asarray(out["detected"], bool)
            for name, spec in job["faults"].items():
                j = rb.CHANNELS.index(name); a, b = spec.get("start", rb.ONSET), spec.get("end", rb.FAULT_END)
                win = (t >= a) & (t < b + 3.0)
                ep = int(rb._rises(D[:, j])[win].sum()); worst_ep = max(worst_ep, ep)
                after = D[:, j] & (t >= b)
                if after.any():
                    lag = t[after][-1] - b
                    if D[-1, j]: stuck += 1
                    worst_lag = max(worst_lag, lag)
        print(f"hysteresis {h:.1f} release_after {r:.1f}: max episodes/fault {worst_ep}, max release lag {worst_lag:.2f} s, still latched at run end {stuck}", flush=True)
