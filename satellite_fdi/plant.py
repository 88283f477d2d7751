"""Rigid-body attitude-rate plant with flywheel momentum ([SAT] eqs. 1-5; docs/method.md §5.1).

    J ω̇ + S(ω)(J ω + h_w) = T_u + T_d + f_a,      y = ω + v   (gyro, noise v ~ N(0, σ²))

* ``T_u = −K_c y`` (rate damping on the *measured* rate, ``K_c = controller_gain · J``),
  computed at each gyro sample and held until the next one (zero-order hold);
* ``T_d = bias + cos·cos(ω_o t) + sin·sin(ω_o t)`` (orbital disturbance, docs/method.md §5.1);
* ``f_a`` actuator fault (N·m) from a :class:`fdi_monitor.faults.FaultScenario` over channels
  ``x, y, z`` (eq. (31) preset: :func:`satellite_fdi.faults.eq31_scenario`), evaluated at
  the RK4 stage times (the fault is a continuous-time signal; the first and last stage are
  taken just inside the step so that jumps on step boundaries are integrated exactly);
* classical RK4 with step ``dt``; ``sample_time`` is an integer multiple of ``dt``.

Sample ``k`` (time ``t_k = k·T_s``) reports the gyro reading ``y_k = ω(t_k) + v_k``, the torque
command ``u_k = −K_c y_k`` that is applied over ``[t_k, t_{k+1})``, and the ground truth
``ω(t_k)``, ``f_a(t_k)``, ``T_d(t_k)``.  :meth:`SatellitePlant.step` (one sample, for a simulator
node) and :meth:`SatellitePlant.run` (many samples) share one compiled kernel and one noise
stream, so any mix of them gives the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fdi_monitor.faults import FaultScenario
from satellite_fdi.model import CHANNELS
from satellite_fdi.params import SatelliteParameters


__all__ = ["SatellitePlant", "SatelliteSample", "SatelliteRecord"]


@njit(cache=True)
def _rhs(w, T, J, Jinv, hw, out):
    # ω̇ = J⁻¹ (T − ω × (Jω + h_w))
    h0 = J[0, 0] * w[0] + J[0, 1] * w[1] + J[0, 2] * w[2] + hw[0]
    h1 = J[1, 0] * w[0] + J[1, 1] * w[1] + J[1, 2] * w[2] + hw[1]
    h2 = J[2, 0] * w[0] + J[2, 1] * w[1] + J[2, 2] * w[2] + hw[2]
    c0 = T[0] - (w[1] * h2 - w[2] * h1)
    c1 = T[1] - (w[2] * h0 - w[0] * h2)
    c2 = T[2] - (w[0] * h1 - w[1] * h0)
    for a in range(3):
        out[a] = Jinv[a, 0] * c0 + Jinv[a, 1] * c1 + Jinv[a, 2] * c2


@njit(cache=True)
def _plant_kernel(w, k0, J, Jinv, hw, Kc, dbias, dcos, dsin, wo, dt, sub, noise, Fst,
                  Y, U, OM, DIST):
    K = noise.shape[0]
    T = np.empty(3)
    k1 = np.empty(3)
    k2 = np.empty(3)
    k3 = np.empty(3)
    k4 = np.empty(3)
    tmp = np.empty(3)
    u = np.empty(3)
    for k in range(K):
        for a in range(3):
            Y[k, a] = w[a] + noise[k, a]
            OM[k, a] = w[a]
        for a in range(3):
            u[a] = -(Kc[a, 0] * Y[k, 0] + Kc[a, 1] * Y[k, 1] + Kc[a, 2] * Y[k, 2])
            U[k, a] = u[a]
        n0 = (k0 + k) * sub
        tk = n0 * dt
        for a in range(3):
            DIST[k, a] = dbias[a] + dcos[a] * np.cos(wo * tk) + dsin[a] * np.sin(wo * tk)
        for s in range(sub):
            t = (n0 + s) * dt
            row = k * sub + s
            # stage times t, t + dt/2, t + dt
            cs0 = np.cos(wo * t)
            sn0 = np.sin(wo * t)
            cs1 = np.cos(wo * (t + 0.5 * dt))
            sn1 = np.sin(wo * (t + 0.5 * dt))
            cs2 = np.cos(wo * (t + dt))
            sn2 = np.sin(wo * (t + dt))
            for a in range(3):
                T[a] = u[a] + dbias[a] + dcos[a] * cs0 + dsin[a] * sn0 + Fst[row, 0, a]
            _rhs(w, T, J, Jinv, hw, k1)
            for a in range(3):
                tmp[a] = w[a] + 0.5 * dt * k1[a]
                T[a] = u[a] + dbias[a] + dcos[a] * cs1 + dsin[a] * sn1 + Fst[row, 1, a]
            _rhs(tmp, T, J, Jinv, hw, k2)
            for a in range(3):
                tmp[a] = w[a] + 0.5 * dt * k2[a]
            _rhs(tmp, T, J, Jinv, hw, k3)
            for a in range(3):
                tmp[a] = w[a] + dt * k3[a]
                T[a] = u[a] + dbias[a] + dcos[a] * cs2 + dsin[a] * sn2 + Fst[row, 2, a]
            _rhs(tmp, T, J, Jinv, hw, k4)
            for a in range(3):
                w[a] += (dt / 6.0) * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


@dataclass
class SatelliteSample:
    """One gyro sample: time, measurement, command and ground truth (SI units)."""

    t: float
    u: np.ndarray          # torque command T_u (N·m), applied over [t, t + T_s)
    y: np.ndarray          # gyro reading (rad/s)
    omega: np.ndarray      # true body rates (rad/s)
    fault: np.ndarray      # true actuator fault f_a (N·m)
    disturbance: np.ndarray  # true disturbance torque T_d (N·m)


@dataclass
class SatelliteRecord:
    """Many samples: the fields of :class:`SatelliteSample` stacked on axis 0."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    omega: np.ndarray
    fault: np.ndarray
    disturbance: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)


