"""Augmented-state Kalman filter on a coupled ARX model: sensor-bias (fault) estimates.

Model (one global ARX of order ``n`` with an offset, ``p`` outputs, ``m`` inputs)::

    y(k) = Σ_{i=1..n} A_i y(k−i) + Σ_{i=1..n} B_i u(k−i) + c + e(k),     cov e = Q_e
    y_m(k) = y(k) + b(k) + v(k),    b(k+1) = b(k) + w_b(k),              cov v = R, cov w_b = diag(q_b)

State ``z(k) = [y(k); y(k−1); …; y(k−n+1)]`` (companion form) plus the sensor biases ``b``
(random walks).  The observer is the steady-state Kalman filter of that augmented system
(gain from the discrete algebraic Riccati equation, scipy), in predictor–corrector form per
sample::

    ν(k) = y_m(k) − z̄_1(k) − b̄(k)                       (innovation, the residual)
    ẑ = z̄ + K_z ν,  b̂ = b̄ + K_b ν                       (correction; f̂ = b̂)
    z̄(k+1) = F ẑ + [Σ B_i u(k+1−i) + c; 0],  b̄(k+1) = b̂

The bias estimate ``b̂`` (sensor units) is the fault signal.  The random-walk intensity ``q_b``
sets how fast it follows a sensor step (:func:`bias_intensity_for_time_constant`: 63 % of a
step in ``τ_b``).  This is the textbook augmented-state design (e.g. Simon, *Optimal State
Estimation*, 2006, §7.1; bias states as in Friedland 1969), used here as a second residual
generator for a channel where the multiobserver's local models are too coarse.

``step`` and ``run_batch`` run one compiled kernel (a block of one sample for ``step``), so
they agree bit for bit.  Model file (YAML)::

    format: fdi_monitor/arx_model
    format_version: 1
    sample_time: 0.001
    output_names: [..]; input_names: [..]
    A: [n × (p × p)]; B: [n × (p × m)]; c: [p]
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

__all__ = ["ArxModel", "BiasKalmanObserver", "bias_intensity_for_time_constant", "identify_arx",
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

    Raises
    ------
    ValueError
        A shape or value that does not fit (the message names the argument).
    """

    def __init__(self, A, B, c, sample_time: float, equation_error_cov, measurement_noise_std,
                 output_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None):
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float)
        if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] < 1:
            raise ValueError(f"`A`: shape {A.shape}, expected (n, p, p) with n ≥ 1")
        n, p = A.shape[0], A.shape[1]
        if B.ndim != 3 or B.shape[:2] != (n, p):
            raise ValueError(f"`B`: shape {B.shape}, expected ({n}, {p}, m)")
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
        for name, v in (("A", A), ("B", B), ("c", c)):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"`{name}`: not finite")
        self.A, self.B, self.c = A, B, c
        self.order, self.n_outputs, self.n_inputs = n, p, B.shape[2]
        self.sample_time = float(sample_time)
        self.equation_error_cov = Qe
        self.measurement_noise_std = r
        self.output_names = tuple(output_names) if output_names is not None else tuple(f"y{j}" for j in range(p))
        self.input_names = tuple(input_names) if input_names is not None else tuple(f"u{j}" for j in range(B.shape[2]))
        if len(self.output_names) != p or len(self.input_names) != self.n_inputs:
            raise ValueError("`output_names` / `input_names`: one name per output / input")

    def to_dict(self) -> dict:
        return {"format": ARX_FORMAT, "format_version": ARX_FORMAT_VERSION, "sample_time": self.sample_time,
                "output_names": list(self.output_names), "input_names": list(self.input_names),
                "A": self.A.tolist(), "B": self.B.tolist(), "c": self.c.tolist(),
                "equation_error_cov": self.equation_error_cov.tolist(),
                "measurement_noise_std": self.measurement_noise_std.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ArxModel":
        from fdi_monitor.plaindata import check_header

        check_header(d, "ARX model", ARX_FORMAT, ARX_FORMAT_VERSION, ())
        missing = [k for k in ("A", "B", "c", "sample_time", "equation_error_cov", "measurement_noise_std")
                   if k not in d]
        if missing:
            raise ValueError(f"ARX model: missing key(s) {missing}")
        return cls(d["A"], d["B"], d["c"], float(d["sample_time"]), d["equation_error_cov"],
                   d["measurement_noise_std"], d.get("output_names"), d.get("input_names"))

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
                 measurement_noise_std: Sequence[float], output_names=None, input_names=None) -> ArxModel:
    """Least-squares coupled ARX(``order``) with an offset from one record ``U`` (K, m), ``Y``
    (K, p); ``Q_e`` is the covariance of the one-step residuals."""
    U = np.asarray(U, dtype=float)
    Y = np.asarray(Y, dtype=float)
    U = U.reshape(Y.shape[0], -1)
    K, p = Y.shape
    m = U.shape[1]
    n = int(order)
    if n < 1 or K <= 10 * n * (p + m):
        raise ValueError(f"`order` = {order}: expected ≥ 1 and a record much longer than the regressor")
    Phi = np.hstack([Y[n - i - 1:K - i - 1] for i in range(n)] + [U[n - i - 1:K - i - 1] for i in range(n)]
                    + [np.ones((K - n, 1))])
    theta, *_ = np.linalg.lstsq(Phi, Y[n:], rcond=None)
    res = Y[n:] - Phi @ theta
    A = np.stack([theta[i * p:(i + 1) * p].T for i in range(n)])
    B = np.stack([theta[n * p + i * m:n * p + (i + 1) * m].T for i in range(n)])
    c = theta[-1]
    return ArxModel(A, B, c, sample_time, np.cov(res.T).reshape(p, p), measurement_noise_std,
                    output_names, input_names)


