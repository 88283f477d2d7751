"""Satellite defaults (docs/method.md §5.1 — documented defaults, not from the paper's ref. [4]).

Every value is a field of :class:`SatelliteParameters`, so a parameters file / node
parameter can override it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping

import numpy as np

__all__ = ["SatelliteParameters"]


def _default_J():
    return [[20.0, 0.0, 0.9], [0.0, 17.0, 0.0], [0.9, 0.0, 15.0]]


@dataclass
class SatelliteParameters:
    """Physical and simulation parameters (SI units).

    Attributes
    ----------
    J : 3×3, kg·m²
        Inertia (docs/method.md §5.1 default ``[20 0 0.9; 0 17 0; 0.9 0 15]``); symmetric positive definite.
    h_w : 3, N·m·s
        Flywheel angular momentum, constant (default 0.1 per axis).
    orbital_rate : rad/s
        ``ω_o`` of the disturbance model (0.0011).
    disturbance_bias, disturbance_cos, disturbance_sin : 3, N·m
        ``T_d = bias + cos·cos(ω_o t) + sin·sin(ω_o t)``; defaults give docs/method.md §5.1's
        ``10⁻³[3cos+1; 1.5 sin + 3 cos; 3 sin + 1]``.
    controller_gain : float
        Rate damping ``T_u = −K_c y`` with ``K_c = controller_gain · J`` (default 0.5).
    omega0 : 3, rad/s
        Initial rates (``[0.01, −0.01, 0.005]``).
    gyro_noise_std : rad/s
        White gyro noise standard deviation (0, or 1e-4 in the noisy runs).
    dt : s
        RK4 integration step (2 ms).
    sample_time : s
        Gyro / controller sample time; an integer multiple of ``dt`` (default 2 ms).
    seed : int
        Seed of the gyro noise generator.
    """

    J: list = field(default_factory=_default_J)
    h_w: list = field(default_factory=lambda: [0.1, 0.1, 0.1])
    orbital_rate: float = 0.0011
    disturbance_bias: list = field(default_factory=lambda: [1e-3, 0.0, 1e-3])
    disturbance_cos: list = field(default_factory=lambda: [3e-3, 3e-3, 0.0])
    disturbance_sin: list = field(default_factory=lambda: [0.0, 1.5e-3, 3e-3])
    controller_gain: float = 0.5
    omega0: list = field(default_factory=lambda: [0.01, -0.01, 0.005])
    gyro_noise_std: float = 0.0
    dt: float = 0.002
    sample_time: float = 0.002
    seed: int = 1

    def __post_init__(self):
        J = np.asarray(self.J, dtype=float)
        if J.shape != (3, 3) or not np.allclose(J, J.T) or np.any(np.linalg.eigvalsh(0.5 * (J + J.T)) <= 0):
            raise ValueError(f"`J` = {self.J!r}: must be a symmetric positive-definite 3×3 inertia (kg·m²)")
        for name in ("h_w", "disturbance_bias", "disturbance_cos", "disturbance_sin", "omega0"):
            v = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if v.size != 3 or not np.all(np.isfinite(v)):
                raise ValueError(f"`{name}` = {getattr(self, name)!r}: expected 3 finite numbers")
            setattr(self, name, v.tolist())
        self.J = J.tolist()
        for name in ("orbital_rate", "controller_gain"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"`{name}` = {getattr(self, name)!r}: must be finite")
        if not (float(self.gyro_noise_std) >= 0 and math.isfinite(float(self.gyro_noise_std))):
            raise ValueError(f"`gyro_noise_std` = {self.gyro_noise_std}: must be ≥ 0 (rad/s)")
        if not (float(self.dt) > 0 and math.isfinite(float(self.dt))):
            raise ValueError(f"`dt` = {self.dt}: must be a positive number of seconds")
        ratio = float(self.sample_time) / float(self.dt)
        if not (ratio >= 1 - 1e-9 and abs(ratio - round(ratio)) < 1e-6):
            raise ValueError(f"`sample_time` = {self.sample_time}: must be a positive integer multiple "
                             f"of `dt` = {self.dt}")
        self.seed = int(self.seed)

    @property
    def substeps(self) -> int:
        return int(round(float(self.sample_time) / float(self.dt)))

    def inertia(self) -> np.ndarray:
        return np.asarray(self.J, dtype=float)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> "SatelliteParameters":
        d = dict(d or {})
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"satellite parameters: unknown field(s) {sorted(unknown)}; "
                             f"known: {sorted(names)}")
        return cls(**d)
