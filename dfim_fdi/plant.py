"""Nonlinear DFIM with a rotor-side V/Hz drive: the plant of paper [DFIM] (docs/method.md §2.1, §2.2).

Machine (docs/method.md §2.1, eqs. 1-4): dq model in the synchronous (stator-voltage) frame, state
``x = (φ_sd, φ_sq, φ_rd, φ_rq, Ω, δ)`` -- four flux linkages (Wb), mechanical speed Ω (rad/s)
and the angle δ of the inverter voltage in the dq frame::

    i_s, i_r from φ = L i  (L_s, L_r, M_sr; σ = 1 − M_sr²/(L_s L_r))
    dφ_sd/dt = V_sd − R_s i_sd + ω_s φ_sq          dφ_sq/dt = V_sq − R_s i_sq − ω_s φ_sd
    dφ_rd/dt = V_rd − R_r i_rd + ω_r φ_rq          dφ_rq/dt = V_rq − R_r i_rq − ω_r φ_rd
    J_t dΩ/dt = T_em − f_t Ω − T_r,   T_em = N_p (φ_sd i_sq − φ_sq i_sd),   ω_r = ω_s − N_p Ω
    dδ/dt = 2π f_r − ω_r

Drive (docs/method.md §2.2, with its active-damping fix; defaults of §4.9): average inverter model,
``V_r = clip(K_vf |f_r| + V_0, 0, V_rmax)``, ``V_rd = V_r cos δ``, ``V_rq = V_r sin δ``; discrete
speed controller at ``T_s`` with zero-order hold and *active damping*::

    f_r(k) = f_s − (N_p/2π)(Ω_ref + K_p e(k) + K_i T_s Σ e) + K_ad i_rd,meas(k),  e = Ω_ref − Ω_meas

limited to ``|f_r| ≤ f_r_max`` with conditional-integration anti-windup.  Without the damping
term (``K_ad = 0``) the machine hunts and loses synchronism (docs/method.md §2.2).

Measurements ``y = [Ω (rpm), i_rd (A), i_rq (A)] + noise + sensor fault``.  The *measured*
values (with noise and sensor faults) feed both the controller and any observer (docs/method.md §4.9).

Integration: fixed-step RK4 with ``h = 100 µs`` (10 sub-steps per 1 ms sample; docs/method.md §2.3), in a
numba-compiled loop.  ``u(k) = f_r(k)`` computed from ``y(k)`` is held over ``[t_k, t_{k+1})``.

Public API: :class:`DfimParameters`, :class:`OperatingScenario` (+ :data:`SCENARIOS` presets),
:class:`DfimSimulator` with ``run(duration) -> DfimRun`` and the streaming ``reset()`` /
``step() -> DfimSample`` (same numbers as ``run``), :func:`equilibrium`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping, Sequence

import numpy as np
from numba import njit

from fdi_monitor.faults import FaultScenario, scenario_from_spec
from fdi_monitor.plaindata import check_number_fields

from .excitation import SignalSpec, make_signal

__all__ = ["DfimParameters", "OperatingScenario", "SCENARIOS", "DfimSimulator", "DfimRun",
           "DfimSample", "equilibrium", "CHANNELS", "UNITS", "RPM_PER_RAD_S",
           "derivatives", "derivatives_numpy", "simulate_block_numpy"]

CHANNELS = ("speed", "i_rd", "i_rq")
UNITS = ("rpm", "A", "A")
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class DfimParameters:
    """Machine, drive, controller and integration parameters (SI units unless stated).

    Machine (Table 1 of [DFIM], inductances read as **mH**, docs/method.md §2.1 judgement):

    R_s : float
        Stator resistance, 0.05 Ω (as printed; low for 1 kW).
    R_r : float
        Rotor resistance, 0.38 Ω.
    L_s, L_r : float
        Stator / rotor self-inductances, 50 mH = 0.050 H (printed "50 H").
    M_sr : float
        Mutual inductance, 47.3 mH = 0.0473 H (σ = 0.105).
    J_t : float
        Total inertia, 0.05 kg·m².
    f_t : float
        Viscous friction, 0.003 N·m·s/rad.
    N_p : int
        Pole pairs, 2 [D].
    f_s : float
        Grid frequency, 50 Hz [D]; ``ω_s = 2π f_s``.
    V_sd, V_sq : float
        Stator voltage in the frame aligned with it: 311 V (220 V rms, amplitude-invariant
        Park), 0 V [D].

    Drive (docs/method.md §2.2 V/Hz law, §2.2 headroom):

    K_vf : float
        V/Hz slope, 6.22 V/Hz (= 311/50).
    V_0 : float
        Low-frequency boost, 5 V.
    V_rmax : float
        Rotor voltage limit, 350 V (docs/method.md §2.2: 311 V saturates below 24 rpm and destabilises).

    Speed controller (docs/method.md §2.2):

    K_p : float
        Proportional gain on the speed error (rad/s per rad/s), 0.5.
    K_i : float
        Integral gain, 40 s⁻¹.
    K_ad : float
        Active-damping gain from the measured i_rd, −0.2 Hz/A (admissible −0.1…−0.5;
        0 reproduces the literal drive that loses synchronism).
    f_r_max : float
        Rotor-frequency limit |f_r| ≤ 60 Hz (conditional-integration anti-windup).
    sample_time : float
        Controller / measurement sample time T_s, 1 ms.

    Integration:

    step : float
        RK4 step h, 100 µs; must divide ``sample_time`` (docs/method.md §2.3: max error 5·10⁻⁸ vs 5 µs).
    """

    R_s: float = 0.05
    R_r: float = 0.38
    L_s: float = 0.050
    L_r: float = 0.050
    M_sr: float = 0.0473
    J_t: float = 0.05
    f_t: float = 0.003
    N_p: int = 2
    f_s: float = 50.0
    V_sd: float = 311.0
    V_sq: float = 0.0
    K_vf: float = 6.22
    V_0: float = 5.0
    V_rmax: float = 350.0
    K_p: float = 0.5
    K_i: float = 40.0
    K_ad: float = -0.2
    f_r_max: float = 60.0
    sample_time: float = 1e-3
    step: float = 100e-6

    def __post_init__(self):
        check_number_fields(self, positive=("R_s", "R_r", "L_s", "L_r", "M_sr", "J_t", "f_s", "V_rmax", "f_r_max",
                                            "sample_time", "step"),
                            nonnegative=("f_t", "K_vf", "V_0", "K_p", "K_i"), positive_int=("N_p",))
        if self.M_sr ** 2 >= self.L_s * self.L_r:
            raise ValueError(f"DfimParameters.M_sr = {self.M_sr}: need M_sr² < L_s·L_r (σ > 0)")
        check_number_fields(self, divides=("step", "sample_time"))

    @property
    def substeps(self) -> int:
        return int(round(self.sample_time / self.step))

    @property
    def omega_s(self) -> float:
        return TWO_PI * self.f_s

    @property
    def sigma(self) -> float:
        return 1.0 - self.M_sr ** 2 / (self.L_s * self.L_r)

    def as_array(self) -> np.ndarray:
        """Packed parameters for the compiled kernel (order fixed by ``_P_*`` indices)."""
        return np.array([self.R_s, self.R_r, self.L_s, self.L_r, self.M_sr, self.J_t, self.f_t,
                         float(self.N_p), self.omega_s, self.V_sd, self.V_sq, self.K_vf, self.V_0,
                         self.V_rmax, self.K_p, self.K_i, self.K_ad, self.f_s, self.f_r_max,
                         self.sample_time, float(self.substeps)])

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "DfimParameters":
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"DfimParameters: unknown field(s) {sorted(unknown)}")
        return cls(**dict(d))


# ------------------------------------------------------------------------------------------
# compiled model
# ------------------------------------------------------------------------------------------
@njit(cache=True)
def _constants(p):
    """Kernel constants from the packed parameters: R_s, R_r, N_p, ω_s, V_sd, V_sq, f_t, 1/J_t,
    and the inverse-inductance coefficients ``i_s = a_s φ_s − b_s φ_r``, ``i_r = a_r φ_r − b_r φ_s``."""
    Ls, Lr, M = p[2], p[3], p[4]
    sig = 1.0 - M * M / (Ls * Lr)
    c = np.empty(12)
    c[0], c[1], c[2], c[3] = p[0], p[1], p[7], p[8]
    c[4], c[5], c[6], c[7] = p[9], p[10], p[6], 1.0 / p[5]
    c[8] = 1.0 / (sig * Ls)
    c[9] = M / (sig * Ls * Lr)
    c[10] = 1.0 / (sig * Lr)
    c[11] = M / (sig * Lr * Ls)
    return c


@njit(cache=True, inline="always")
def _rhs(x0, x1, x2, x3, x4, x5, w_fr, vr, tl, c):
    """Right-hand side of docs/method.md §2.1 on scalars (the RK4 loop keeps the state in registers);
    ``w_fr = 2π f_r``.  Returns the six derivatives and T_em."""
    isd = c[8] * x0 - c[9] * x2
    isq = c[8] * x1 - c[9] * x3
    ird = c[10] * x2 - c[11] * x0
    irq = c[10] * x3 - c[11] * x1
    wr = c[3] - c[2] * x4
    tem = c[2] * (x0 * isq - x1 * isd)
    return (c[4] - c[0] * isd + c[3] * x1,
            c[5] - c[0] * isq - c[3] * x0,
            vr * math.cos(x5) - c[1] * ird + wr * x3,
            vr * math.sin(x5) - c[1] * irq - wr * x2,
            (tem - c[6] * x4 - tl) * c[7],
            w_fr - wr,
            tem)


@njit(cache=True)
def derivatives(x, fr, vr, tl, p, dx):
    """``dx/dt`` of the machine (docs/method.md §2.1) for rotor frequency ``fr`` (Hz), rotor voltage
    amplitude ``vr`` (V) and load ``tl`` (N·m); writes into ``dx`` and returns T_em."""
    c = _constants(p)
    d0, d1, d2, d3, d4, d5, tem = _rhs(x[0], x[1], x[2], x[3], x[4], x[5], 2.0 * math.pi * fr, vr, tl, c)
    dx[0], dx[1], dx[2], dx[3], dx[4], dx[5] = d0, d1, d2, d3, d4, d5
    return tem


@njit(cache=True)
def _simulate_block(x, ctrl, p, wref_rpm, tl, offset, y_true, y_meas, u, aux, states):
    """Advance the closed loop over ``len(wref_rpm)`` samples (state ``x``, integrator
    ``ctrl[0]`` updated in place).  Per sample k: outputs at t_k, controller, then
    ``substeps`` RK4 steps with f_r and the load held (ZOH)."""
    K = wref_rpm.shape[0]
    nsub = int(p[20])
    h = p[19] / nsub
    hh = 0.5 * h
    h6 = h / 6.0
    Np, Kp, Ki, Kad, fs, frmax, Ts = p[7], p[14], p[15], p[16], p[17], p[18], p[19]
    Kvf, V0, Vrmax = p[11], p[12], p[13]
    c = _constants(p)
    rad_per_rpm = 2.0 * math.pi / 60.0
    x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
    for k in range(K):
        isd = c[8] * x0 - c[9] * x2
        isq = c[8] * x1 - c[9] * x3
        ird = c[10] * x2 - c[11] * x0
        irq = c[10] * x3 - c[11] * x1
        y_true[k, 0] = x4 / rad_per_rpm
        y_true[k, 1] = ird
        y_true[k, 2] = irq
        for j in range(3):
            y_meas[k, j] = y_true[k, j] + offset[k, j]
        states[k, 0], states[k, 1], states[k, 2] = x0, x1, x2
        states[k, 3], states[k, 4], states[k, 5] = x3, x4, x5
        # --- discrete speed controller with active damping (docs/method.md §2.2) ---
        wref = wref_rpm[k] * rad_per_rpm
        e = wref - y_meas[k, 0] * rad_per_rpm
        integ = ctrl[0] + Ts * e
        fr = fs - (Np / (2.0 * math.pi)) * (wref + Kp * e + Ki * integ) + Kad * y_meas[k, 1]
        if fr > frmax or fr < -frmax:
            # conditional integration: freeze the integrator while the output saturates
            integ = ctrl[0]
            fr = fs - (Np / (2.0 * math.pi)) * (wref + Kp * e + Ki * integ) + Kad * y_meas[k, 1]
            fr = min(max(fr, -frmax), frmax)
        ctrl[0] = integ
        vr = min(max(Kvf * abs(fr) + V0, 0.0), Vrmax)
        w_fr = 2.0 * math.pi * fr
        tlk = tl[k]
        u[k] = fr
        aux[k, 0] = Np * (x0 * isq - x1 * isd)   # T_em at t_k
        aux[k, 1] = vr
        aux[k, 2] = isd
        aux[k, 3] = isq
        aux[k, 4] = integ
        # --- RK4, f_r and T_r held over the sample (state kept in scalars) ---
        for _ in range(nsub):
            a0, a1, a2, a3, a4, a5, _t = _rhs(x0, x1, x2, x3, x4, x5, w_fr, vr, tlk, c)
            b0, b1, b2, b3, b4, b5, _t = _rhs(x0 + hh * a0, x1 + hh * a1, x2 + hh * a2, x3 + hh * a3,
                                              x4 + hh * a4, x5 + hh * a5, w_fr, vr, tlk, c)
            d0, d1, d2, d3, d4, d5, _t = _rhs(x0 + hh * b0, x1 + hh * b1, x2 + hh * b2, x3 + hh * b3,
                                              x4 + hh * b4, x5 + hh * b5, w_fr, vr, tlk, c)
            g0, g1, g2, g3, g4, g5, _t = _rhs(x0 + h * d0, x1 + h * d1, x2 + h * d2, x3 + h * d3,
                                              x4 + h * d4, x5 + h * d5, w_fr, vr, tlk, c)
            x0 += h6 * (a0 + 2.0 * b0 + 2.0 * d0 + g0)
            x1 += h6 * (a1 + 2.0 * b1 + 2.0 * d1 + g1)
            x2 += h6 * (a2 + 2.0 * b2 + 2.0 * d2 + g2)
            x3 += h6 * (a3 + 2.0 * b3 + 2.0 * d3 + g3)
            x4 += h6 * (a4 + 2.0 * b4 + 2.0 * d4 + g4)
            x5 += h6 * (a5 + 2.0 * b5 + 2.0 * d5 + g5)
    x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5


# ------------------------------------------------------------------------------------------
# plain-numpy reference of the same model (benchmark and cross-check only)
# ------------------------------------------------------------------------------------------
def _inductance(params: DfimParameters) -> np.ndarray:
    Ls, Lr, M = params.L_s, params.L_r, params.M_sr
    return np.array([[Ls, 0, M, 0], [0, Ls, 0, M], [M, 0, Lr, 0], [0, M, 0, Lr]], dtype=float)


def derivatives_numpy(x: np.ndarray, fr: float, vr: float, tl: float, params: DfimParameters,
                      Linv: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Same right-hand side as :func:`derivatives`, written with numpy matrix algebra
    (``i = L⁻¹ φ``); returns ``(dx, T_em)``."""
    Linv = np.linalg.inv(_inductance(params)) if Linv is None else Linv
    i = Linv @ x[:4]
    ws = params.omega_s
    wr = ws - params.N_p * x[4]
    V = np.array([params.V_sd, params.V_sq, vr * np.cos(x[5]), vr * np.sin(x[5])])
    R = np.array([params.R_s, params.R_s, params.R_r, params.R_r])
    rot = np.array([ws * x[1], -ws * x[0], wr * x[3], -wr * x[2]])
    tem = params.N_p * (x[0] * i[1] - x[1] * i[0])
    dx = np.empty(6)
    dx[:4] = V - R * i + rot
    dx[4] = (tem - params.f_t * x[4] - tl) / params.J_t
    dx[5] = TWO_PI * fr - wr
    return dx, tem


