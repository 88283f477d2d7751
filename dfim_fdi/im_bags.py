"""Record the induction-motor bench into rosbag2 bags, in the message types of the DFIM nodes.

Topics (``geometry_msgs/msg/Vector3Stamped``, SI units, one stamp per sample, stamps from
``t0_ns``)::

    /im/measurement     vector.x = Ω (rad/s, encoder), vector.y = |i_s| (A, Hall), z = 0
    /im/input           vector.x = f (Hz, applied inverter frequency), vector.y = V_s (V)
    /im/truth/fault     vector.x, vector.y = injected sensor faults (rad/s, A)

The bag is what a recorder subscribed to a drive publishing these topics would write; the
workflow (:mod:`fdi_monitor.workflow`) reads nothing else.  ``python -m dfim_fdi.im_bags``
writes a set of fault-free bags.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .induction_motor import ImRun, ImSimulator

__all__ = ["MEASUREMENT_TOPIC", "INPUT_TOPIC", "TRUTH_FAULT_TOPIC", "write_run", "record_bags", "INPUTS",
           "OUTPUTS"]

MEASUREMENT_TOPIC = "/im/measurement"
INPUT_TOPIC = "/im/input"
TRUTH_FAULT_TOPIC = "/im/truth/fault"
INPUTS = (f"{INPUT_TOPIC}.vector.x",)
OUTPUTS = (f"{MEASUREMENT_TOPIC}.vector.x", f"{MEASUREMENT_TOPIC}.vector.y")
_TYPE = "geometry_msgs/msg/Vector3Stamped"


def write_run(run: ImRun, path: str | Path, t0_ns: int = 1_700_000_000_000_000_000,
              frame_id: str = "im") -> Path:
    """Write one simulated run as a bag directory at ``path`` (must not exist)."""
    from fdi_monitor.bag import BagWriter, encode_columns

    path = Path(path)
    stamps = t0_ns + np.round(run.t * 1e9).astype(np.int64)
    xyz = ("vector.x", "vector.y")
    payloads = {   # topic → one CDR message per sample, encoded column-wise by the bag codec
        INPUT_TOPIC: encode_columns(_TYPE, frame_id, stamps, np.column_stack([run.u[:, 0], run.voltage]), xyz),
        MEASUREMENT_TOPIC: encode_columns(_TYPE, frame_id, stamps, np.asarray(run.y)[:, :2], xyz),
        TRUTH_FAULT_TOPIC: encode_columns(_TYPE, frame_id, stamps, np.asarray(run.faults)[:, :2], xyz),
    }
    with BagWriter(path) as w:
        channels = {topic: w.add_topic(topic, _TYPE) for topic in (MEASUREMENT_TOPIC, INPUT_TOPIC, TRUTH_FAULT_TOPIC)}
        for k, s in enumerate(stamps.tolist()):
            for topic in (INPUT_TOPIC, MEASUREMENT_TOPIC, TRUTH_FAULT_TOPIC):
                w.write(channels[topic], s, payloads[topic][k])
    return path


def record_bags(out_dir: str | Path, seeds: Sequence[int], duration: float,
                faults: Mapping | None = None, prefix: str = "im") -> list[Path]:
    """Simulate one run per seed (default scenario: APRBS frequency, load and series resistor)
    and write ``out_dir/<prefix>_<seed>``; returns the bag paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in seeds:
        run = ImSimulator(seed=int(seed), faults=faults).run(duration)
        paths.append(write_run(run, out_dir / f"{prefix}_{int(seed)}"))
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dfim_fdi.im_bags", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="directory for the bags")
    ap.add_argument("--seeds", type=int, nargs="+", required=True, help="one bag per seed")
    ap.add_argument("--duration", type=float, default=120.0, help="seconds per bag (120)")
    ap.add_argument("--prefix", default="im")
    a = ap.parse_args(argv)
    for p in record_bags(a.out, a.seeds, a.duration, prefix=a.prefix):
        print(p)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
