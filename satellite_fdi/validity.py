"""Plausible ranges and rates of the satellite monitor's channels, from design runs.

The satellite model is a linearisation (no identification data, no data envelope), so the
monitor file's ``validity`` section has no envelope (``envelope: null``) and explicit
per-channel plausibility limits (docs/validity.md, "Plausibility"), built the way
:meth:`fdi_monitor.plausibility.PlausibilityCheck.from_data` builds them from data:

* ranges: the range of every channel (commanded torques ``T_u*`` in N·m, gyro rates
  ``x, y, z`` in rad/s) over the fault-free design runs (:data:`DESIGN_SEEDS`, gyro noise
  1e-4 rad/s, the orbital disturbance), scaled by ``span_factor`` about its centre;
* rates: ``rate_factor`` × the largest one-sample change of those runs per sample time.

The fault-free runs start from ω₀ and decay under rate damping, so their range is small;
the actuator faults the monitor exists to detect drive the rates and torques far beyond it
(paper [SAT] eq. (31): ``ω_x`` up to 0.08 rad/s, ``T_ux`` to −0.81 N·m, 15× the fault-free
half-span).  The factors are therefore chosen on design *fault* runs too (eq. (31) and the
robustness conditions of :mod:`satellite_fdi.robustness`, all on :data:`DESIGN_SEEDS`):
the smallest factor of :data:`SPAN_GRID` / :data:`RATE_GRID` that keeps every design run
inside its limits with a margin of :data:`MARGIN` (the factor needed × 2).  Samples a
satellite cannot produce (1e200, a sign flip of 10 rad/s, a stuck-at-max gyro) are then
held as implausible, and no sample of a fault-free or faulty run is.

Regenerate the shipped section (rewrites only the ``validity`` block at the end of the file)::

    python -m satellite_fdi.validity config/satellite_monitor.yaml
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["DESIGN_SEEDS", "DESIGN_DURATION_S", "SPAN_GRID", "RATE_GRID", "MARGIN", "PERSIST",
           "design_records", "design_fault_records", "needed_factors", "validity_section",
           "write_section", "main"]

#: Seeds of the design runs (used by nothing else, never scored).
DESIGN_SEEDS = (1100, 1101, 1102)
#: Length of each fault-free design run (s).
DESIGN_DURATION_S = 60.0
#: Candidate range and rate factors, smallest first.
SPAN_GRID = (10.0, 20.0, 50.0, 100.0)
RATE_GRID = (10.0, 20.0, 50.0, 100.0)
#: Every design run must fit with this much room: factor chosen ≥ MARGIN × factor needed.
MARGIN = 2.0
#: Samples after which a range violation is the sensor's fault (the plausibility default).
PERSIST = 20

_NOISE = 1e-4            # rad/s, the calibrated gyro noise (docs/seed001.md)
_EQ31_DURATION_S = 120.0


def design_records(seeds: Sequence[int] = DESIGN_SEEDS, duration: float = DESIGN_DURATION_S) -> list:
    """Fault-free closed-loop runs ``(u, y)`` (N·m, rad/s), one per seed."""
    from satellite_fdi.study import simulate

    return [(r.u, r.y) for r in (simulate(duration, _NOISE, int(sd), faults=False) for sd in seeds)]


def design_fault_records(seed: int = DESIGN_SEEDS[0], monitor_path: str | Path | None = None) -> list:
    """``(name, u, y)`` of the design fault runs: eq. (31) and every robustness condition
    (fault sizes from the thresholds of ``monitor_path``, default the shipped monitor)."""
    from fdi_monitor.resources import config_path
    from satellite_fdi import robustness
    from satellite_fdi.study import simulate

    r = simulate(_EQ31_DURATION_S, _NOISE, int(seed), faults=True)
    out = [("eq. (31)", r.u, r.y)]
    sizes = robustness.mdf(monitor_path or config_path("satellite_monitor.yaml"))
    for cond in robustness.conditions(sizes):
        d = robustness.simulate(dict(cond, seed=int(seed)))
        out.append((cond["name"], d["u"], d["y"]))
    return out


def _stack(u, y) -> np.ndarray:
    return np.column_stack([np.asarray(u, float), np.asarray(y, float)])


def needed_factors(fault_free: list, runs: list) -> tuple[float, float]:
    """The smallest range and rate factors that keep every run of ``runs`` inside limits
    built from ``fault_free`` (range about the centre, largest one-sample change)."""
    X = np.vstack([_stack(u, y) for u, y in fault_free])
    lo, hi = X.min(axis=0), X.max(axis=0)
    mid, half = 0.5 * (lo + hi), 0.5 * np.maximum(hi - lo, 1e-12)
    step = np.max([np.abs(np.diff(_stack(u, y), axis=0)).max(axis=0) for u, y in fault_free], axis=0)
    span_needed = rate_needed = 1.0
    for _name, u, y in runs:
        Z = _stack(u, y)
        span_needed = max(span_needed, float(np.max(np.abs(Z - mid) / half)))
        rate_needed = max(rate_needed, float(np.max(np.abs(np.diff(Z, axis=0)).max(axis=0) / step)))
    return span_needed, rate_needed


def _choose(grid: Sequence[float], needed: float) -> float:
    for f in grid:
        if f >= MARGIN * needed:
            return float(f)
    raise ValueError(f"no factor of {list(grid)} leaves a margin of {MARGIN} over {needed:.3g}")


def validity_section(seeds: Sequence[int] = DESIGN_SEEDS, monitor_path: str | Path | None = None
                     ) -> tuple[dict, dict]:
    """The monitor file's ``validity`` section and how it was chosen.

    Parameters
    ----------
    seeds : sequence of int
        Design seeds; the first also runs the design fault runs.
    monitor_path : path, optional
        Monitor whose thresholds size the robustness faults (default: the shipped one).

    Returns
    -------
    section : dict
        ``{"envelope": None, "plausibility": {"persist", "channels": {name: {range, max_rate}}}}``.
    design : dict
        Seeds, factors needed and chosen.
    """
    from fdi_monitor.plausibility import PlausibilityCheck
    from satellite_fdi.model import CHANNELS
    from satellite_fdi.params import SatelliteParameters

    ts = float(SatelliteParameters().sample_time)
    fault_free = design_records(seeds)
    span_needed, rate_needed = needed_factors(fault_free, design_fault_records(seeds[0], monitor_path))
    span_factor, rate_factor = _choose(SPAN_GRID, span_needed), _choose(RATE_GRID, rate_needed)
    X = np.vstack([_stack(u, y) for u, y in fault_free])
    lo, hi = X.min(axis=0), X.max(axis=0)
    span = np.maximum(hi - lo, 1e-9 * np.maximum(1.0, np.abs(hi)))      # as from_data
    mid = 0.5 * (lo + hi)
    # one-sample changes only within a run, not across the seams between runs
    step = np.max([np.abs(np.diff(_stack(a, b), axis=0)).max(axis=0) for a, b in fault_free], axis=0)
    check = PlausibilityCheck(("T_ux", "T_uy", "T_uz"), CHANNELS, mid - 0.5 * span_factor * span,
                              mid + 0.5 * span_factor * span,
                              rate_factor * np.maximum(step, 1e-9 * span) / ts, ts, PERSIST)
    channels = {n: {"range": [float(v) for v in spec["range"]], "max_rate": float(spec["max_rate"])}
                for n, spec in check.to_config()["channels"].items()}
    section = {"envelope": None, "plausibility": {"persist": PERSIST, "channels": channels}}
    design = {"seeds": [int(s) for s in seeds], "duration_s": DESIGN_DURATION_S,
              "span_factor_needed": span_needed, "span_factor": span_factor,
              "rate_factor_needed": rate_needed, "rate_factor": rate_factor}
    return section, design


def _section_text(section: dict, design: dict) -> str:
    import yaml

    head = ("# plausibility of every sample (docs/validity.md): ranges = span_factor x the range of the\n"
            f"# fault-free design runs (seeds {design['seeds'][0]}-{design['seeds'][-1]}, "
            f"{design['duration_s']:g} s each) about its centre, rates = rate_factor x their\n"
            "# largest one-sample change; factors = smallest of the grid >= 2 x what the design fault runs\n"
            f"# need (eq. (31) and the robustness conditions on seed {design['seeds'][0]}): span "
            f"{design['span_factor']:g} (needs {design['span_factor_needed']:.3g}), rate "
            f"{design['rate_factor']:g} (needs {design['rate_factor_needed']:.3g}).\n"
            "# Generated by `python -m satellite_fdi.validity config/satellite_monitor.yaml`.\n")
    return head + yaml.safe_dump({"validity": section}, sort_keys=False, default_flow_style=None, width=120)


def write_section(monitor_path: str | Path) -> dict:
    """Replace (or append) the ``validity`` block at the end of a satellite monitor file."""
    path = Path(monitor_path)
    text = path.read_text()
    marker = "# plausibility of every sample"
    for start in (text.find(marker), text.find("\nvalidity:")):
        if start >= 0:
            text = text[:start].rstrip("\n") + "\n"
            break
    section, design = validity_section(monitor_path=path)
    path.write_text(text + _section_text(section, design))
    return design


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m satellite_fdi.validity", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("monitor", help="satellite monitor file whose validity section is rewritten")
    args = parser.parse_args(argv)
    design = write_section(args.monitor)
    print(f"{args.monitor}: span factor {design['span_factor']:g} (needed {design['span_factor_needed']:.3g}), "
          f"rate factor {design['rate_factor']:g} (needed {design['rate_factor_needed']:.3g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
