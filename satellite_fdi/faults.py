"""Actuator-fault presets for the satellite (docs/method.md §5.8, [SAT] eq. (31)).

Built from :mod:`fdi_monitor.faults` profiles (Piecewise / Ramp / Constant / Sinusoid), so
the same scenario can be written in a parameters file with ``scenario_from_spec``.

eq. (31) as reconstructed in docs/method.md §5.8 (N·m, t in s)::

    f_x = 0 (t ≤ 60);  0.01(t − 60) + 0.4 (60 < t ≤ 80);  0.8 (t > 80)
    f_y = 0 (t < 30);  0.03(t − 30) (30 ≤ t ≤ 50);  −0.02(t − 50) + 0.6 (50 < t ≤ 80);  0 (t > 80)
    f_z = 0 (t ≤ 40);  0.2 sin(0.523 t − 1.57) (t > 40)

Variant ``"continuous_x"`` (docs/method.md §5.8 alternative): ``f_x = 0.4`` for ``t ≤ 60``, then
``0.02(t − 60) + 0.4`` up to 80 s, then 0.8.
"""
from __future__ import annotations

import math

from fdi_monitor.faults import Constant, FaultScenario, Piecewise, Ramp, Segment, Sinusoid

__all__ = ["eq31_scenario", "EQ31_JUMPS", "eq31_jumps"]

#: Times (s) where some eq. (31) fault component is discontinuous (value or slope jump that
#: excites the estimation transient): f_z starts at 40 s, f_x jumps at 60 s and 80 s.
EQ31_JUMPS = (40.0, 60.0, 80.0)


def eq31_jumps(variant: str = "spec") -> tuple[float, ...]:
    """Discontinuity times of the preset (``continuous_x`` has no jump at 60 s)."""
    return (40.0, 80.0) if variant == "continuous_x" else EQ31_JUMPS


def eq31_scenario(variant: str = "spec", scale: float = 1.0) -> FaultScenario:
    """eq. (31) faults as a :class:`FaultScenario` over channels ``x, y, z``.

    Parameters
    ----------
    variant : {"spec", "continuous_x"}
        docs/method.md §5.8 reconstruction, or its continuous alternative for ``f_x``.
    scale : float
        Multiplies every amplitude (1 = the paper's magnitudes).
    """
    if variant not in ("spec", "continuous_x"):
        raise ValueError(f"`variant` = {variant!r}: must be 'spec' or 'continuous_x'")
    s = float(scale)
    if not math.isfinite(s):
        raise ValueError(f"`scale` = {scale!r}: must be finite")
    if variant == "spec":
        fx = Piecewise((Segment(60.0, 80.0, Ramp(0.01 * s, start=60.0, end=80.0, offset=0.4 * s,
                                                 closed="right"), closed="right"),
                        Segment(80.0, math.inf, Constant(0.8 * s), closed="right")))
    else:
        fx = Piecewise((Segment(-math.inf, 60.0, Constant(0.4 * s), closed="right"),
                        Segment(60.0, 80.0, Ramp(0.02 * s, start=60.0, end=80.0, offset=0.4 * s,
                                                 closed="right"), closed="right"),
                        Segment(80.0, math.inf, Constant(0.8 * s), closed="right")))
    fy = Piecewise((Segment(30.0, 50.0, Ramp(0.03 * s, start=30.0, end=50.0, closed="left"), closed="left"),
                    # [50, 80): −0.02(t − 50) + 0.6 equals the first piece at 50 s and 0 at 80 s,
                    # so the half-open windows give the printed values everywhere
                    Segment(50.0, 80.0, Ramp(-0.02 * s, start=50.0, end=80.0, offset=0.6 * s,
                                             closed="left"), closed="left")))
    fz = Sinusoid(0.2 * s, angular_frequency=0.523, phase=-1.57, time_origin=0.0, start=40.0,
                  closed="right")
    return FaultScenario(("x", "y", "z"), {"x": fx, "y": fy, "z": fz})
