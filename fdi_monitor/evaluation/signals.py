"""Evaluation signals: turn a (signed) fault signal into a non-negative test statistic.

Each class keeps its own streaming state and offers

* ``batch(X) -> S`` for a block ``(K, p)`` (advances the state), and
* ``step(x) -> s`` for one sample ``(p,)``,

which run the same compiled kernel (:mod:`fdi_monitor.evaluation._kernels`), so a step loop
and one batch call give bit-identical results.  ``reset()`` returns to the initial state;
``get_state``/``set_state`` expose it as plain lists.

Signals (paper [DFIM], docs/seed000.md; Narendra & Balakrishnan 1994 for the index; Page 1954 for CUSUM):

``abs``         ``|r|``
``moving_rms``  ``sqrt(mean of r² over the last n samples)``
``lowpass``     ``|LPF_τ(r)|`` (paper [DFIM]: τ = 1 s on ``M f̂``)
``narendra``    ``α|r| + β re``, ``re ← γ re + |r|``
``cusum``       two-sided CUSUM on ``(r − bias)/scale`` with drift ν

Any of them may be preceded by a signed first-order pre-filter (``prefilter_tau``).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from . import _kernels as kern

__all__ = ["EvaluationSignal", "Absolute", "MovingRMS", "LowPass", "Narendra", "Cusum",
           "SIGNAL_KINDS", "signal_from_config"]


def _per_channel(value: Any, p: int, name: str, *, positive: bool = False,
                 nonneg: bool = False) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(p, float(arr[0]))
    if arr.size != p:
        raise ValueError(f"`{name}`: {arr.size} values, expected 1 or {p} (one per channel)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"`{name}` = {arr.tolist()}: must be finite")
    if positive and np.any(arr <= 0):
        raise ValueError(f"`{name}` = {arr.tolist()}: must be > 0")
    if nonneg and np.any(arr < 0):
        raise ValueError(f"`{name}` = {arr.tolist()}: must be ≥ 0")
    return arr


def _check_ts(sample_time: float) -> float:
    if not (isinstance(sample_time, (int, float)) and sample_time > 0 and math.isfinite(sample_time)):
        raise ValueError(f"`sample_time` = {sample_time!r}: expected a positive number of seconds")
    return float(sample_time)


def _check_p(n_channels: int) -> int:
    if not isinstance(n_channels, (int, np.integer)) or n_channels < 1:
        raise ValueError(f"`n_channels` = {n_channels!r}: expected a positive integer")
    return int(n_channels)


_NO_F = np.zeros(0)
_NO_BUF = np.zeros((0, 0))
_NO_POS = np.zeros(2, dtype=np.int64)


def _as_block(X: np.ndarray, p: int) -> np.ndarray:
    X = np.ascontiguousarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != p:
        raise ValueError(f"evaluation input: shape {X.shape}, expected (K, {p})")
    return X


class EvaluationSignal:
    """Base class.  Subclasses implement ``_init_state`` and ``_run(X)``."""

    kind = "base"
    def __init__(self, n_channels: int, sample_time: float, prefilter_tau: float = 0.0):
        self.n_channels = _check_p(n_channels)
        self.sample_time = _check_ts(sample_time)
        self.prefilter_tau = _per_channel(prefilter_tau, self.n_channels, "prefilter_tau", nonneg=True)
        self._pre_a = np.where(self.prefilter_tau > 0,
                               np.exp(-self.sample_time / np.maximum(self.prefilter_tau, 1e-300)), 0.0)
        self._use_pre = bool(np.any(self.prefilter_tau > 0))
        self.reset()

    # -- state ---------------------------------------------------------------------------
    def reset(self) -> None:
        # State arrays are allocated once and then overwritten in place (reset, set_state):
        # the evaluator's fused kernel holds references to them (ResidualEvaluator._fused).
        if not hasattr(self, "_pre"):
            self._pre = np.zeros(self.n_channels)
            self._init_state()
            return
        self._pre[...] = 0.0
        for name in self._state_names():
            getattr(self, "_" + name)[...] = 0

    def _init_state(self) -> None:  # pragma: no cover - overridden
        pass

    def _state_names(self) -> tuple[str, ...]:
        return ()

    def get_state(self) -> dict:
        out = {"pre": self._pre.tolist()}
        for name in self._state_names():
            out[name] = getattr(self, "_" + name).tolist()
        return out

    def set_state(self, state: Mapping[str, Any]) -> None:
        # in place (see reset); a wrong size raises instead of silently changing the shape
        self._pre[...] = np.array(state["pre"], dtype=float).reshape(self._pre.shape)
        for name in self._state_names():
            cur = getattr(self, "_" + name)
            cur[...] = np.array(state[name], dtype=cur.dtype).reshape(cur.shape)

    def _fused_args(self) -> tuple:
        """Arguments of :func:`_kernels.evaluate` for this signal (live state references)."""
        a = self._fused_params()
        return (self._use_pre, self._pre_a, self._pre, self._FUSED_CODE) + a

    def _fused_params(self) -> tuple:  # pragma: no cover - overridden
        raise NotImplementedError

    # -- processing ----------------------------------------------------------------------
    def batch(self, X: np.ndarray) -> np.ndarray:
        """Statistic for a block ``X`` (K, p); the state advances by K samples."""
        X = _as_block(X, self.n_channels)
        if self._use_pre:
            X = kern.lowpass(X, self._pre_a, self._pre)
        return self._run(X)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Statistic for one sample ``x`` (p,)."""
        return self.batch(np.asarray(x, dtype=float).reshape(1, -1))[0]

    def _run(self, X: np.ndarray) -> np.ndarray:  # pragma: no cover - overridden
        raise NotImplementedError

    def to_config(self) -> dict:
        cfg = {"signal": self.kind}
        if self._use_pre:
            cfg["prefilter_tau"] = self.prefilter_tau.tolist()
        return cfg


