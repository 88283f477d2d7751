"""Augmented-state Kalman filter on a coupled ARX model: sensor-bias (fault) estimates.

Model (one global ARX of order ``n`` with an offset, ``p`` outputs, ``m`` inputs and,
optionally, ``r`` inputs ``d`` that were recorded during identification but are not measured
while monitoring, e.g. a drive's load torque)::

    y(k) = Σ_{i=1..n} A_i y(k−i) + Σ_{i=1..n} B_i u(k−i) + Σ_{i=1..n} D_i d(k−i) + c + e(k),   cov e = Q_e
    y_m(k) = y(k) + b(k) + v(k),    b(k+1) = b(k) + w_b(k),                                      cov v = R, cov w_b = diag(q_b)
    d(k+1) = a_d d(k) + w_d(k),     a_d = exp(−T_s/τ_d),                                         cov w_d = diag(q_d)

State ``x(k) = [z(k); δ(k); b(k)]`` with ``z = [y(k); …; y(k−n+1)]`` (companion form),
``δ = [d(k); …; d(k−n+1)]`` and the sensor biases ``b`` (random walks).  The observer is the
steady-state Kalman filter of that augmented system (gain from the discrete algebraic Riccati
equation, scipy), in predictor–corrector form per sample::

    ν(k) = y_m(k) − z̄_1(k) − b̄(k)                        (innovation, the residual)
    x̂ = x̄ + K ν                                          (correction; f̂ = b̂)
    x̄(k+1) = F x̂ + [Σ B_i u(k+1−i) + c; 0]               (prediction)

The bias estimate ``b̂`` (sensor units) is the fault signal.  The random-walk intensity ``q_b``
sets how fast it follows a sensor step (:func:`bias_intensity_for_time_constant`: 63 % of a
step in ``τ_b``).  Unmeasured inputs are Gauss–Markov (``a_d < 1``, see :func:`kalman_gain`):
the filter then tells a load change from a sensor fault by the way it moves all outputs
through the plant's dynamics, instead of lumping it into the equation error.  This is the
textbook augmented-state design (e.g. Simon, *Optimal State Estimation*, 2006, §7.1; bias
states as in Friedland 1969; the unmeasured inputs are states of the same kind),
used here as a second residual generator for a channel where the multiobserver's
local models are too coarse (docs/speed_channel.md).

Optional cross-leak compensation of some channels' fault signal (``leak_compensation``; a
structured residual, docs/speed_channel.md): a fault of sensor ``i`` moves the other biases'
estimates too, in a way the filter's own dynamics predict.  A second copy of the filter's
linear part (no inputs, no offset) is driven by the other channels' bias estimates outside a
dead zone, ``y_leak = dz(b̂_i, w_i)`` with ``dz(x, w) = sign(x)·max(0, |x| − w)`` (so that their
fault-free noise does not enter), and its bias estimate ``ℓ_j`` of a compensated channel ``j``
is the predicted leak.  The fault signal of ``j`` is then
``dz(b̂_j − ℓ_j, κ·h_j)`` with ``h_j(k) = max(λ h_j(k−1), |ℓ_j(k)|)``, ``λ = exp(−T_s/τ_h)``: the
prediction is subtracted and its error is covered by a dead zone in proportion to the
predicted leak (peak-held for ``τ_h``).  Without another sensor's estimate outside its dead
zone, ``ℓ_j = h_j = 0`` and the fault signal is ``b̂_j`` exactly.  ``f_hat`` stays ``b̂``.

``step`` and ``run_batch`` run one compiled kernel (a block of one sample for ``step``), so
they agree bit for bit.  Model file (YAML)::

    format: fdi_monitor/arx_model
    format_version: 1
    sample_time: 0.001
    output_names: [..]; input_names: [..]
    A: [n × (p × p)]; B: [n × (p × m)]; c: [p]
    D: [n × (p × r)]; disturbance_names: [..]   # optional: unmeasured inputs
    equation_error_cov: (p × p)          # Q_e, e.g. the identification residuals' covariance
    measurement_noise_std: [p]           # √diag R
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numba import njit

from . import ObserverBatch, ObserverStep, register

__all__ = ["ArxModel", "BiasKalmanObserver", "bias_intensity_for_time_constant", "disturbance_pole", "identify_arx",
           "kalman_gain",
           "ARX_FORMAT", "ARX_FORMAT_VERSION"]

ARX_FORMAT = "fdi_monitor/arx_model"
ARX_FORMAT_VERSION = 1


class ArxModel:
    """Coupled ARX model with an offset (module docstring).

    Parameters
    ----------
    A : array (n, p, p)
    B : array (n, p, m)
    c : array (p,)
    sample_time : float
    equation_error_cov : array (p, p)
    measurement_noise_std : array (p,)
    output_names, input_names : sequence of str, optional
    D : array (n, p, r), optional
        Coefficients of ``r`` inputs that are measured during identification only (the DFIM's
        load torque): ``+ Σ D_i d(k−i)`` in the ARX equation.  The observer then estimates
        ``d`` as random-walk states (module docstring); ``None``: no such input.
    disturbance_names : sequence of str, optional

    Raises
    ------
    ValueError
        A shape or value that does not fit (the message names the argument).
    """

    def __init__(self, A, B, c, sample_time: float, equation_error_cov, measurement_noise_std,
                 output_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None,
                 D=None, disturbance_names: Sequence[str] | None = None):
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float)
        if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] < 1:
            raise ValueError(f"`A`: shape {A.shape}, expected (n, p, p) with n ≥ 1")
        n, p = A.shape[0], A.shape[1]
        if B.ndim != 3 or B.shape[:2] != (n, p):
            raise ValueError(f"`B`: shape {B.shape}, expected ({n}, {p}, m)")
        D = np.zeros((n, p, 0)) if D is None else np.asarray(D, dtype=float)
        if D.ndim != 3 or D.shape[:2] != (n, p):
            raise ValueError(f"`D`: shape {D.shape}, expected ({n}, {p}, r)")
        c = np.asarray(c, dtype=float).reshape(-1)
        if c.shape != (p,):
            raise ValueError(f"`c`: {c.size} values, expected {p}")
        Qe = np.asarray(equation_error_cov, dtype=float)
        if Qe.shape != (p, p) or not np.allclose(Qe, Qe.T) or np.min(np.linalg.eigvalsh(Qe)) < 0:
            raise ValueError(f"`equation_error_cov`: expected a symmetric positive semidefinite ({p}, {p}) matrix")
        r = np.asarray(measurement_noise_std, dtype=float).reshape(-1)
        if r.shape != (p,) or np.any(r <= 0) or not np.all(np.isfinite(r)):
            raise ValueError(f"`measurement_noise_std`: expected {p} positive numbers")
        if not (isinstance(sample_time, (int, float)) and sample_time > 0 and math.isfinite(sample_time)):
            raise ValueError(f"`sample_time` = {sample_time!r}: expected a positive number of seconds")
        for name, v in (("A", A), ("B", B), ("c", c), ("D", D)):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"`{name}`: not finite")
        self.A, self.B, self.c, self.D = A, B, c, D
        self.order, self.n_outputs, self.n_inputs, self.n_disturbances = n, p, B.shape[2], D.shape[2]
        self.sample_time = float(sample_time)
        self.equation_error_cov = Qe
        self.measurement_noise_std = r
        self.output_names = tuple(output_names) if output_names is not None else tuple(f"y{j}" for j in range(p))
        self.input_names = tuple(input_names) if input_names is not None else tuple(f"u{j}" for j in range(B.shape[2]))
        if len(self.output_names) != p or len(self.input_names) != self.n_inputs:
            raise ValueError("`output_names` / `input_names`: one name per output / input")
        self.disturbance_names = (tuple(disturbance_names) if disturbance_names is not None
                                  else tuple(f"d{j}" for j in range(self.n_disturbances)))
        if len(self.disturbance_names) != self.n_disturbances:
            raise ValueError("`disturbance_names`: one name per column of `D`")

    def to_dict(self) -> dict:
        d = {"format": ARX_FORMAT, "format_version": ARX_FORMAT_VERSION, "sample_time": self.sample_time,
             "output_names": list(self.output_names), "input_names": list(self.input_names),
             "A": self.A.tolist(), "B": self.B.tolist(), "c": self.c.tolist(),
             "equation_error_cov": self.equation_error_cov.tolist(),
             "measurement_noise_std": self.measurement_noise_std.tolist()}
        if self.n_disturbances:
            d["D"] = self.D.tolist()
            d["disturbance_names"] = list(self.disturbance_names)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ArxModel":
        from fdi_monitor.plaindata import check_header

        check_header(d, "ARX model", ARX_FORMAT, ARX_FORMAT_VERSION, ())
        missing = [k for k in ("A", "B", "c", "sample_time", "equation_error_cov", "measurement_noise_std")
                   if k not in d]
        if missing:
            raise ValueError(f"ARX model: missing key(s) {missing}")
        return cls(d["A"], d["B"], d["c"], float(d["sample_time"]), d["equation_error_cov"],
                   d["measurement_noise_std"], d.get("output_names"), d.get("input_names"),
                   d.get("D"), d.get("disturbance_names"))

    def save(self, path: str | Path, header: str = "") -> None:
        from fdi_monitor.plaindata import write_yaml

        write_yaml(Path(path), self.to_dict(), header)

    @classmethod
    def load(cls, path: str | Path) -> "ArxModel":
        from fdi_monitor.yamlsafe import safe_load_yaml

        return cls.from_dict(safe_load_yaml(path, "ARX model file"))

    def steady_output(self, u: np.ndarray) -> np.ndarray:
        """Equilibrium output for a constant input ``u``: ``(I − Σ A_i)⁻¹ (Σ B_i u + c)``."""
        u = np.asarray(u, dtype=float).reshape(-1)
        return np.linalg.solve(np.eye(self.n_outputs) - self.A.sum(axis=0), self.B.sum(axis=0) @ u + self.c)


def identify_arx(U: np.ndarray, Y: np.ndarray, order: int, sample_time: float,
                 measurement_noise_std: Sequence[float], output_names=None, input_names=None,
                 W: np.ndarray | None = None, disturbance_names=None) -> ArxModel:
    """Least-squares coupled ARX(``order``) with an offset from one record ``U`` (K, m), ``Y``
    (K, p); ``Q_e`` is the covariance of the one-step residuals.

    ``W`` (K, r), optional: inputs recorded during identification that the monitor will not
    measure (the DFIM's load torque); their coefficients become the model's ``D`` and the
    observer estimates them as states.  Raises ``ValueError`` for an order the record cannot
    support or a ``W`` of the wrong length."""
    U = np.asarray(U, dtype=float)
    Y = np.asarray(Y, dtype=float)
    U = U.reshape(Y.shape[0], -1)
    K, p = Y.shape
    m = U.shape[1]
    if W is None:
        Wd = np.zeros((K, 0))
    else:
        Wd = np.asarray(W, dtype=float)
        if Wd.size % K:
            raise ValueError(f"`W`: {Wd.size} values, expected a multiple of the record length {K}")
        # centred: the offset c carries the mean disturbance, the states only its deviations
        Wd = Wd.reshape(K, -1)
        Wd = Wd - Wd.mean(axis=0)
    r = Wd.shape[1]
    n = int(order)
    if n < 1 or K <= 10 * n * (p + m + r):
        raise ValueError(f"`order` = {order}: expected ≥ 1 and a record much longer than the regressor")
    Phi = np.hstack([Y[n - i - 1:K - i - 1] for i in range(n)] + [U[n - i - 1:K - i - 1] for i in range(n)]
                    + [Wd[n - i - 1:K - i - 1] for i in range(n)] + [np.ones((K - n, 1))])
    theta, *_ = np.linalg.lstsq(Phi, Y[n:], rcond=None)
    res = Y[n:] - Phi @ theta
    A = np.stack([theta[i * p:(i + 1) * p].T for i in range(n)])
    B = np.stack([theta[n * p + i * m:n * p + (i + 1) * m].T for i in range(n)])
    o = n * (p + m)
    D = np.stack([theta[o + i * r:o + (i + 1) * r].T for i in range(n)]) if r else None
    c = theta[-1]
    return ArxModel(A, B, c, sample_time, np.cov(res.T).reshape(p, p), measurement_noise_std,
                    output_names, input_names, D, disturbance_names)


def _augmented(model: ArxModel, disturbance_pole: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``F``, ``H`` of the augmented state ``[z (n p) | δ (n r) | b (p)]`` (module docstring);
    ``disturbance_pole`` = ``a_d`` (one per unmeasured input) of ``d(k+1) = a_d d(k) + w_d``."""
    n, p, r = model.order, model.n_outputs, model.n_disturbances
    N, Nd = n * p, n * r
    F = np.zeros((N + Nd + p, N + Nd + p))
    for i in range(n):
        F[:p, i * p:(i + 1) * p] = model.A[i]
        if r:
            F[:p, N + i * r:N + (i + 1) * r] = model.D[i]
    F[p:N, :N - p] = np.eye(N - p)
    if r:
        F[N:N + r, N:N + r] = np.diag(np.ones(r) if disturbance_pole is None else disturbance_pole)
        F[N + r:N + Nd, N:N + Nd - r] = np.eye(Nd - r)       # its past values shift
    F[N + Nd:, N + Nd:] = np.eye(p)
    H = np.zeros((p, N + Nd + p))
    H[:, :p] = np.eye(p)
    H[:, N + Nd:] = np.eye(p)
    return F, H


def kalman_gain(model: ArxModel, bias_intensity: Sequence[float],
                disturbance_intensity: Sequence[float] | None = None,
                disturbance_time_constant: Sequence[float] | None = None) -> np.ndarray:
    """Steady-state Kalman gain (rows: the augmented state, columns: the ``p`` outputs) for
    the bias random-walk intensities ``q_b`` (one per output, > 0) and, for a model with
    unmeasured inputs, their intensities ``q_d`` and correlation times ``τ_d`` (s, one each per
    unmeasured input, > 0).

    Notes
    -----
    ``P`` solves the discrete algebraic Riccati equation of ``(F, H)`` with process noise
    ``Q = blkdiag(Q_e, 0, diag q_d, 0, diag q_b)`` and ``R = diag(σ²)``;
    ``K = P Hᵀ (H P Hᵀ + R)⁻¹`` (the filter form: correction at the current sample).  The
    unmeasured inputs are first-order Gauss–Markov, ``a_d = exp(−T_s/τ_d)``: a random walk
    (``a_d = 1``) would make a constant disturbance indistinguishable from a combination of
    constant sensor biases (one more constant unknown than outputs), an unobservable mode on
    the unit circle, and the Riccati equation would have no stabilising solution.
    """
    from scipy.linalg import solve_discrete_are

    qb = np.asarray(bias_intensity, dtype=float).reshape(-1)
    p, r, n = model.n_outputs, model.n_disturbances, model.order
    if qb.shape != (p,) or np.any(qb <= 0) or not np.all(np.isfinite(qb)):
        raise ValueError(f"`bias_intensity` = {qb.tolist()}: expected {p} positive numbers")
    qd = np.zeros(0) if disturbance_intensity is None else np.asarray(disturbance_intensity, dtype=float).reshape(-1)
    if qd.shape != (r,) or np.any(qd <= 0) or not np.all(np.isfinite(qd)):
        raise ValueError(f"`disturbance_intensity` = {qd.tolist()}: expected {r} positive numbers "
                         f"(one per unmeasured input of the model)")
    F, H = _augmented(model, disturbance_pole(model, disturbance_time_constant))
    N, Nd = n * p, n * r
    Q = np.zeros_like(F)
    Q[:p, :p] = model.equation_error_cov
    if r:
        Q[N:N + r, N:N + r] = np.diag(qd)
    Q[N + Nd:, N + Nd:] = np.diag(qb)
    R = np.diag(model.measurement_noise_std ** 2)
    # a tiny regularisation keeps the Riccati solver away from the singular shift states
    P = solve_discrete_are(F.T, H.T, Q + 1e-12 * np.eye(F.shape[0]), R)
    return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)


