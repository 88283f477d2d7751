"""Quasi-LPV Takagi-Sugeno model of the attitude-rate dynamics (docs/method.md §5.2).

``f(ω) = −J⁻¹ S(ω)(Jω + h_w) = A(ω) ω`` with ``A(ω) = −J⁻¹ [S(ω) J − S(h_w)]`` (exact, because
``S(ω) h_w = −S(h_w) ω``).  ``A(·)`` is affine in ω, so with the 8 vertices of the box
``[−ω̄, ω̄]³`` as operating points and product triangular memberships (multilinear
interpolation weights), ``Σ_i w_i(ω) A(ω_0^i) ω = A(ω) ω = f(ω)`` exactly inside the box.
"""
from __future__ import annotations

import numpy as np

from fdi_monitor.ts_model import BoxMemberships, TSDescriptorModel
from satellite_fdi.params import SatelliteParameters

__all__ = ["skew", "quasi_lpv_A", "build_ts_model", "CHANNELS"]

CHANNELS = ("x", "y", "z")


def skew(v) -> np.ndarray:
    """``S(v)`` with ``S(v) w = v × w`` (docs/method.md §5.1)."""
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quasi_lpv_A(omega, J, h_w) -> np.ndarray:
    """``A(ω) = −J⁻¹ [S(ω) J − S(h_w)]`` (docs/method.md §5.2)."""
    J = np.asarray(J, dtype=float)
    return -np.linalg.solve(J, skew(omega) @ J - skew(h_w))


def build_ts_model(params: SatelliteParameters | None = None, omega_bar: float = 0.2) -> TSDescriptorModel:
    """8-rule T-S descriptor model of docs/method.md §5.2: ``E = I``, ``A_i = A(ω_0^i)`` at the vertices of
    ``[−ω̄, ω̄]³`` (``omega_bar`` in rad/s), ``B = D = F = J⁻¹``, ``C = I``, scheduling on ``y = ω``."""
    params = params or SatelliteParameters()
    if not omega_bar > 0:
        raise ValueError(f"`omega_bar` = {omega_bar}: must be > 0 (rad/s)")
    J = params.inertia()
    mem = BoxMemberships((-omega_bar,) * 3, (omega_bar,) * 3, (0, 1, 2))
    A = [quasi_lpv_A(v, J, params.h_w) for v in mem.vertices()]
    Jinv = np.linalg.inv(J)
    return TSDescriptorModel(
        E=np.eye(3), A=A, B=Jinv, C=np.eye(3), D=Jinv, F=Jinv, memberships=mem,
        state_names=("omega_x", "omega_y", "omega_z"), input_names=("T_ux", "T_uy", "T_uz"),
        output_names=CHANNELS, disturbance_names=("T_dx", "T_dy", "T_dz"), fault_names=CHANNELS,
        provenance={"construction": "quasi-LPV vertices of [-omega_bar, omega_bar]^3 (docs/method.md §5.2)",
                    "omega_bar": float(omega_bar), "J": params.J, "h_w": params.h_w})
