"""The node benchmark on both backends, side by side, in one run.

Runs ``bench/bench_nodes.py`` once with the Cyclone DDS backend (this interpreter, or
``--dds-python``) and once with real rclpy on Fast DDS (``--ros-python``, default
``.venv-ros/bin/python`` as ``make venv-ros`` creates it), one after the other with the same
arguments, and prints each run's latency ratio, CPU per sample and loss-free rate in one table.
Each run compares its observer with a raw hop through a relay on the same backend, so the ratios
are comparable across backends even though the machine's load varies between the two runs.

Usage::

    python bench/bench_backends.py [--plant dfim] [--samples 2000] [--burst 5000]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PATTERNS = {
    "p50 ratio": r"ratio \S+/raw\s+p50 ([0-9.]+)x",
    "observer p50 (ms)": r"sensor -> /diagnostics \(\S+\)\s+p50 ([0-9.]+) ms",
    "raw hop p50 (ms)": r"raw DDS hop \(relay\)\s+p50 ([0-9.]+) ms",
    "CPU per sample (us)": r"CPU per sample .*?: \S+ ([0-9]+) us",
    "loss-free samples/s": r"= ([0-9,]+) samples/s",
}


def run(python: str, backend: str, args: list[str]) -> tuple[int, str]:
    env = dict(os.environ, FDI_MONITOR_BACKEND=backend)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    p = subprocess.run([python, str(ROOT / "bench" / "bench_nodes.py"), *args], env=env,
                       capture_output=True, text=True, timeout=1800)
    return p.returncode, p.stdout + p.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="dfim", choices=["dfim", "satellite"])
    ap.add_argument("--samples", type=int, default=2000, help="1 kHz samples for the latency phase")
    ap.add_argument("--burst", type=int, default=5000, help="samples for the rate phase")
    ap.add_argument("--dds-python", default=sys.executable, help="interpreter of the run without ROS")
    ap.add_argument("--ros-python", default=str(ROOT / ".venv-ros" / "bin" / "python"),
                    help="interpreter with the ROS 2 Jazzy wheels (make venv-ros)")
    a = ap.parse_args()
    if not Path(a.ros_python).exists():
        print(f"error: {a.ros_python} not found: run `make venv-ros` or pass --ros-python", file=sys.stderr)
        return 2
    args = ["--plant", a.plant, "--samples", str(a.samples), "--burst", str(a.burst)]
    results = {}
    for backend, python in (("dds", a.dds_python), ("rclpy", a.ros_python)):
        print(f"== {backend}: {python} bench/bench_nodes.py {' '.join(args)}", flush=True)
        rc, out = run(python, backend, args)
        print(out, flush=True)
        if rc != 0:
            print(f"error: the {backend} run exited {rc}", file=sys.stderr)
            return 1
        results[backend] = {k: (m.group(1) if (m := re.search(pat, out, re.MULTILINE)) else "–")
                            for k, pat in PATTERNS.items()}
    print(f"\n{'figure':<24} {'Cyclone DDS (no ROS)':>22} {'rclpy / Fast DDS':>18}")
    for k in PATTERNS:
        print(f"{k:<24} {results['dds'][k]:>22} {results['rclpy'][k]:>18}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