def _augmented(model: ArxModel) -> tuple[np.ndarray, np.ndarray]:
    n, p = model.order, model.n_outputs
    N = n * p
    F = np.zeros((N + p, N + p))
    for i in range(n):
        F[:p, i * p:(i + 1) * p] = model.A[i]
    F[p:N, :N - p] = np.eye(N - p)
    F[N:, N:] = np.eye(p)
    H = np.zeros((p, N + p))
    H[:, :p] = np.eye(p)
    H[:, N:] = np.eye(p)
    return F, H


def kalman_gain(model: ArxModel, bias_intensity: Sequence[float]) -> np.ndarray:
    """Steady-state Kalman gain ``[K_z; K_b]`` ((n p + p) × p) of the augmented system for
    the random-walk intensities ``q_b`` (one per output, > 0)."""
    from scipy.linalg import solve_discrete_are

    qb = np.asarray(bias_intensity, dtype=float).reshape(-1)
    p = model.n_outputs
    if qb.shape != (p,) or np.any(qb <= 0) or not np.all(np.isfinite(qb)):
        raise ValueError(f"`bias_intensity` = {qb.tolist()}: expected {p} positive numbers")
    F, H = _augmented(model)
    N = F.shape[0] - p
    Q = np.zeros_like(F)
    Q[:p, :p] = model.equation_error_cov
    Q[N:, N:] = np.diag(qb)
    R = np.diag(model.measurement_noise_std ** 2)
    # a tiny regularisation keeps the Riccati solver away from the singular shift states
    P = solve_discrete_are(F.T, H.T, Q + 1e-12 * np.eye(F.shape[0]), R)
    return P @ H.T @ np.linalg.inv(H @ P @ H.T + R)


@njit(cache=True)
def _kf_block(U, Y, As, Bs, c, Kg, st, OUT):
    """The filter on a block (module docstring).  ``st = [z̄ (N) | b̄ (p) | u history (n m)]``;
    each ``OUT`` row = ``[ẑ (N) | b̂ (p) | ŷ (p) | f̂ (p) | ν (p) | b̂ (p)]``."""
    K, p = Y.shape
    N = As.shape[1]
    nm = Bs.shape[1]
    m = U.shape[1]
    nu = np.empty(p)
    xh = np.empty(N + p)
    for k in range(K):
        for j in range(p):
            yh = st[j] + st[N + j]
            nu[j] = Y[k, j] - yh
            OUT[k, N + p + j] = yh
        for i in range(N + p):
            acc = st[i]
            for j in range(p):
                acc += Kg[i, j] * nu[j]
            xh[i] = acc
        for i in range(N + p):
            OUT[k, i] = xh[i]
        for j in range(p):
            OUT[k, N + 2 * p + j] = xh[N + j]
            OUT[k, N + 3 * p + j] = nu[j]
            OUT[k, N + 4 * p + j] = xh[N + j]
        # input history: newest first
        o = N + p
        for i in range(nm - 1, m - 1, -1):
            st[o + i] = st[o + i - m]
        for q in range(m):
            st[o + q] = U[k, q]
        # prediction: shift the past outputs, new top block from the ARX equation
        for i in range(N - 1, p - 1, -1):
            st[i] = xh[i - p]
        for j in range(p):
            acc = c[j]
            for i in range(N):
                acc += As[j, i] * xh[i]
            for i in range(nm):
                acc += Bs[j, i] * st[o + i]
            st[j] = acc
        for j in range(p):
            st[N + j] = xh[N + j]