class Absolute(EvaluationSignal):
    """``s = |r|`` (the paper's direct residual test)."""

    kind = "abs"
    _FUSED_CODE = kern.SIG_ABS

    def _run(self, X):
        return kern.absolute(X)

    def _fused_params(self):
        return (_NO_F, _NO_F, _NO_F, _NO_F, _NO_F, _NO_BUF, _NO_POS)


class MovingRMS(EvaluationSignal):
    """RMS of ``r`` over a sliding window of ``window`` samples."""

    kind = "moving_rms"
    _FUSED_CODE = kern.SIG_RMS

    def __init__(self, n_channels, sample_time, window: int, prefilter_tau=0.0):
        if not isinstance(window, (int, np.integer)) or window < 1:
            raise ValueError(f"`window` = {window!r}: expected a positive integer number of samples")
        self.window = int(window)
        super().__init__(n_channels, sample_time, prefilter_tau)

    def _init_state(self):
        self._buf = np.zeros((self.window, self.n_channels))
        self._sumsq = np.zeros(self.n_channels)
        self._pos = np.zeros(2, dtype=np.int64)

    def _state_names(self):
        return ("buf", "sumsq", "pos")

    def _run(self, X):
        return kern.moving_rms(X, self._buf, self._sumsq, self._pos)

    def _fused_params(self):
        return (_NO_F, _NO_F, _NO_F, self._sumsq, _NO_F, self._buf, self._pos)

    def to_config(self):
        return {**super().to_config(), "window": self.window}


class LowPass(EvaluationSignal):
    """``s = |y|`` with ``y ← a y + (1 − a) r``, ``a = exp(−T_s/τ)`` (paper [DFIM], τ_e)."""

    kind = "lowpass"
    _FUSED_CODE = kern.SIG_LOWPASS

    def __init__(self, n_channels, sample_time, tau, prefilter_tau=0.0):
        super_p = _check_p(n_channels)
        self.tau = _per_channel(tau, super_p, "tau", nonneg=True)
        ts = _check_ts(sample_time)
        self._a = np.where(self.tau > 0, np.exp(-ts / np.maximum(self.tau, 1e-300)), 0.0)
        super().__init__(n_channels, sample_time, prefilter_tau)

    def _init_state(self):
        self._y = np.zeros(self.n_channels)

    def _state_names(self):
        return ("y",)

    def _run(self, X):
        return kern.absolute(kern.lowpass(X, self._a, self._y))

    def _fused_params(self):
        return (self._a, _NO_F, _NO_F, self._y, _NO_F, _NO_BUF, _NO_POS)

    def to_config(self):
        return {**super().to_config(), "tau": self.tau.tolist()}


