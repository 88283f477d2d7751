"""Design of the DFIM monitor's load rule (docs/validity.md, "The unmeasured load").

On fault-free *design* records only: :func:`dfim_fdi.robustness.design_load_rule` chooses the
``validity.disturbance`` section (seeds dfim_fdi.robustness.DESIGN_SEEDS: 610, 611; nominal
load, +50 % mean load, 0/3 N·m; 60 s each), then :func:`dfim_fdi.robustness.design_load_transient`
its ``transient`` part for the speed channel (seeds TRANSIENT_DESIGN_SEEDS: 610, 611, 2030-2039;
the same loads and the speed reference to 260 rpm) and prints the ERROR episodes on those records
with the first rule, the shipped one and the transient part.  The sections are printed and
written into config/dfim_monitor.yaml (and dfim_fdi.monitor_design.LOAD_RULE) by hand.
Usage: ``python bench/design_load_rule.py [--transient-only]``.
"""
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from dfim_fdi import robustness as rb  # noqa: E402
from fdi_monitor.resources import config_path  # noqa: E402


def log(msg):
    print(msg, file=sys.stderr)


if "--transient-only" not in sys.argv[1:]:
    res = rb.design_load_rule(config_path("dfim_monitor.yaml"), rb.DESIGN_SEEDS, log=log)
    print(res["disturbance"])
tr = rb.design_load_transient(config_path("dfim_monitor.yaml"), rb.TRANSIENT_DESIGN_SEEDS, log=log)
print({"transient": tr["transient"]})