def disturbance_pole(model: ArxModel, disturbance_time_constant: Sequence[float] | None) -> np.ndarray:
    """``a_d = exp(−T_s/τ_d)`` per unmeasured input (``kalman_gain``'s Notes); raises
    ``ValueError`` unless ``τ_d`` gives one positive time constant per unmeasured input."""
    r = model.n_disturbances
    if r == 0:
        return np.ones(0)
    if disturbance_time_constant is None:
        raise ValueError(f"`disturbance_time_constant`: the model has {r} unmeasured input(s); one τ_d (s) each is required")
    tau = np.broadcast_to(np.asarray(disturbance_time_constant, dtype=float).reshape(-1), (r,))
    if np.any(~np.isfinite(tau)) or np.any(tau <= 0):
        raise ValueError(f"`disturbance_time_constant` = {tau.tolist()}: expected {r} positive seconds")
    return np.exp(-model.sample_time / tau)


@njit(cache=True)
def _predict(F, xh, st):
    """``st ← F x̂``, skipping the structural zeros of the companion-form ``F``."""
    Nx = F.shape[0]
    for i in range(Nx):
        acc = 0.0
        for l in range(Nx):
            f = F[i, l]
            if f != 0.0:
                acc += f * xh[l]
        st[i] = acc


@njit(cache=True)
def _kf_block(U, Y, F, Bs, c, Kg, st, OUT):
    """The filter on a block (module docstring).  ``st = [x̄ (N_x) | u history (n m)]`` with
    ``x̄ = [z̄ | δ̄ | b̄]``, the bias last; each ``OUT`` row = ``[x̂ (N_x) | ŷ (p) | f̂ (p) | ν (p) |
    b̂ (p)]``."""
    K, p = Y.shape
    Nx = F.shape[0]
    Nb = Nx - p
    nm = Bs.shape[1]
    m = U.shape[1]
    nu = np.empty(p)
    xh = np.empty(Nx)
    for k in range(K):
        for j in range(p):
            yh = st[j] + st[Nb + j]
            nu[j] = Y[k, j] - yh
            OUT[k, Nx + j] = yh
        for i in range(Nx):
            acc = st[i]
            for j in range(p):
                acc += Kg[i, j] * nu[j]
            xh[i] = acc
        for i in range(Nx):
            OUT[k, i] = xh[i]
        for j in range(p):
            OUT[k, Nx + p + j] = xh[Nb + j]
            OUT[k, Nx + 2 * p + j] = nu[j]
            OUT[k, Nx + 3 * p + j] = xh[Nb + j]
        # input history: newest first
        o = Nx
        for i in range(nm - 1, m - 1, -1):
            st[o + i] = st[o + i - m]
        for q in range(m):
            st[o + q] = U[k, q]
        # prediction x̄ = F x̂ (+ the ARX input terms and offset in the newest output block)
        _predict(F, xh, st)
        for j in range(p):
            acc = c[j]
            for i in range(nm):
                acc += Bs[j, i] * st[o + i]
            st[j] += acc


