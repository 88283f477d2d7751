"""The reported fault estimate: a signed low pass of the observer's fault signal (paper [DFIM],
docs/seed000.md), optionally restarted at detected edges.

The observer's fault signal (DFIM: ``M f̂`` in sensor units) is what the evaluation tests, and
it is the raw estimate of the sensor fault.  On the nonlinear plant its model-mismatch
transients (raw residuals spike at every reference step, docs/seed000.md) make it a poor
*estimate* even where detection works, while a signed low pass ``LPF_τ(M f̂)`` tracks slow
faults with a small lag and much less noise.  :class:`FaultEstimateFilter` is that filter, kept
apart from the detection source so a monitor can report a smoothed estimate without changing
what it tests.

A single time constant cannot suit every fault shape: long enough to smooth a step, it smears
a 0.5 s pulse and lags a drift.  With ``edge`` the filter *adapts its smoothing to the fault's
shape*: the estimate is the running mean of the fault signal since the last detected change
(capped at the memory of the long time constant), and a fast low pass runs beside it; when
the two differ by more than the edge threshold ``h_j`` (a step, a pulse edge, a drift that the
mean no longer follows) the mean restarts from the fast value (:func:`edge_lowpass`).

``step`` and ``batch`` run the same compiled recursion (:func:`fdi_monitor.evaluation._kernels.lowpass`
without ``edge``, :func:`edge_lowpass` with it), so a live stream and an offline replay give
bit-identical estimates.  ``reset()`` sets the state to zero — the same warm start as the
evaluation low pass (:class:`~fdi_monitor.evaluation.LowPass`), which matches a warm-started
observer, whose fault estimate starts at zero.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from numba import njit

from . import _kernels as kern
from ._params import per_channel as _per_channel

__all__ = ["FaultEstimateFilter", "edge_lowpass", "estimate_from_config", "ESTIMATE_TYPES"]

_KEYS = ("lowpass_tau", "edge")
_EDGE_KEYS = ("fast_tau", "threshold")


@njit(cache=True)
def edge_lowpass(X, a_slow, a_fast, h, y_slow, y_fast, count):
    """Running mean restarted at detected edges, per column ``j`` and sample ``k``::

        f ← a_f f + (1 − a_f) x                          (fast low pass)
        n ← n + 1;  y ← y + max(1/n, 1 − a_s) (x − y)     (mean since the last edge, then a
                                                          low pass of time constant τ_s)
        if |f − y| > h_j:  y ← f,  n ← 1                 (edge: restart the mean from the
                                                          fast value, worth one sample)

    (``a = exp(−T_s/τ)``); returns ``y``.  ``y_slow``, ``y_fast``, ``count`` (``n``) are the
    state, updated in place.  Between edges the estimate is the mean of the samples since the
    last one (the best constant fit for a step or a pulse), capped at the memory of ``τ_s``."""
    K, p = X.shape
    Y = np.empty((K, p))
    for k in range(K):
        for j in range(p):
            x = X[k, j]
            f = a_fast[j] * y_fast[j] + (1.0 - a_fast[j]) * x
            y_fast[j] = f
            n = count[j] + 1.0
            w = 1.0 / n
            if w < 1.0 - a_slow[j]:
                w = 1.0 - a_slow[j]
            y = y_slow[j] + w * (x - y_slow[j])
            if abs(f - y) > h[j]:
                y = f
                n = 1.0
            count[j] = n
            y_slow[j] = y
            Y[k, j] = y
    return Y



class FaultEstimateFilter:
    """Per-channel signed first-order low pass ``y ← a y + (1 − a) x``, ``a = exp(−T_s/τ_j)``,
    optionally restarted at detected edges (module docstring).

    Parameters
    ----------
    n_channels : int
        Number of fault-signal channels ``p``.
    sample_time : float
        Sample time ``T_s`` (s).
    lowpass_tau : float or sequence of float
        Time constant ``τ_j`` (s), one for all channels or one per channel; ``0`` passes the
        channel through unchanged (``a = 0``).
    edge : mapping, optional
        ``{fast_tau: τ_f (s, ≥ 0), threshold: h (> 0, sensor units)}``, each one value or one
        per channel: the change-detecting filter :func:`edge_lowpass` (``lowpass_tau`` then
        caps its averaging memory).  ``None`` (default): the plain low pass.

    Notes
    -----
    Without ``edge`` this is paper [DFIM]'s evaluation low pass ``LPF_τ(M f̂)``, signed, used as the
    reported fault estimate (monitor-file section ``estimate: {lowpass_tau: ...}``,
    docs/seed000.md §2).  With ``edge`` (``estimate: {lowpass_tau: .., edge: {fast_tau: ..,
    threshold: ..}}``, docs/detection.md) the estimate follows a step or a pulse edge within
    about ``τ_f`` and is smoothed with ``τ_j`` in between; a caller must then run it through
    :meth:`step` / :meth:`batch` (its ``_a`` is None, so code that inlines the plain low pass
    fails loudly instead of reporting different numbers).
    """

    def __init__(self, n_channels: int, sample_time: float, lowpass_tau: Any = 0.0,
                 edge: Mapping[str, Any] | None = None):
        if not isinstance(n_channels, (int, np.integer)) or isinstance(n_channels, bool) or n_channels < 1:
            raise ValueError(f"`n_channels` = {n_channels!r}: expected a positive integer")
        if not (isinstance(sample_time, (int, float)) and not isinstance(sample_time, bool)
                and sample_time > 0 and math.isfinite(sample_time)):
            raise ValueError(f"`sample_time` = {sample_time!r}: expected a positive number of seconds")
        p = int(n_channels)
        tau = _per_channel(lowpass_tau, p, "lowpass_tau")
        self.n_channels = p
        self.sample_time = float(sample_time)
        self.lowpass_tau = tau
        a_slow = self._coef(tau)
        self.edge = None
        if edge is not None:
            if not isinstance(edge, Mapping):
                raise ValueError(f"`edge` = {edge!r}: expected a mapping {{fast_tau: .., threshold: ..}}")
            unknown = sorted(set(edge) - set(_EDGE_KEYS))
            missing = [k for k in _EDGE_KEYS if k not in edge]
            if unknown or missing:
                raise ValueError(f"`edge`: unknown key(s) {unknown}, missing {missing}; expected {list(_EDGE_KEYS)}")
            fast = _per_channel(edge["fast_tau"], p, "edge.fast_tau")
            h = _per_channel(edge["threshold"], p, "edge.threshold", strict=True)
            self.edge = {"fast_tau": fast, "threshold": h}
            self._a = None          # see Notes: the plain low pass does not apply
            self._a_slow, self._a_fast, self._h = a_slow, self._coef(fast), h
            self._yf = np.zeros(p)
            self._count = np.zeros(p)
        else:
            self._a = a_slow
        # allocated once, then overwritten in place (reset, set_state)
        self._y = np.zeros(p)

    def _coef(self, tau: np.ndarray) -> np.ndarray:
        return np.where(tau > 0, np.exp(-self.sample_time / np.maximum(tau, 1e-300)), 0.0)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int, sample_time: float) -> "FaultEstimateFilter":
        """Build from the monitor file's ``estimate`` section (``{lowpass_tau: τ | [τ_1, …],
        edge: {fast_tau, threshold}}``, ``edge`` optional)."""
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`estimate`: expected a mapping like {{lowpass_tau: 0.2}}, got {type(cfg).__name__}")
        unknown = sorted(set(cfg) - set(_KEYS))
        if unknown:
            raise ValueError(f"`estimate`: unknown key(s) {unknown}; expected {list(_KEYS)}")
        if "lowpass_tau" not in cfg:
            raise ValueError("`estimate.lowpass_tau` (s) is required")
        try:
            return cls(n_channels, sample_time, cfg["lowpass_tau"], cfg.get("edge"))
        except ValueError as exc:
            msg = str(exc).replace("`lowpass_tau`", "`estimate.lowpass_tau`", 1).replace("`edge", "`estimate.edge", 1)
            raise ValueError(msg) from None

    def to_config(self) -> dict:
        cfg: dict[str, Any] = {"lowpass_tau": self.lowpass_tau.tolist()}
        if self.edge is not None:
            cfg["edge"] = {k: v.tolist() for k, v in self.edge.items()}
        return cfg

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero state: the warm start of the evaluation low pass (module docstring)."""
        self._y[...] = 0.0
        if self.edge is not None:
            self._yf[...] = 0.0
            self._count[...] = 0.0

    def get_state(self) -> dict:
        state = {"y": self._y.tolist()}
        if self.edge is not None:
            state["y_fast"] = self._yf.tolist()
            state["count"] = self._count.tolist()
        return state

    def set_state(self, state: Mapping[str, Any]) -> None:
        # in place; a wrong size raises instead of silently changing the shape
        self._y[...] = np.array(state["y"], dtype=float).reshape(self._y.shape)
        if self.edge is not None:
            self._yf[...] = np.array(state["y_fast"], dtype=float).reshape(self._yf.shape)
            self._count[...] = np.array(state["count"], dtype=float).reshape(self._count.shape)

    # -- processing ----------------------------------------------------------------------
    def batch(self, X: np.ndarray, residual: np.ndarray | None = None, flags: np.ndarray | None = None) -> np.ndarray:
        """Estimates for a block ``X`` (K, p); the state advances by K samples.  ``residual`` and
        ``flags`` are the estimate protocol's other inputs (the monitor passes them to every
        reported estimate); a low pass of the fault signal does not use them."""
        X = np.ascontiguousarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_channels:
            raise ValueError(f"fault estimate input: shape {X.shape}, expected (K, {self.n_channels})")
        if self.edge is None:
            return kern.lowpass(X, self._a, self._y)
        return edge_lowpass(X, self._a_slow, self._a_fast, self._h, self._y, self._yf, self._count)

    def step(self, x: np.ndarray, residual: np.ndarray | None = None, flags: np.ndarray | None = None) -> np.ndarray:
        """Estimate for one sample ``x`` (p,): the batch kernel on a block of one sample."""
        return self.batch(np.asarray(x, dtype=float).reshape(1, -1))[0]


