"""The reported fault estimate: a signed low pass of the observer's fault signal (paper [DFIM], docs/seed000.md).

The observer's fault signal (DFIM: ``M f̂`` in sensor units) is what the evaluation tests, and
it is the raw estimate of the sensor fault.  On the nonlinear plant its model-mismatch
transients (raw residuals spike at every reference step, docs/seed000.md) make it a poor *estimate*
even where detection works, while a short signed low pass ``LPF_τ(M f̂)`` tracks slow faults
with a small lag and much less noise.  :class:`FaultEstimateFilter` is that filter, kept apart
from the detection source so a monitor can report a smoothed estimate without changing what it
tests.

``step`` and ``batch`` run the same compiled recursion
(:func:`fdi_monitor.evaluation._kernels.lowpass`), so a live stream and an offline replay give
bit-identical estimates.  ``reset()`` sets the state to zero — the same warm start as the
evaluation low pass (:class:`~fdi_monitor.evaluation.LowPass`), which matches a warm-started
observer, whose fault estimate starts at zero.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from . import _kernels as kern

__all__ = ["FaultEstimateFilter"]

_KEYS = ("lowpass_tau",)


class FaultEstimateFilter:
    """Per-channel signed first-order low pass ``y ← a y + (1 − a) x``, ``a = exp(−T_s/τ_j)``.

    Parameters
    ----------
    n_channels : int
        Number of fault-signal channels ``p``.
    sample_time : float
        Sample time ``T_s`` (s).
    lowpass_tau : float or sequence of float
        Time constant ``τ_j`` (s), one for all channels or one per channel; ``0`` passes the
        channel through unchanged (``a = 0``).

    Notes
    -----
    Paper [DFIM] evaluates ``LPF_τe(M f̂)``; this is the same filter, signed, used as the reported
    fault estimate (monitor-file section ``estimate: {lowpass_tau: ...}``, docs/seed000.md §2).
    """

    def __init__(self, n_channels: int, sample_time: float, lowpass_tau: Any = 0.0):
        if not isinstance(n_channels, (int, np.integer)) or isinstance(n_channels, bool) or n_channels < 1:
            raise ValueError(f"`n_channels` = {n_channels!r}: expected a positive integer")
        if not (isinstance(sample_time, (int, float)) and not isinstance(sample_time, bool)
                and sample_time > 0 and math.isfinite(sample_time)):
            raise ValueError(f"`sample_time` = {sample_time!r}: expected a positive number of seconds")
        p = int(n_channels)
        try:
            tau = np.array(lowpass_tau, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"`lowpass_tau` = {lowpass_tau!r}: expected a number of seconds or one "
                             f"per channel") from None
        if tau.size == 1:
            tau = np.full(p, float(tau[0]))
        if tau.size != p:
            raise ValueError(f"`lowpass_tau`: {tau.size} values, expected 1 or {p} (one per channel)")
        if not np.all(np.isfinite(tau)) or np.any(tau < 0):
            raise ValueError(f"`lowpass_tau` = {tau.tolist()}: must be finite and ≥ 0 (seconds)")
        self.n_channels = p
        self.sample_time = float(sample_time)
        self.lowpass_tau = tau
        self._a = np.where(tau > 0, np.exp(-self.sample_time / np.maximum(tau, 1e-300)), 0.0)
        # allocated once, then overwritten in place (reset, set_state)
        self._y = np.zeros(p)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int, sample_time: float) -> "FaultEstimateFilter":
        """Build from the monitor file's ``estimate`` section (``{lowpass_tau: τ | [τ_1, …]}``)."""
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`estimate`: expected a mapping like {{lowpass_tau: 0.2}}, got {type(cfg).__name__}")
        unknown = sorted(set(cfg) - set(_KEYS))
        if unknown:
            raise ValueError(f"`estimate`: unknown key(s) {unknown}; expected {list(_KEYS)}")
        if "lowpass_tau" not in cfg:
            raise ValueError("`estimate.lowpass_tau` (s) is required")
        try:
            return cls(n_channels, sample_time, cfg["lowpass_tau"])
        except ValueError as exc:
            raise ValueError(str(exc).replace("`lowpass_tau`", "`estimate.lowpass_tau`", 1)) from None

    def to_config(self) -> dict:
        return {"lowpass_tau": self.lowpass_tau.tolist()}

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero state: the warm start of the evaluation low pass (module docstring)."""
        self._y[...] = 0.0

    def get_state(self) -> dict:
        return {"y": self._y.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        # in place; a wrong size raises instead of silently changing the shape
        self._y[...] = np.array(state["y"], dtype=float).reshape(self._y.shape)

    # -- processing ----------------------------------------------------------------------
    def batch(self, X: np.ndarray) -> np.ndarray:
        """Estimates for a block ``X`` (K, p); the state advances by K samples."""
        X = np.ascontiguousarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_channels:
            raise ValueError(f"fault estimate input: shape {X.shape}, expected (K, {self.n_channels})")
        return kern.lowpass(X, self._a, self._y)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Estimate for one sample ``x`` (p,): the batch kernel on a block of one sample."""
        return self.batch(np.asarray(x, dtype=float).reshape(1, -1))[0]