def bias_intensity_for_time_constant(model: ArxModel, tau_b: Sequence[float] | float,
                                     passes: int = 2, steps: int = 16) -> np.ndarray:
    """Random-walk intensities ``q_b`` for which the bias estimate of each channel reaches
    63 % of a unit sensor step within ``τ_b`` seconds (from the model's equilibrium at zero
    input; bisection in log q per channel, ``passes`` rounds over the channels since the
    channels' gains interact)."""
    p = model.n_outputs
    tau = np.broadcast_to(np.asarray(tau_b, dtype=float), (p,)).copy()
    if np.any(tau <= 0):
        raise ValueError(f"`tau_b` = {tau.tolist()}: expected positive seconds")
    ts = model.sample_time
    y0 = model.steady_output(np.zeros(model.n_inputs))

    def rise_time(qb, j):
        obs = BiasKalmanObserver(model, qb)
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
    """

    kind = "kalman_bias"

    def __init__(self, model: ArxModel, bias_intensity: Sequence[float], fault_names: Sequence[str] | None = None):
        if not isinstance(model, ArxModel):
            raise TypeError(f"`model`: expected an ArxModel, got {type(model).__name__}")
        self.model = model
        self.bias_intensity = np.asarray(bias_intensity, dtype=float).reshape(-1)
        self._K = np.ascontiguousarray(kalman_gain(model, self.bias_intensity))
        n, p, m = model.order, model.n_outputs, model.n_inputs
        self._N = n * p
        self._As = np.ascontiguousarray(np.hstack(list(model.A)))
        self._Bs = np.ascontiguousarray(np.hstack(list(model.B)))
        self._c = np.ascontiguousarray(model.c)
        self._st = np.zeros(self._N + p + n * m)
        self.output_names = model.output_names
        self.fault_names = tuple(fault_names) if fault_names is not None else model.output_names
        if len(self.fault_names) != p:
            raise ValueError(f"`fault_names`: {len(self.fault_names)} names, expected {p}")
        self.sample_time = model.sample_time
        self._width = self._N + 5 * p
        self.reset()

    def reset(self, u0: np.ndarray | None = None, y0: np.ndarray | None = None) -> None:
        """Restart with b̄ = 0; with ``u0`` (and ``y0``) the past outputs start at ``y0`` (else
        the model's equilibrium for ``u0``) and the input history at ``u0``; without, at the
        equilibrium for zero input."""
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
        self._st[self._N:self._N + p] = 0.0
        self._st[self._N + p:] = np.tile(u, n)

    def _split(self, OUT: np.ndarray):
        N, p = self._N, self.model.n_outputs
        return (OUT[:, :N + p], OUT[:, N + p:N + 2 * p], OUT[:, N + 2 * p:N + 3 * p],
                OUT[:, N + 3 * p:N + 4 * p], OUT[:, N + 4 * p:N + 5 * p])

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
        _kf_block(U, Y, self._As, self._Bs, self._c, self._K, self._st, OUT)
        x, yh, f, r, fs = self._split(OUT)
        return ObserverBatch(x, yh, f, r, fs, np.zeros((Y.shape[0], 0)))

    def step(self, u: np.ndarray, y: np.ndarray) -> ObserverStep:
        """One sample: the batch kernel on a block of one."""
        b = self.run_batch(np.asarray(u, dtype=float).reshape(1, -1), np.asarray(y, dtype=float).reshape(1, -1))
        return ObserverStep(b.x_hat[0], b.y_hat[0], b.f_hat[0], b.residual[0], b.fault_signal[0], np.zeros(0))

    def get_state(self) -> dict:
        return {"kind": self.kind, "state": self._st.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        s = np.asarray(state["state"], dtype=float).reshape(-1)
        if s.shape != self._st.shape:
            raise ValueError(f"state: `state` has {s.size} values, expected {self._st.size}")
        self._st[:] = s

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_dir: str | Path = ".") -> "BiasKalmanObserver":
        """``{kind: kalman_bias, model: FILE | mapping, bias_intensity: [q_b…] | bias_time_constant:
        τ_b, fault_names}``; a relative model path is relative to ``base_dir``."""
        from .pi_multiobserver import _resolve

        known = {"kind", "model", "bias_intensity", "bias_time_constant", "fault_names"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"observer config: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        if "model" not in cfg:
            raise ValueError("observer config: `model` (an fdi_monitor/arx_model file or mapping) is missing")
        model = cfg["model"]
        model = (ArxModel.load(_resolve(model, Path(base_dir))) if isinstance(model, (str, Path))
                 else ArxModel.from_dict(model))
        if "bias_intensity" in cfg:
            qb = cfg["bias_intensity"]
        elif "bias_time_constant" in cfg:
            qb = bias_intensity_for_time_constant(model, cfg["bias_time_constant"])
        else:
            raise ValueError("observer config: `bias_intensity` or `bias_time_constant` (s) is required")
        return cls(model, qb, cfg.get("fault_names"))


register(BiasKalmanObserver.kind, BiasKalmanObserver)