@njit(cache=True)
def _leak_block(Bh, F, Kg, dead_zone, target, widen, lam, st, env, FS):
    """Cross-leak compensation on a block (module docstring).  ``Bh`` (K, p): the bias
    estimates; ``st`` (N_x): the leak filter's predicted state; ``env`` (p): the peak-held
    ``|ℓ|``; ``target`` (p) 1 for a compensated channel; ``FS`` (K, p) is overwritten in the
    compensated columns with their compensated fault signal."""
    K, p = Bh.shape
    Nx = F.shape[0]
    Nb = Nx - p
    yl = np.empty(p)
    nu = np.empty(p)
    xh = np.empty(Nx)
    for k in range(K):
        for j in range(p):
            v = 0.0
            if target[j] == 0:
                a = abs(Bh[k, j]) - dead_zone[j]
                if a > 0.0:
                    v = a if Bh[k, j] > 0.0 else -a
            yl[j] = v
            nu[j] = yl[j] - st[j] - st[Nb + j]
        for i in range(Nx):
            acc = st[i]
            for j in range(p):
                acc += Kg[i, j] * nu[j]
            xh[i] = acc
        for j in range(p):
            if target[j] != 0:
                leak = xh[Nb + j]
                h = lam * env[j]
                al = abs(leak)
                env[j] = h if h > al else al
                r = Bh[k, j] - leak
                a = abs(r) - widen * env[j]
                FS[k, j] = 0.0 if a <= 0.0 else (a if r > 0.0 else -a)
        _predict(F, xh, st)