def estimate_from_config(cfg: Mapping[str, Any], n_channels: int, sample_time: float):
    """The reported-estimate object of a monitor file's ``estimate`` section: ``kind: jump`` →
    :class:`~fdi_monitor.evaluation.jump_estimate.JumpTrackingEstimate` (located jumps of the
    residual, docs/detection.md §3); no ``kind`` (or ``kind: lowpass``) →
    :class:`FaultEstimateFilter`.

    Raises
    ------
    ValueError
        An unknown ``kind`` or a bad parameter of the chosen estimate, naming it.
    """
    from .jump_estimate import KIND as JUMP, JumpTrackingEstimate

    if not isinstance(cfg, Mapping):
        raise ValueError(f"`estimate`: expected a mapping like {{lowpass_tau: 0.2}}, got {type(cfg).__name__}")
    kind = cfg.get("kind", "lowpass")
    if kind == JUMP:
        return JumpTrackingEstimate.from_config(cfg, n_channels, sample_time)
    if kind != "lowpass":
        raise ValueError(f"`estimate.kind` = {kind!r}: expected 'lowpass' (default) or {JUMP!r}")
    return FaultEstimateFilter.from_config({k: v for k, v in cfg.items() if k != "kind"}, n_channels, sample_time)


def _estimate_types() -> tuple:
    from .jump_estimate import JumpTrackingEstimate

    return (FaultEstimateFilter, JumpTrackingEstimate)


ESTIMATE_TYPES = _estimate_types()