def simulate_block_numpy(x: np.ndarray, integ: float, params: DfimParameters, wref_rpm: np.ndarray,
                         tl: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Closed loop in plain numpy (RK4, same controller); returns ``(y_true, u, x_end, integ)``.

    About 200× slower than the compiled kernel; used by ``bench/bench_dfim_plant.py`` and a
    cross-check test on a short horizon.
    """
    x = np.array(x, dtype=float)
    Linv = np.linalg.inv(_inductance(params))
    nsub, h = params.substeps, params.sample_time / params.substeps
    K = len(wref_rpm)
    y_true = np.empty((K, 3))
    u = np.empty(K)
    for k in range(K):
        i = Linv @ x[:4]
        y_true[k] = (x[4] * RPM_PER_RAD_S, i[2], i[3])
        ym = y_true[k] + offset[k]
        wref = wref_rpm[k] / RPM_PER_RAD_S
        e = wref - ym[0] / RPM_PER_RAD_S
        new = integ + params.sample_time * e
        c = params.N_p / TWO_PI
        fr = params.f_s - c * (wref + params.K_p * e + params.K_i * new) + params.K_ad * ym[1]
        if abs(fr) > params.f_r_max:
            new = integ
            fr = params.f_s - c * (wref + params.K_p * e + params.K_i * new) + params.K_ad * ym[1]
            fr = float(np.clip(fr, -params.f_r_max, params.f_r_max))
        integ = new
        vr = min(max(params.K_vf * abs(fr) + params.V_0, 0.0), params.V_rmax)
        u[k] = fr
        for _ in range(nsub):
            a, _t = derivatives_numpy(x, fr, vr, tl[k], params, Linv)
            b, _t = derivatives_numpy(x + 0.5 * h * a, fr, vr, tl[k], params, Linv)
            c3, _t = derivatives_numpy(x + 0.5 * h * b, fr, vr, tl[k], params, Linv)
            d, _t = derivatives_numpy(x + h * c3, fr, vr, tl[k], params, Linv)
            x = x + (h / 6.0) * (a + 2 * b + 2 * c3 + d)
    return y_true, u, x, integ


# ------------------------------------------------------------------------------------------
# equilibrium (warm start)
# ------------------------------------------------------------------------------------------
def equilibrium(params: DfimParameters, speed_rpm: float, load_torque: float) -> tuple[np.ndarray, float]:
    """Closed-loop equilibrium at speed ``speed_rpm`` and load ``load_torque`` (docs/method.md §2.2).

    In steady state ``dδ/dt = 0`` gives ``2π f_r = ω_s − N_p Ω``; with δ fixed the flux
    equations are linear, ``φ(δ)`` is affine in ``(cos δ, sin δ)``, and δ solves the torque
    balance ``T_em(δ) = f_t Ω + T_r``.  Of the roots, the one with the smallest rotor current
    (the small load angle, the stable branch) is returned, with the PI integrator value that
    makes the controller output equal that f_r with zero error.  Because it is an exact
    equilibrium of the ODE it is also a fixed point of the RK4/ZOH one-step map.

    Returns ``(x, integrator)``; raises ``ValueError`` if the load exceeds the pull-out torque.
    """
    from scipy.optimize import brentq

    Om = speed_rpm / RPM_PER_RAD_S
    ws = params.omega_s
    wr = ws - params.N_p * Om
    fr = wr / TWO_PI
    if abs(fr) > params.f_r_max:
        raise ValueError(f"equilibrium: speed {speed_rpm} rpm needs |f_r| = {abs(fr):.2f} Hz > "
                         f"f_r_max = {params.f_r_max}")
    vr = min(max(params.K_vf * abs(fr) + params.V_0, 0.0), params.V_rmax)
    Linv = np.linalg.inv(_inductance(params))
    R = np.diag([params.R_s, params.R_s, params.R_r, params.R_r])
    W = np.zeros((4, 4))
    W[0, 1], W[1, 0], W[2, 3], W[3, 2] = ws, -ws, wr, -wr
    # 0 = V − R L⁻¹ φ + W φ   ⇒   φ = (R L⁻¹ − W)⁻¹ V
    G = np.linalg.inv(R @ Linv - W)
    phi0 = G @ np.array([params.V_sd, params.V_sq, 0.0, 0.0])
    gc, gs = vr * G[:, 2], vr * G[:, 3]

    def phi(d):
        return phi0[:, None] + np.outer(gc, np.cos(d)) + np.outer(gs, np.sin(d))

    target = params.f_t * Om + load_torque

    def torque_error(d):
        ph = phi(np.atleast_1d(d))
        cur = Linv @ ph
        return params.N_p * (ph[0] * cur[1] - ph[1] * cur[0]) - target

    grid = np.linspace(-math.pi, math.pi, 1441)
    te = torque_error(grid)
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], te[:-1], te[1:]):
        if fa == 0.0:
            roots.append(a)
        elif fa * fb < 0:
            roots.append(brentq(lambda d: float(torque_error(d)[0]), a, b, xtol=1e-15, rtol=1e-15))
    if not roots:
        raise ValueError(f"equilibrium: load torque {load_torque} N·m exceeds the pull-out torque at "
                         f"{speed_rpm} rpm (no synchronous equilibrium)")
    best = min(roots, key=lambda d: float(np.linalg.norm((Linv @ phi(np.array([d])))[2:, 0])))
    ph = phi(np.array([best]))[:, 0]
    cur = Linv @ ph
    x = np.array([ph[0], ph[1], ph[2], ph[3], Om, best])
    if params.K_i > 0:
        integ = ((params.f_s + params.K_ad * cur[2] - fr) * TWO_PI / params.N_p - Om) / params.K_i
    else:
        integ = 0.0
    return x, float(integ)


# ------------------------------------------------------------------------------------------
# operating scenarios (excitation presets)
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingScenario:
    """Excitation class of a run: speed reference (rpm), load torque (N·m), sensor noise.

    Parameters
    ----------
    name : str
        Preset name (informational).
    speed_ref : SignalSpec
        Ω_ref in rpm: ``aprbs`` (identification excitation, docs/method.md §2.2) or ``constant``.
    load : SignalSpec
        T_r in N·m: ``prbs9`` (docs/method.md §2.2) or ``constant``.
    noise_std : tuple of 3 floats
        Sensor noise σ on (speed rpm, i_rd A, i_rq A); docs/method.md §4.9 default (0.5, 0.05, 0.1).
    """

    name: str
    speed_ref: SignalSpec
    load: SignalSpec
    noise_std: tuple[float, float, float] = (0.5, 0.05, 0.1)

    def __post_init__(self):
        ns = tuple(float(v) for v in self.noise_std)
        if len(ns) != 3 or any(not (v >= 0 and math.isfinite(v)) for v in ns):
            raise ValueError(f"OperatingScenario.noise_std = {self.noise_std!r}: expected 3 numbers >= 0")
        object.__setattr__(self, "noise_std", ns)

    def to_dict(self) -> dict:
        return {"name": self.name, "speed_ref": self.speed_ref.to_dict(), "load": self.load.to_dict(),
                "noise_std": list(self.noise_std)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "OperatingScenario":
        return cls(name=str(d.get("name", "custom")),
                   speed_ref=SignalSpec(**d["speed_ref"]), load=SignalSpec(**d["load"]),
                   noise_std=tuple(d.get("noise_std", (0.5, 0.05, 0.1))))


_APRBS_0_200 = SignalSpec("aprbs", low=0.0, high=200.0, hold_min=0.1, hold_max=0.5)
_PRBS_LOAD = SignalSpec("prbs9", offset=0.0, amplitude=2.0, clock=0.2)

SCENARIOS: dict[str, OperatingScenario] = {
    # docs/method.md §4.9 identification data: APRBS Ω_ref ∈ U[0, 200] rpm, holds U[0.1, 0.5] s, PRBS9 0/2 N·m.
    "identification": OperatingScenario("identification", _APRBS_0_200, _PRBS_LOAD),
    # Same excitation class; used with a different seed (another realisation) for validation.
    "validation": OperatingScenario("validation", _APRBS_0_200, _PRBS_LOAD),
    # Fault-monitoring runs (docs/method.md §4.9): the same class, so thresholds transfer.
    "monitoring": OperatingScenario("monitoring", _APRBS_0_200, _PRBS_LOAD),
    # Literal docs/method.md §2.2: Ω_ref = 100 rpm·(1 ± 0.3).
    "narrow": OperatingScenario("narrow", SignalSpec("aprbs", low=70.0, high=130.0, hold_min=0.1,
                                                     hold_max=0.5), _PRBS_LOAD),
    # Constant 100 rpm, no load, no noise (steady-state checks).
    "constant": OperatingScenario("constant", SignalSpec("constant", value=100.0),
                                  SignalSpec("constant", value=0.0), (0.0, 0.0, 0.0)),
}


def _scenario(value: str | OperatingScenario | Mapping) -> OperatingScenario:
    if isinstance(value, OperatingScenario):
        return value
    if isinstance(value, Mapping):
        return OperatingScenario.from_dict(value)
    if value not in SCENARIOS:
        raise ValueError(f"`scenario` = {value!r}: expected one of {sorted(SCENARIOS)} or an OperatingScenario")
    return SCENARIOS[value]


# ------------------------------------------------------------------------------------------
# results
# ------------------------------------------------------------------------------------------
@dataclass
class DfimRun:
    """Arrays of a run (K samples at ``sample_time``).

    ``t`` (K,) s; ``u`` (K,) f_r in Hz (the model input); ``y`` (K, 3) measured
    [rpm, A, A] incl. noise and sensor faults; ``y_true`` (K, 3) noise- and fault-free;
    ``faults`` (K, 3) true additive sensor faults (sensor units); ``noise`` (K, 3);
    ``omega_ref`` (K,) rpm; ``load_torque`` (K,) N·m; ``T_em`` (K,) N·m; ``V_r`` (K,) V;
    ``i_s`` (K, 2) stator currents (d, q) A; ``state`` (K, 6) (φ_sd, φ_sq, φ_rd, φ_rq, Ω rad/s, δ);
    ``integrator`` (K,) speed-PI integrator.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    faults: np.ndarray
    noise: np.ndarray
    omega_ref: np.ndarray
    load_torque: np.ndarray
    T_em: np.ndarray
    V_r: np.ndarray
    i_s: np.ndarray
    state: np.ndarray
    integrator: np.ndarray
    channels: tuple[str, ...] = CHANNELS
    units: tuple[str, ...] = UNITS
    meta: dict = field(default_factory=dict)

    ARRAYS = ("t", "u", "y", "y_true", "faults", "noise", "omega_ref", "load_torque", "T_em",
              "V_r", "i_s", "state", "integrator")

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, start: float = 0.0, end: float = math.inf) -> "DfimRun":
        """Samples with ``start <= t < end``."""
        m = (self.t >= start) & (self.t < end)
        return DfimRun(**{a: getattr(self, a)[m] for a in self.ARRAYS}, channels=self.channels,
                       units=self.units, meta=dict(self.meta))