def bias_intensity_for_time_constant(model: ArxModel, tau_b: Sequence[float] | float,
                                     passes: int = 2, steps: int = 16,
                                     disturbance_intensity: Sequence[float] | None = None,
                                     disturbance_time_constant: Sequence[float] | None = None) -> np.ndarray:
    """Random-walk intensities ``q_b`` for which the bias estimate of each channel reaches
    63 % of a unit sensor step within ``τ_b`` seconds (from the model's equilibrium at zero
    input; bisection in log q per channel, ``passes`` rounds over the channels since the
    channels' gains interact); ``disturbance_intensity``, ``disturbance_time_constant``: the
    ``q_d``, ``τ_d`` the observer will use."""
    p = model.n_outputs
    tau = np.broadcast_to(np.asarray(tau_b, dtype=float), (p,)).copy()
    if np.any(tau <= 0):
        raise ValueError(f"`tau_b` = {tau.tolist()}: expected positive seconds")
    ts = model.sample_time
    y0 = model.steady_output(np.zeros(model.n_inputs))

    def rise_time(qb, j):
        obs = BiasKalmanObserver(model, qb, disturbance_intensity=disturbance_intensity,
                                 disturbance_time_constant=disturbance_time_constant)
        L = int(math.ceil(2 * tau[j] / ts)) + 1
        Y = np.tile(y0, (L, 1))
        Y[1:, j] += 1.0
        Uz = np.zeros((L, model.n_inputs))
        obs.reset(Uz[0], Y[0])
        b = obs.run_batch(Uz, Y).fault_signal[1:, j]
        idx = np.flatnonzero(b >= 0.63)
        return (idx[0] + 1) * ts if idx.size else math.inf

    qb = np.full(p, 1e-6)
    for _ in range(passes):
        for j in range(p):
            lo, hi = -16.0, 2.0
            for _ in range(steps):
                mid = 0.5 * (lo + hi)
                q = qb.copy()
                q[j] = 10.0 ** mid
                if rise_time(q, j) > tau[j]:
                    lo = mid
                else:
                    hi = mid
            qb[j] = 10.0 ** hi
    return qb