class Narendra(EvaluationSignal):
    """``θ = α|r| + β re``, ``re ← γ re + |r|`` (Narendra & Balakrishnan 1994's performance
    index, used as an evaluation signal); ``0 ≤ γ < 1``."""

    kind = "narendra"
    _FUSED_CODE = kern.SIG_NARENDRA

    def __init__(self, n_channels, sample_time, alpha=1.0, beta=1.0, gamma=0.99, prefilter_tau=0.0):
        p = _check_p(n_channels)
        self.alpha = _per_channel(alpha, p, "alpha", nonneg=True)
        self.beta = _per_channel(beta, p, "beta", nonneg=True)
        self.gamma = _per_channel(gamma, p, "gamma", nonneg=True)
        if np.any(self.gamma >= 1):
            raise ValueError(f"`gamma` = {self.gamma.tolist()}: must be in [0, 1) (forgetting factor)")
        super().__init__(n_channels, sample_time, prefilter_tau)

    def _init_state(self):
        self._re = np.zeros(self.n_channels)

    def _state_names(self):
        return ("re",)

    def _run(self, X):
        return kern.narendra(X, self.alpha, self.beta, self.gamma, self._re)

    def _fused_params(self):
        return (self.alpha, self.beta, self.gamma, self._re, _NO_F, _NO_BUF, _NO_POS)

    def to_config(self):
        return {**super().to_config(), "alpha": self.alpha.tolist(), "beta": self.beta.tolist(),
                "gamma": self.gamma.tolist()}


class Cusum(EvaluationSignal):
    """Two-sided CUSUM on ``z = (r − bias)/scale`` with drift ``ν`` (in units of ``scale``).

    ``bias`` and ``scale`` are normally the fault-free mean and standard deviation of the
    (pre-filtered) signal, set by :func:`fdi_monitor.evaluation.calibrate_cusum`.
    """

    kind = "cusum"
    _FUSED_CODE = kern.SIG_CUSUM

    def __init__(self, n_channels, sample_time, drift=0.5, bias=0.0, scale=1.0, prefilter_tau=0.0):
        p = _check_p(n_channels)
        self.drift = _per_channel(drift, p, "drift", nonneg=True)
        self.bias = _per_channel(bias, p, "bias")
        self.scale = _per_channel(scale, p, "scale", positive=True)
        super().__init__(n_channels, sample_time, prefilter_tau)

    def _init_state(self):
        self._gp = np.zeros(self.n_channels)
        self._gm = np.zeros(self.n_channels)

    def _state_names(self):
        return ("gp", "gm")

    def _run(self, X):
        return kern.cusum(X, self.bias, self.scale, self.drift, self._gp, self._gm)

    def _fused_params(self):
        return (self.bias, self.scale, self.drift, self._gp, self._gm, _NO_BUF, _NO_POS)

    def to_config(self):
        return {**super().to_config(), "drift": self.drift.tolist(), "bias": self.bias.tolist(),
                "scale": self.scale.tolist()}


SIGNAL_KINDS = {c.kind: c for c in (Absolute, MovingRMS, LowPass, Narendra, Cusum)}

_PARAMS = {"abs": (), "moving_rms": ("window",), "lowpass": ("tau",),
           "narendra": ("alpha", "beta", "gamma"), "cusum": ("drift", "bias", "scale")}


def signal_from_config(cfg: Mapping[str, Any], n_channels: int, sample_time: float) -> EvaluationSignal:
    """Build a signal from the ``evaluation`` section of a monitor file (keys ``signal`` and
    the kind's parameters; ``window`` may also be given in seconds as ``window_s``)."""
    kind = cfg.get("signal", "lowpass")
    if kind not in SIGNAL_KINDS:
        raise ValueError(f"`evaluation.signal` = {kind!r}: expected one of {sorted(SIGNAL_KINDS)}")
    kwargs = {k: cfg[k] for k in _PARAMS[kind] if k in cfg}
    if kind == "moving_rms" and "window" not in kwargs:
        if "window_s" not in cfg:
            raise ValueError("`evaluation.window` (samples) or `evaluation.window_s` is required for moving_rms")
        kwargs["window"] = max(1, int(round(float(cfg["window_s"]) / sample_time)))
    if kind == "lowpass" and "tau" not in kwargs:
        raise ValueError("`evaluation.tau` (s) is required for signal 'lowpass'")
    if kind == "cusum" and isinstance(cfg.get("cusum"), Mapping):
        kwargs.update({k: v for k, v in cfg["cusum"].items() if k in _PARAMS["cusum"]})
    return SIGNAL_KINDS[kind](n_channels, sample_time, prefilter_tau=cfg.get("prefilter_tau", 0.0), **kwargs)