@dataclass
class DfimSample:
    """One sample of the streaming interface (same fields as :class:`DfimRun`, per sample)."""

    k: int
    t: float
    u: float
    y: np.ndarray
    y_true: np.ndarray
    faults: np.ndarray
    noise: np.ndarray
    omega_ref: float
    load_torque: float
    T_em: float
    V_r: float
    i_s: np.ndarray
    state: np.ndarray
    integrator: float


# ------------------------------------------------------------------------------------------
# simulator
# ------------------------------------------------------------------------------------------
class DfimSimulator:
    """Closed-loop DFIM + V/Hz drive simulator (docs/method.md §2.1, §2.2, §4.9).

    Parameters
    ----------
    params : DfimParameters, optional
        Machine/drive/controller parameters; defaults are the verified ones of docs/method.md §4.9.
    faults : FaultScenario or mapping, optional
        Additive sensor faults on channels ``speed`` (rpm), ``i_rd`` (A), ``i_rq`` (A), as a
        :class:`fdi_monitor.faults.FaultScenario` or its plain-data spec
        (``{"speed": {"type": "step", ...}}``).  They enter the measurements used by the
        controller (and by any observer), docs/method.md §4.9.
    seed : int
        Realisation of the speed-reference APRBS, the PRBS load phase and the sensor noise
        (three independent streams spawned from one ``SeedSequence``).
    scenario : str or OperatingScenario
        Excitation class: ``identification``, ``validation``, ``monitoring`` (all: APRBS
        Ω_ref ∈ U[0, 200] rpm with holds U[0.1, 0.5] s, PRBS9 load 0/2 N·m, noise
        σ = (0.5 rpm, 0.05 A, 0.1 A)), ``narrow`` (70–130 rpm) or ``constant`` (100 rpm, no
        load, no noise).
    noise_std : sequence of 3 floats, optional
        Override the scenario's sensor noise σ.
    speed_ref, load : SignalSpec or dict, optional
        Override the scenario's speed reference (rpm) / load torque (N·m).
    active_damping : bool
        ``False`` sets ``K_ad = 0`` (the literal drive of docs/method.md §2.2, which loses synchronism).
    initial_state : (x (6,), integrator) , optional
        Start from this state instead of the warm start at the closed-loop equilibrium for
        Ω_ref(0), T_r(0).
    block_size : int
        Samples computed per compiled call (1000).  ``step()`` hands out samples of the
        current block, so the streaming and batch paths compute exactly the same numbers.
    """

    def __init__(self, params: DfimParameters | None = None, faults: FaultScenario | Mapping | None = None,
                 seed: int = 0, scenario: str | OperatingScenario = "identification", *,
                 noise_std: Sequence[float] | None = None, speed_ref: SignalSpec | Mapping | None = None,
                 load: SignalSpec | Mapping | None = None, active_damping: bool = True,
                 initial_state: tuple[np.ndarray, float] | None = None, block_size: int = 1000):
        params = DfimParameters() if params is None else params
        if not isinstance(params, DfimParameters):
            raise TypeError(f"`params`: expected DfimParameters, got {type(params).__name__}")
        if not active_damping:
            params = replace(params, K_ad=0.0)
        self.params = params
        sc = _scenario(scenario)
        if noise_std is not None:
            sc = replace(sc, noise_std=tuple(noise_std))
        if speed_ref is not None:
            sc = replace(sc, speed_ref=speed_ref if isinstance(speed_ref, SignalSpec) else SignalSpec(**speed_ref))
        if load is not None:
            sc = replace(sc, load=load if isinstance(load, SignalSpec) else SignalSpec(**load))
        self.scenario = sc
        if faults is None:
            faults = FaultScenario(CHANNELS, {})
        elif isinstance(faults, Mapping):
            faults = scenario_from_spec(faults, CHANNELS)
        elif not isinstance(faults, FaultScenario):
            raise TypeError(f"`faults`: expected FaultScenario or a mapping, got {type(faults).__name__}")
        if tuple(faults.channels) != CHANNELS:
            raise ValueError(f"`faults`: channels {list(faults.channels)}, expected {list(CHANNELS)}")
        self.faults = faults
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"`seed` = {seed!r}: must be a non-negative integer")
        self.seed = int(seed)
        if int(block_size) < 1:
            raise ValueError(f"`block_size` = {block_size}: must be >= 1")
        self.block_size = int(block_size)
        if initial_state is not None:
            x0, i0 = initial_state
            x0 = np.asarray(x0, dtype=float).reshape(-1)
            if x0.shape != (6,) or not np.all(np.isfinite(x0)):
                raise ValueError("`initial_state`: expected (x of 6 finite numbers, integrator)")
            initial_state = (x0, float(i0))
        self.initial_state = initial_state
        self._p = params.as_array()
        self.reset()

    # -- streams --------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0 with fresh (identical) random streams; warm start on the next sample."""
        seeds = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(self.seed).spawn(3)]
        Ts = self.params.sample_time
        self._ref = make_signal(self.scenario.speed_ref, seeds[0], Ts)
        self._load = make_signal(self.scenario.load, seeds[1], Ts)
        self._noise_rng = np.random.default_rng(seeds[2])
        self._x = np.zeros(6)
        self._ctrl = np.zeros(1)
        self._k_block = 0          # index of the first sample of the next block
        self._buf: dict[str, np.ndarray] | None = None
        self._pos = 0
        self._started = False
        self._x0: tuple[np.ndarray, float] | None = None

    def _fill(self) -> None:
        B = self.block_size
        Ts = self.params.sample_time
        k0 = self._k_block
        t = (k0 + np.arange(B)) * Ts
        wref = self._ref.next_block(B)
        tl = self._load.next_block(B)
        noise = self._noise_rng.standard_normal((B, 3)) * np.asarray(self.scenario.noise_std)
        faults = self.faults.evaluate(t)
        if not self._started:
            if self.initial_state is not None:
                self._x[:] = self.initial_state[0]
                self._ctrl[0] = self.initial_state[1]
            else:
                x, integ = equilibrium(self.params, float(wref[0]), float(tl[0]))
                self._x[:] = x
                self._ctrl[0] = integ
            self._started = True
            self._x0 = (self._x.copy(), float(self._ctrl[0]))
        y_true = np.empty((B, 3))
        y_meas = np.empty((B, 3))
        u = np.empty(B)
        aux = np.empty((B, 5))
        states = np.empty((B, 6))
        _simulate_block(self._x, self._ctrl, self._p, wref, tl, noise + faults, y_true, y_meas, u, aux,
                        states)
        self._buf = {"t": t, "u": u, "y": y_meas, "y_true": y_true, "faults": faults, "noise": noise,
                     "omega_ref": wref, "load_torque": tl, "T_em": aux[:, 0], "V_r": aux[:, 1],
                     "i_s": aux[:, 2:4], "state": states, "integrator": aux[:, 4]}
        self._k_block = k0 + B
        self._pos = 0

    def _take(self, K: int) -> dict[str, np.ndarray]:
        parts: list[dict[str, np.ndarray]] = []
        got = 0
        while got < K:
            if self._buf is None or self._pos >= self.block_size:
                self._fill()
            n = min(K - got, self.block_size - self._pos)
            parts.append({k: v[self._pos:self._pos + n] for k, v in self._buf.items()})
            self._pos += n
            got += n
        return {k: np.concatenate([p[k] for p in parts]) for k in DfimRun.ARRAYS}

    # -- public --------------------------------------------------------------------------
    @property
    def sample_time(self) -> float:
        return self.params.sample_time

    def step(self) -> DfimSample:
        """Next sample (streaming interface of a 1 kHz simulator node)."""
        if self._buf is None or self._pos >= self.block_size:
            self._fill()
        b, i = self._buf, self._pos
        self._pos += 1
        return DfimSample(k=int(round(b["t"][i] / self.params.sample_time)), t=float(b["t"][i]),
                          u=float(b["u"][i]), y=b["y"][i].copy(), y_true=b["y_true"][i].copy(),
                          faults=b["faults"][i].copy(), noise=b["noise"][i].copy(),
                          omega_ref=float(b["omega_ref"][i]), load_torque=float(b["load_torque"][i]),
                          T_em=float(b["T_em"][i]), V_r=float(b["V_r"][i]), i_s=b["i_s"][i].copy(),
                          state=b["state"][i].copy(), integrator=float(b["integrator"][i]))

    def advance(self, n_samples: int) -> DfimRun:
        """Next ``n_samples`` samples as a :class:`DfimRun` (continues the stream)."""
        data = self._take(int(n_samples))
        return DfimRun(**data, meta=self.describe())

    def run(self, duration: float, reset: bool = True) -> DfimRun:
        """Simulate ``duration`` seconds (``round(duration/T_s)`` samples) from t = 0
        (``reset=True``) or from the current stream position."""
        duration = float(duration)
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError(f"`duration` = {duration!r}: must be a positive number of seconds")
        if reset:
            self.reset()
        return self.advance(int(round(duration / self.params.sample_time)))

    def describe(self) -> dict:
        """Plain-data provenance (parameters, scenario, seed, faults)."""
        return {"simulator": "dfim_fdi.plant.DfimSimulator", "seed": self.seed,
                "params": self.params.to_dict(), "scenario": self.scenario.to_dict(),
                "faults": self.faults.to_spec(), "block_size": self.block_size,
                "warm_start": self.initial_state is None,
                "initial_state": None if self._x0 is None else
                {"x": self._x0[0].tolist(), "integrator": self._x0[1]}}
