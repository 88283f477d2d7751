"""Design of the DFIM monitor's load rule (docs/validity.md, "The unmeasured load").

On fault-free *design* records only (seeds dfim_fdi.robustness.DESIGN_SEEDS: 610, 611; nominal
load, +50 % mean load, 0/3 N·m; 60 s each), :func:`dfim_fdi.robustness.design_load_rule`
chooses the ``validity.disturbance`` section; it is printed, and written into
dfim_fdi.monitor_design.LOAD_RULE by hand.  Usage: ``python bench/design_load_rule.py``.
"""
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from dfim_fdi import robustness as rb  # noqa: E402
from fdi_monitor.resources import config_path  # noqa: E402

res = rb.design_load_rule(config_path("dfim_monitor.yaml"), rb.DESIGN_SEEDS, log=lambda m: print(m, file=sys.stderr))
print(res["disturbance"])