class BiasKalmanObserver:
    """Steady-state augmented Kalman filter estimating sensor biases (module docstring).

    Parameters
    ----------
    model : ArxModel
    bias_intensity : sequence of float
        Random-walk intensities ``q_b`` (one per output; see
        :func:`bias_intensity_for_time_constant`).
    fault_names : sequence of str, optional
        Default: the model's output names (one sensor-bias fault per output).
    disturbance_intensity, disturbance_time_constant : sequence of float, optional
        Intensities ``q_d`` and correlation times ``τ_d`` (s) of the model's unmeasured inputs
        (one each per column of ``model.D``; required when the model has any, e.g. the DFIM's
        load torque; :func:`kalman_gain`).
    leak_compensation : mapping, optional
        ``{channels: [output names], dead_zone: [w_i (p)], widen: κ, hold_time: τ_h (s)}``: the
        cross-leak compensation of the module docstring for those channels' fault signal.

    Raises
    ------
    ValueError
        A malformed ``leak_compensation`` (unknown channel, all channels compensated, negative
        dead zone or widening, non-positive hold time).
    """

    kind = "kalman_bias"

    def __init__(self, model: ArxModel, bias_intensity: Sequence[float], fault_names: Sequence[str] | None = None,
                 disturbance_intensity: Sequence[float] | None = None,
                 disturbance_time_constant: Sequence[float] | None = None,
                 leak_compensation: Mapping[str, Any] | None = None):
        if not isinstance(model, ArxModel):
            raise TypeError(f"`model`: expected an ArxModel, got {type(model).__name__}")
        self.model = model
        self.bias_intensity = np.asarray(bias_intensity, dtype=float).reshape(-1)
        self.disturbance_intensity = (None if disturbance_intensity is None
                                      else np.asarray(disturbance_intensity, dtype=float).reshape(-1))
        self.disturbance_time_constant = (None if disturbance_time_constant is None
                                          else np.asarray(disturbance_time_constant, dtype=float).reshape(-1))
        self._K = np.ascontiguousarray(kalman_gain(model, self.bias_intensity, self.disturbance_intensity,
                                                   self.disturbance_time_constant))
        n, p, m, r = model.order, model.n_outputs, model.n_inputs, model.n_disturbances
        self._N = n * p
        self._Nx = n * (p + r) + p
        F, _ = _augmented(model, disturbance_pole(model, self.disturbance_time_constant))
        self._F = np.ascontiguousarray(F)
        self._Bs = np.ascontiguousarray(np.hstack(list(model.B)))
        self._c = np.ascontiguousarray(model.c)
        self._st = np.zeros(self._Nx + n * m)
        self.leak_compensation = self._check_leak(leak_compensation, model, p)
        self._leak_st = np.zeros(self._Nx)
        self._leak_env = np.zeros(p)
        self.output_names = model.output_names
        self.fault_names = tuple(fault_names) if fault_names is not None else model.output_names
        if len(self.fault_names) != p:
            raise ValueError(f"`fault_names`: {len(self.fault_names)} names, expected {p}")
        self.sample_time = model.sample_time
        self._width = self._Nx + 4 * p
        self.reset()

    def reset(self, u0: np.ndarray | None = None, y0: np.ndarray | None = None) -> None:
        """Restart with b̄ = 0 and δ̄ = 0; with ``u0`` (and ``y0``) the past outputs start at
        ``y0`` (else the model's equilibrium for ``u0``) and the input history at ``u0``;
        without, at the equilibrium for zero input."""
        m, p, n = self.model.n_inputs, self.model.n_outputs, self.model.order
        u = np.zeros(m) if u0 is None else np.asarray(u0, dtype=float).reshape(-1)
        if u.shape != (m,):
            raise ValueError(f"`u0`: {u.size} values, expected {m}")
        if y0 is not None:
            y = np.asarray(y0, dtype=float).reshape(-1)
            if y.shape != (p,):
                raise ValueError(f"`y0`: {y.size} values, expected {p}")
        else:
            y = self.model.steady_output(u)
        self._st[:self._N] = np.tile(y, n)
        self._st[self._N:self._Nx] = 0.0
        self._st[self._Nx:] = np.tile(u, n)
        self._leak_st[:] = 0.0
        self._leak_env[:] = 0.0

    @staticmethod
    def _check_leak(cfg, model: ArxModel, p: int) -> dict | None:
        """The ``leak_compensation`` mapping, checked, with arrays for the kernel (or None)."""
        if cfg is None:
            return None
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`leak_compensation`: expected a mapping, got {type(cfg).__name__}")
        known = {"channels", "dead_zone", "widen", "hold_time"}
        if set(cfg) != known:
            raise ValueError(f"`leak_compensation`: keys {sorted(cfg)}, expected {sorted(known)}")
        names = cfg["channels"]
        if isinstance(names, str) or not names or any(n not in model.output_names for n in names):
            raise ValueError(f"`leak_compensation.channels` = {names!r}: expected a list of output names "
                             f"of the model {list(model.output_names)}")
        target = np.zeros(p, dtype=np.int64)
        target[[model.output_names.index(n) for n in names]] = 1
        if target.all():
            raise ValueError("`leak_compensation.channels`: at least one channel must stay uncompensated (the source)")
        dz = np.asarray(cfg["dead_zone"], dtype=float).reshape(-1)
        if dz.shape != (p,) or not np.all(np.isfinite(dz)) or np.any(dz < 0):
            raise ValueError(f"`leak_compensation.dead_zone` = {cfg['dead_zone']!r}: expected {p} non-negative "
                             f"numbers (output units)")
        widen, hold = cfg["widen"], cfg["hold_time"]
        if not (isinstance(widen, (int, float)) and math.isfinite(widen) and widen >= 0):
            raise ValueError(f"`leak_compensation.widen` = {widen!r}: expected a non-negative number")
        if not (isinstance(hold, (int, float)) and math.isfinite(hold) and hold > 0):
            raise ValueError(f"`leak_compensation.hold_time` = {hold!r}: expected a positive number of seconds")
        return {"channels": list(names), "dead_zone": dz.tolist(), "widen": float(widen), "hold_time": float(hold),
                "_target": target, "_dz": np.ascontiguousarray(dz),
                "_lam": math.exp(-model.sample_time / float(hold))}

    def _split(self, OUT: np.ndarray):
        N, p = self._Nx, self.model.n_outputs
        return (OUT[:, :N], OUT[:, N:N + p], OUT[:, N + p:N + 2 * p],
                OUT[:, N + 2 * p:N + 3 * p], OUT[:, N + 3 * p:N + 4 * p])

    def run_batch(self, U: np.ndarray, Y: np.ndarray) -> ObserverBatch:
        """A whole record ``U`` (K, m), ``Y`` (K, p); the same numbers as K :meth:`step` calls."""
        m, p = self.model.n_inputs, self.model.n_outputs
        Y = np.ascontiguousarray(np.asarray(Y, dtype=float))
        if Y.ndim != 2 or Y.shape[1] != p:
            raise ValueError(f"`Y`: shape {Y.shape}, expected (K, {p})")
        U = np.ascontiguousarray(np.asarray(U, dtype=float).reshape(Y.shape[0], -1))
        if U.shape[1] != m:
            raise ValueError(f"`U`: shape {U.shape}, expected ({Y.shape[0]}, {m})")
        OUT = np.empty((Y.shape[0], self._width))
        _kf_block(U, Y, self._F, self._Bs, self._c, self._K, self._st, OUT)
        x, yh, f, r, fs = self._split(OUT)
        lc = self.leak_compensation
        if lc is not None:
            fs = np.ascontiguousarray(fs)
            _leak_block(np.ascontiguousarray(f), self._F, self._K, lc["_dz"], lc["_target"], lc["widen"],
                        lc["_lam"], self._leak_st, self._leak_env, fs)
        return ObserverBatch(x, yh, f, r, fs, np.zeros((Y.shape[0], 0)))

    def step(self, u: np.ndarray, y: np.ndarray) -> ObserverStep:
        """One sample: the batch kernel on a block of one."""
        b = self.run_batch(np.asarray(u, dtype=float).reshape(1, -1), np.asarray(y, dtype=float).reshape(1, -1))
        return ObserverStep(b.x_hat[0], b.y_hat[0], b.f_hat[0], b.residual[0], b.fault_signal[0], np.zeros(0))

    def get_state(self) -> dict:
        state = {"kind": self.kind, "state": self._st.tolist()}
        if self.leak_compensation is not None:
            state["leak_state"] = self._leak_st.tolist()
            state["leak_envelope"] = self._leak_env.tolist()
        return state

    def set_state(self, state: Mapping[str, Any]) -> None:
        s = np.asarray(state["state"], dtype=float).reshape(-1)
        if s.shape != self._st.shape:
            raise ValueError(f"state: `state` has {s.size} values, expected {self._st.size}")
        if self.leak_compensation is not None:
            for key, cur in (("leak_state", self._leak_st), ("leak_envelope", self._leak_env)):
                if key not in state:
                    raise ValueError(f"state: `{key}` is missing (the observer compensates the cross leak)")
                v = np.asarray(state[key], dtype=float).reshape(-1)
                if v.shape != cur.shape:
                    raise ValueError(f"state: `{key}` has {v.size} values, expected {cur.size}")
                cur[:] = v
        self._st[:] = s

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_dir: str | Path = ".") -> "BiasKalmanObserver":
        """``{kind: kalman_bias, model: FILE | mapping, bias_intensity: [q_b…] | bias_time_constant:
        τ_b, disturbance_intensity: [q_d…], disturbance_time_constant: [τ_d…], fault_names,
        leak_compensation: {channels, dead_zone, widen, hold_time}}`` (the last optional, module
        docstring); a
        relative model path is relative to ``base_dir``; the two ``disturbance_*`` keys are
        required for a model with unmeasured inputs."""
        from .pi_multiobserver import _resolve

        known = {"kind", "model", "bias_intensity", "bias_time_constant", "disturbance_intensity",
                 "disturbance_time_constant", "fault_names", "leak_compensation"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"observer config: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        if "model" not in cfg:
            raise ValueError("observer config: `model` (an fdi_monitor/arx_model file or mapping) is missing")
        model = cfg["model"]
        model = (ArxModel.load(_resolve(model, Path(base_dir))) if isinstance(model, (str, Path))
                 else ArxModel.from_dict(model))
        qd, tau_d = cfg.get("disturbance_intensity"), cfg.get("disturbance_time_constant")
        if model.n_disturbances and (qd is None or tau_d is None):
            raise ValueError(f"observer config: the model has unmeasured inputs {list(model.disturbance_names)}: "
                             f"`disturbance_intensity` and `disturbance_time_constant` (one per input) are required")
        if "bias_intensity" in cfg:
            qb = cfg["bias_intensity"]
        elif "bias_time_constant" in cfg:
            qb = bias_intensity_for_time_constant(model, cfg["bias_time_constant"], disturbance_intensity=qd,
                                                  disturbance_time_constant=tau_d)
        else:
            raise ValueError("observer config: `bias_intensity` or `bias_time_constant` (s) is required")
        return cls(model, qb, cfg.get("fault_names"), qd, tau_d, cfg.get("leak_compensation"))


register(BiasKalmanObserver.kind, BiasKalmanObserver)