class SatellitePlant:
    """Nonlinear attitude-rate plant (docs/method.md §5.1) with the §5.1 defaults.

    Parameters
    ----------
    params : SatelliteParameters or None
        Physics and simulation parameters (defaults: docs/method.md §5.1).
    faults : FaultScenario or None
        Actuator faults over channels ``("x", "y", "z")``; ``None`` = fault-free.
    """

    channels = CHANNELS

    def __init__(self, params: SatelliteParameters | None = None, faults: FaultScenario | None = None):
        self.params = params if params is not None else SatelliteParameters()
        if not isinstance(self.params, SatelliteParameters):
            raise TypeError(f"`params`: expected SatelliteParameters, got {type(self.params).__name__}")
        if faults is not None:
            if not isinstance(faults, FaultScenario):
                raise TypeError(f"`faults`: expected a FaultScenario, got {type(faults).__name__}")
            if tuple(faults.channels) != CHANNELS:
                raise ValueError(f"`faults.channels` = {faults.channels}: expected {CHANNELS}")
        self.faults = faults
        p = self.params
        self._J = np.ascontiguousarray(p.inertia())
        self._Jinv = np.ascontiguousarray(np.linalg.inv(self._J))
        self._hw = np.asarray(p.h_w, dtype=float)
        self._Kc = np.ascontiguousarray(float(p.controller_gain) * self._J)
        self._dist = [np.asarray(v, dtype=float) for v in (p.disturbance_bias, p.disturbance_cos,
                                                             p.disturbance_sin)]
        self.reset()

    @property
    def sample_time(self) -> float:
        return float(self.params.sample_time)

    @property
    def time(self) -> float:
        """Time of the next sample to be produced (s)."""
        return self._k * self.params.substeps * float(self.params.dt)

    def reset(self, seed: int | None = None) -> None:
        """Back to ``t = 0``, ``ω = omega0``; the noise generator restarts from ``seed``
        (default ``params.seed``)."""
        self._w = np.asarray(self.params.omega0, dtype=float).copy()
        self._k = 0
        self._rng = np.random.default_rng(self.params.seed if seed is None else seed)

    def _fault_stages(self, K: int) -> np.ndarray:
        sub, dt = self.params.substeps, float(self.params.dt)
        n = (self._k * sub + np.arange(K * sub)).astype(float)
        if self.faults is None or not self.faults.profiles:
            return np.zeros((K * sub, 3, 3))
        t = n * dt
        # first/last stage just inside the step (right limit at t, left limit at t + dt): a
        # fault jump on a step boundary (eq. (31) jumps at 40/60/80 s) is then integrated
        # exactly instead of smearing a first-order error over the step
        eps = 1e-9 * dt
        stages = np.stack([t + eps, t + 0.5 * dt, t + dt - eps], axis=1)   # (K·sub, 3)
        F = self.faults.evaluate(stages.reshape(-1))                    # (K·sub·3, 3)
        return np.ascontiguousarray(F.reshape(K * sub, 3, 3))

    def _simulate(self, K: int) -> SatelliteRecord:
        p = self.params
        noise = self._rng.normal(size=(K, 3)) * float(p.gyro_noise_std) if p.gyro_noise_std > 0 \
            else np.zeros((K, 3))
        Fst = self._fault_stages(K)
        Y = np.empty((K, 3))
        U = np.empty((K, 3))
        OM = np.empty((K, 3))
        DIST = np.empty((K, 3))
        _plant_kernel(self._w, self._k, self._J, self._Jinv, self._hw, self._Kc, self._dist[0],
                      self._dist[1], self._dist[2], float(p.orbital_rate), float(p.dt), p.substeps,
                      np.ascontiguousarray(noise), Fst, Y, U, OM, DIST)
        t = (self._k + np.arange(K)) * p.substeps * float(p.dt)
        fault = self.faults.evaluate(t) if self.faults is not None else np.zeros((K, 3))
        self._k += K
        return SatelliteRecord(t, U, Y, OM, fault, DIST)

    def step(self) -> SatelliteSample:
        """Produce the next gyro sample and advance the plant by one sample time."""
        r = self._simulate(1)
        return SatelliteSample(float(r.t[0]), r.u[0], r.y[0], r.omega[0], r.fault[0], r.disturbance[0])

    def run(self, duration: float) -> SatelliteRecord:
        """Produce ``round(duration / sample_time)`` samples from the current time."""
        if not duration > 0:
            raise ValueError(f"`duration` = {duration}: must be > 0 s")
        K = int(round(float(duration) / self.sample_time))
        if K < 1:
            raise ValueError(f"`duration` = {duration}: shorter than one sample ({self.sample_time} s)")
        return self._simulate(K)
