"""The own-plant workflow proven on the induction motor of paper [DFIM] section 6, through
bags only: ``python -m dfim_fdi.im_proof --out DIR``.

1. record fault-free bags of the simulated bench (:mod:`dfim_fdi.im_bags`): identification
   (seeds 1, 2), validation (3), calibration (101–106) and held-out scoring (201–212), 150 s each;
2. ``fdi-monitor identify bag`` with eight clusters (the paper's count);
3. ``fdi-monitor design pi``;
4. ``fdi-monitor calibrate`` for 0.1 alarms/hour on the calibration bags;
5. ``fdi-monitor validate`` on the held-out bags (30 minutes, other load and R_s realisations)
   with the section 6 scenario: current-sensor fault 14–21 s and speed-sensor fault 109–130 s
   (steps of 20 % of the current, 0.55 A, and 10 % of the speed, 6.28 rad/s = 60 rpm).

Every step is a command of the ``fdi-monitor`` CLI; nothing reads the simulator except the
bag recording.  ``--quick`` uses short bags and two clusters.
"""
from __future__ import annotations

import argparse
import shlex
import time
from pathlib import Path

from .im_bags import INPUTS, OUTPUTS, record_bags

IDENT, VALID = (1, 2), (3,)
CALIB = tuple(range(101, 107))
HELDOUT = tuple(range(201, 213))
SCENARIO = ("i_s:step:0.55:14:21", "speed:step:6.28:109:130")


def main(argv=None) -> int:
    from fdi_monitor.cli import main as cli

    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.im_proof", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--duration", type=float, default=150.0)
    ap.add_argument("--clusters", type=int, default=8)
    ap.add_argument("--far", type=float, default=0.1)
    a = ap.parse_args(argv)
    out, d = a.out, a.duration
    bags = out / "bags"
    t0 = time.perf_counter()
    ident = [str(p) for p in record_bags(bags, IDENT, d, prefix="ident")]
    valid = [str(p) for p in record_bags(bags, VALID, d, prefix="valid")]
    calib = [str(p) for p in record_bags(bags, CALIB, d, prefix="calib")]
    held = [str(p) for p in record_bags(bags, HELDOUT, d, prefix="heldout")]
    times = {"record_s": time.perf_counter() - t0}
    steps = [
        ("identify", ["identify", "bag", *ident, "--validation-bags", *valid, "--inputs", *INPUTS,
                      "--outputs", *OUTPUTS, "--input-names", "f", "--input-units", "Hz",
                      "--output-names", "speed", "i_s", "--output-units", "rad/s", "A",
                      "--target-clusters", str(a.clusters), "--out", str(out / "im_model.yaml"),
                      "--report", str(out / "identify.json"), "--plots", str(out / "plots")]),
        ("design", ["design", "pi", "--model", str(out / "im_model.yaml"), "--out", str(out / "im_gains.yaml")]),
        ("calibrate", ["calibrate", "--model", str(out / "im_model.yaml"), "--gains", str(out / "im_gains.yaml"),
                       "--bags", *calib, "--far", f"{a.far:g}", "--out", str(out / "im_monitor.yaml")]),
        ("validate", ["validate", "--monitor", str(out / "im_monitor.yaml"), "--bags", *held,
                      "--inject", *SCENARIO, "--report", str(out / "validate.json"), "--plots", str(out / "plots")]),
    ]
    for name, args in steps:
        print(f"$ fdi-monitor {shlex.join(args)}", flush=True)
        t = time.perf_counter()
        rc = cli(args)
        times[f"{name}_s"] = time.perf_counter() - t
        if rc != 0:
            print(f"{name} failed with exit code {rc}")
            return rc
    print("wall times:", {k: round(v, 1) for k, v in times.items()})
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
