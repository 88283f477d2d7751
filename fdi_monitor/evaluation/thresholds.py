"""Thresholds and their calibration from fault-free data.

Thresholds (streaming ``step(u) -> τ (p,)`` and ``batch(U) -> τ (K, p)``, same kernel):

* :class:`FixedThreshold`: constant per channel.
* :class:`ActivityThreshold`: ``τ_j(k) = base_j + gain_j · a_j(k)``, where ``a_j(k)`` is an
  envelope of recent input activity (:func:`_kernels.activity`): the smoothed input's
  rate of change, peak-held with exponential decay ``τ_d,j`` (per channel).  Reference steps and load
  changes drive model-mismatch transients into the residuals (docs/seed000.md: raw residuals
  spike at every reference step); this threshold rises with them and falls back to the
  noise floor in steady state (a threshold that rises with recent input activity, docs/seed000.md).

Either of them can be scaled, per channel, by the fault signal's measured noise level
(:class:`NoiseAdaptation`): ``τ_j(k) ← τ_j(k) · max(1, ρ_j(k)/margin)``, ``ρ_j`` the robust
noise level of the fault signal relative to its calibrated level.

Calibration (all from fault-free statistics, per channel):

* :func:`calibrate_kmax`: ``factor × max`` (paper [DFIM]: 1.5 × the fault-free maximum);
* :func:`calibrate_quantile`: the empirical ``1 − rate`` quantile (target per-sample
  false-alarm probability), optionally times a safety factor;
* :func:`calibrate_activity`: the smallest affine envelope ``base + gain·a`` lying above the
  fault-free statistic (a two-variable linear programme per channel), times a factor.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from . import _kernels as kern
from .signals import _check_p, _check_ts, _per_channel

_NO_F = np.zeros(0)
_NO_I = np.zeros(0, dtype=np.int64)

__all__ = ["FixedThreshold", "ActivityThreshold", "NoiseAdaptation", "calibrate_kmax", "calibrate_quantile",
           "calibrate_activity", "calibrate_noise_level", "threshold_from_config", "noise_adaptation_from_config"]


class FixedThreshold:
    """Constant thresholds ``values`` (p,), all > 0."""

    kind = "fixed"
    def __init__(self, values: Sequence[float]):
        self.values = np.array(values, dtype=float).reshape(-1)
        if self.values.size == 0 or not np.all(np.isfinite(self.values)) or np.any(self.values <= 0):
            raise ValueError(f"`thresholds` = {self.values.tolist()}: expected positive finite values, one per channel")
        self.n_channels = self.values.size

    def reset(self) -> None:
        pass

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: Mapping[str, Any]) -> None:
        pass

    def batch(self, U: np.ndarray) -> np.ndarray:
        K = np.asarray(U).shape[0]
        return np.broadcast_to(self.values, (K, self.n_channels)).copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        return self.values.copy()

    def _fused_args(self) -> tuple:
        """Arguments of :func:`_kernels.evaluate` (``base`` = the values; the rest unused)."""
        return (kern.THR_FIXED, self.values, _NO_F, _NO_I, 0.0, _NO_F, 1.0, _NO_F, _NO_F, _NO_F,
                np.zeros(1, dtype=np.int64))

    def to_config(self) -> dict:
        return {"thresholds": self.values.tolist()}


class ActivityThreshold:
    """``τ(k) = base + gain · a(k)``; ``a`` from inputs ``inputs`` (indices into ``u``).

    Parameters
    ----------
    base, gain : sequence of float (p,)
        Floor (> 0) and activity gain (≥ 0) per channel.
    sample_time : float
        Sampling period of ``u`` (s).
    inputs : sequence of int
        Which input components define activity (default: all of ``u``'s first component).
    smooth_tau : float
        Time constant (s) of the first-order smoother applied to ``u`` before differencing
        (suppresses sensor-noise-driven input jitter); 0 disables it.
    decay_tau : float or sequence of float (p,)
        Decay time constant(s) (s) of the peak-held envelope, one per channel or common;
        match it to how long each channel's residual transients last.
    """

    kind = "activity"
    def __init__(self, base, gain, sample_time, inputs=(0,), smooth_tau=0.01, decay_tau=1.0):
        self.base = np.array(base, dtype=float).reshape(-1)
        p = _check_p(self.base.size)
        if not np.all(np.isfinite(self.base)) or np.any(self.base <= 0):
            raise ValueError(f"`adaptive.base` = {self.base.tolist()}: expected positive finite values")
        self.gain = _per_channel(gain, p, "adaptive.gain", nonneg=True)
        self.sample_time = _check_ts(sample_time)
        self.inputs = np.array(inputs, dtype=np.int64).reshape(-1)
        if self.inputs.size == 0 or np.any(self.inputs < 0):
            raise ValueError(f"`adaptive.inputs` = {self.inputs.tolist()}: expected non-negative input indices")
        if not (isinstance(smooth_tau, (int, float)) and smooth_tau >= 0 and math.isfinite(smooth_tau)):
            raise ValueError(f"`adaptive.smooth_tau` = {smooth_tau!r}: expected a non-negative number of seconds")
        self.decay_tau = _per_channel(decay_tau, p, "adaptive.decay_tau", positive=True)
        self.smooth_tau = float(smooth_tau)
        self._a_s = math.exp(-self.sample_time / self.smooth_tau) if self.smooth_tau > 0 else 0.0
        self._lam = np.exp(-self.sample_time / self.decay_tau)
        self.n_channels = p
        self.reset()

    def reset(self) -> None:
        # allocated once, then overwritten in place: the evaluator's fused kernel holds
        # references to these arrays (ResidualEvaluator._fused)
        if not hasattr(self, "_us"):
            m = self.inputs.size
            self._us = np.zeros(m)
            self._up = np.zeros(m)
            self._act = np.zeros(self.n_channels)
            self._started = np.zeros(1, dtype=np.int64)
            return
        for a in (self._us, self._up, self._act, self._started):
            a[...] = 0

    def get_state(self) -> dict:
        return {"us": self._us.tolist(), "up": self._up.tolist(), "act": self._act.tolist(),
                "started": self._started.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        for name in ("us", "up", "act", "started"):   # in place (see reset)
            cur = getattr(self, "_" + name)
            cur[...] = np.array(state[name], dtype=cur.dtype).reshape(cur.shape)

    def _fused_args(self) -> tuple:
        """Arguments of :func:`_kernels.evaluate` (live state references)."""
        return (kern.THR_ACTIVITY, self.base, self.gain, self.inputs, self._a_s, self._lam,
                1.0 / self.sample_time, self._us, self._up, self._act, self._started)

    def activity(self, U: np.ndarray) -> np.ndarray:
        """Envelopes ``a_j(k)`` (K, p) for a block of inputs (K, m); advances the state."""
        U = np.ascontiguousarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] <= int(self.inputs.max()):
            raise ValueError(f"activity input `u`: shape {U.shape}, needs column {int(self.inputs.max())}")
        return kern.activity(U, self.inputs, self._a_s, self._lam, 1.0 / self.sample_time,
                             self._us, self._up, self._act, self._started)

    def batch(self, U: np.ndarray) -> np.ndarray:
        return self.base[None, :] + self.gain[None, :] * self.activity(U)

    def step(self, u: np.ndarray) -> np.ndarray:
        return self.batch(np.asarray(u, dtype=float).reshape(1, -1))[0]

    def to_config(self) -> dict:
        return {"thresholds": self.base.tolist(),
                "adaptive": {"gain": self.gain.tolist(), "inputs": self.inputs.tolist(),
                             "smooth_tau": self.smooth_tau,
                             "decay_tau": (float(self.decay_tau[0]) if np.all(self.decay_tau == self.decay_tau[0])
                                           else self.decay_tau.tolist())}}


class NoiseAdaptation:
    """Threshold scale from the fault signal's high-frequency noise level, per channel.

    A threshold calibrated at the nominal sensor noise is too low when the noise grows; this
    stage measures the noise online and raises the threshold with it.

    Parameters
    ----------
    level : sequence of float (p,)
        Calibrated noise level ``c_j`` per channel: the fault-free median of ``|Δx_j|`` per
        sample (:func:`calibrate_noise_level`); 0 leaves channel ``j`` unadapted.
    sample_time : float
        Sampling period (s).
    window_s : float
        Tracking time (s): the tracker moves by ``η c_j`` per sample with
        ``η = T_s / window_s``, i.e. by one calibrated level in ``window_s``.
    margin : float
        Ratio ``ρ`` (≥ 1) up to which the threshold stays as calibrated; above it the
        threshold is scaled by ``ρ / margin`` and the level is at least WARN.

    Raises
    ------
    ValueError
        A negative or non-finite level, no adapted channel, a non-positive ``window_s``
        or ``window_s`` shorter than a sample, a ``margin`` below 1.

    Notes
    -----
    Per sample (:func:`_kernels.noise_level`; the fused evaluator runs the same operations)::

        d(k) = |x(k) − x(k−1)|
        m(k) = m(k−1) + η c  if d(k) > m(k−1);  max(0, m(k−1) − η c)  if d(k) < m(k−1)
        ρ(k) = m(k) / c,     τ(k) ← τ(k) · max(1, ρ(k) / margin)

    ``m`` is a sign-driven (stochastic-approximation) estimate of the median of ``|Δx|``:
    O(1) per sample, insensitive to the rare large differences of a fault edge or a
    transient, and proportional to the scale of the signal's increments (white noise of
    standard deviation σ: median ``|Δx|`` = 0.6745·√2·σ), so ``ρ`` measures the noise relative
    to the calibration's.  ``m`` starts at ``c``.
    """

    def __init__(self, level, sample_time, window_s, margin):
        self.level = np.array(level, dtype=float).reshape(-1)
        p = _check_p(self.level.size)
        if not np.all(np.isfinite(self.level)) or np.any(self.level < 0) or not np.any(self.level > 0):
            raise ValueError(f"`noise_adaptive.level` = {self.level.tolist()}: expected non-negative finite "
                             "values, one per channel, at least one positive")
        self.sample_time = _check_ts(sample_time)
        if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s >= self.sample_time):
            raise ValueError(f"`noise_adaptive.window_s` = {window_s!r}: expected a number of seconds "
                             f"≥ the sample time {self.sample_time:g}")
        if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 1):
            raise ValueError(f"`noise_adaptive.margin` = {margin!r}: expected a ratio ≥ 1")
        self.window_s, self.margin = float(window_s), float(margin)
        self.eta = self.sample_time / self.window_s
        self.n_channels = p
        self.reset()

    def reset(self) -> None:
        # in place after the first call: the fused evaluator holds views of these arrays
        if not hasattr(self, "_m"):
            self._m = self.level.copy()
            self._prev = np.zeros(self.n_channels)
            self._started = np.zeros(1, dtype=np.int64)
            return
        self._m[...] = self.level
        self._prev[...] = 0.0
        self._started[...] = 0

    def get_state(self) -> dict:
        return {"m": self._m.tolist(), "prev": self._prev.tolist(), "started": self._started.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        for name in ("m", "prev", "started"):
            cur = getattr(self, "_" + name)
            cur[...] = np.array(state[name], dtype=cur.dtype).reshape(cur.shape)

    def batch(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(G, Z)``: threshold scale and noise ratio (K, p) for fault signals ``X`` (K, p)
        (ratio NaN on channels without adaptation); advances the state."""
        X = np.ascontiguousarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_channels:
            raise ValueError(f"`X`: shape {X.shape}, expected (K, {self.n_channels})")
        return kern.noise_level(X, self.level, self.eta, self.margin, self._m, self._prev, self._started)

    @property
    def ratio(self) -> np.ndarray:
        """The current ``ρ`` (p,), NaN on channels without adaptation."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.level > 0, self._m / np.where(self.level > 0, self.level, 1.0), np.nan)

    def _fused_args(self) -> tuple:
        """Arguments of :func:`_kernels.evaluate` (live state references)."""
        return self.level, self._m, self._prev, self._started, self.eta, self.margin

    def to_config(self) -> dict:
        return {"noise_adaptive": {"level": self.level.tolist(), "window_s": self.window_s, "margin": self.margin}}


def calibrate_noise_level(signals, skip: int = 0) -> np.ndarray:
    """The fault-free median of ``|Δx_j|`` per channel over records ``signals`` (each (K, p);
    the first ``skip`` samples of each are left out): :class:`NoiseAdaptation`'s ``level``."""
    parts = [np.abs(np.diff(np.asarray(x, dtype=float)[int(skip):], axis=0)) for x in signals]
    if not parts or any(d.ndim != 2 or d.shape[0] == 0 for d in parts):
        raise ValueError("`signals`: expected fault-free records of shape (K, p) longer than `skip` + 1")
    return np.median(np.concatenate(parts, axis=0), axis=0)


def noise_adaptation_from_config(cfg: Mapping[str, Any], n_channels: int, sample_time: float):
    """``noise_adaptive: {level, window_s, margin}`` of the evaluation section, or None."""
    na = cfg.get("noise_adaptive")
    if na is None:
        return None
    if not isinstance(na, Mapping) or set(na) != {"level", "window_s", "margin"}:
        raise ValueError("`evaluation.noise_adaptive`: expected a mapping with exactly `level` (one per "
                         "channel, 0 = off), `window_s` and `margin`")
    level = np.array(na["level"], dtype=float).reshape(-1)
    if level.size != n_channels:
        raise ValueError(f"`evaluation.noise_adaptive.level`: {level.size} values for {n_channels} channels")
    return NoiseAdaptation(level, sample_time, na["window_s"], na["margin"])


# -- calibration ----------------------------------------------------------------------------
def _stack(stats: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
    if isinstance(stats, np.ndarray):
        S = stats
    else:
        if len(stats) == 0:
            raise ValueError("`stats`: at least one fault-free record is required")
        S = np.concatenate([np.asarray(s, dtype=float) for s in stats], axis=0)
    S = np.asarray(S, dtype=float)
    if S.ndim != 2 or S.shape[0] == 0:
        raise ValueError(f"`stats`: shape {S.shape}, expected (K, p) with K > 0")
    return S


def _factor(factor, p: int) -> np.ndarray:
    f = np.asarray(factor, dtype=float).reshape(-1)
    if f.size not in (1, p) or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"`factor` = {factor!r}: expected a positive number or one per channel ({p})")
    return np.broadcast_to(f, (p,)).copy()


def calibrate_kmax(stats, factor=1.5) -> np.ndarray:
    """``factor × max_k s_j(k)`` per channel over all fault-free records (paper [DFIM]);
    ``factor`` is a number or one per channel."""
    S = _stack(stats)
    factor = _factor(factor, S.shape[1])
    return factor * np.maximum(S.max(axis=0), np.finfo(float).tiny)


def calibrate_quantile(stats, rate: float, factor: float = 1.0) -> np.ndarray:
    """Per-channel empirical ``1 − rate`` quantile of the fault-free statistic (times
    ``factor``): a per-sample false-alarm probability of ``rate`` on data like the
    calibration data (``np.quantile`` with the 'higher' rule so that at most a fraction
    ``rate`` of calibration samples exceeds the threshold)."""
    if not (0 < rate < 1):
        raise ValueError(f"`rate` = {rate!r}: expected a false-alarm probability in (0, 1)")
    if not factor > 0:
        raise ValueError(f"`factor` = {factor!r}: must be > 0")
    S = _stack(stats)
    q = np.quantile(S, 1.0 - rate, axis=0, method="higher")
    return factor * np.maximum(q, np.finfo(float).tiny)


def _bin_argmax(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Index of the first largest value in each non-empty bin ``[edges[b], edges[b+1])`` (the
    bins cover ``values``): ``np.argmax`` per bin, in one pass over the values."""
    starts = edges[:-1][edges[1:] > edges[:-1]]
    if np.isnan(values).any():    # np.argmax's rule for NaN, bin by bin
        ends = list(starts[1:]) + [values.size]
        return np.array([lo + int(np.argmax(values[lo:hi])) for lo, hi in zip(starts, ends)])
    top = np.maximum.reduceat(values, starts)
    at_top = np.flatnonzero(values == np.repeat(top, np.diff(np.append(starts, values.size))))
    return at_top[np.searchsorted(at_top, starts)]


def calibrate_activity(stats, activity, factor=1.5, floor_quantile: float | None = None,
                       max_points: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """Fit ``base + gain·a`` above the fault-free statistic, then scale by ``factor``.

    For each channel solve the linear programme ``min base + gain·mean(a)`` subject to
    ``base + gain·a(k) ≥ s(k)`` for every (sub-sampled, top-envelope) sample and
    ``base, gain ≥ 0``: the tightest affine envelope in the mean.  ``floor_quantile``
    (optional) lower-bounds ``base`` by that quantile of ``s`` so that a record without
    any activity still gets a noise-level floor.

    Parameters
    ----------
    stats : (K, p) array or list of them
        Fault-free statistics.
    activity : (K,) or (K, p) array, or a list of them (same lengths)
        Activity envelopes from :meth:`ActivityThreshold.activity` on the same records
        (one column shared by all channels, or one per channel).

    Returns
    -------
    base, gain : ndarray (p,)
    """
    from scipy.optimize import linprog

    S = _stack(stats)
    parts = [activity] if isinstance(activity, np.ndarray) else list(activity)
    A = np.concatenate([np.asarray(a, dtype=float).reshape(len(a), -1) for a in parts], axis=0)
    if A.shape[0] != S.shape[0]:
        raise ValueError(f"`activity`: {A.shape[0]} samples for {S.shape[0]} statistic samples")
    if A.shape[1] not in (1, S.shape[1]):
        raise ValueError(f"`activity`: {A.shape[1]} columns, expected 1 or {S.shape[1]}")
    p = S.shape[1]
    factor = _factor(factor, p)
    base = np.zeros(p)
    gain = np.zeros(p)
    for j in range(p):
        s = S[:, j]
        A_j = A[:, j if A.shape[1] > 1 else 0]
        a_mean = float(A_j.mean())
        # Only points on the upper envelope can bind: keep, per activity bin, the largest s.
        # already in activity order (the workflow sorts once for all folds): no second sort
        order = np.arange(A_j.size) if np.all(A_j[1:] >= A_j[:-1]) else np.argsort(A_j)
        a_sorted, s_sorted = A_j[order], s[order]
        nb = min(max_points, a_sorted.size)
        edges = np.linspace(0, a_sorted.size, nb + 1).astype(int)
        idx = _bin_argmax(s_sorted, edges)
        a_c, s_c = a_sorted[idx], s_sorted[idx]
        lo_b = float(np.quantile(s, floor_quantile)) if floor_quantile is not None else 0.0
        res = linprog(c=[1.0, a_mean], A_ub=-np.column_stack([np.ones_like(a_c), a_c]), b_ub=-s_c,
                      bounds=[(lo_b, None), (0, None)], method="highs")
        if not res.success:  # pragma: no cover - the LP is always feasible (base = max s)
            raise RuntimeError(f"calibrate_activity: channel {j}: {res.message}")
        base[j], gain[j] = res.x
        base[j] = max(base[j], np.finfo(float).tiny)
    return factor * base, factor * gain


def threshold_from_config(cfg: Mapping[str, Any], n_channels: int, sample_time: float):
    """``thresholds: [..]`` plus optional ``adaptive: {gain, inputs, smooth_tau, decay_tau}``."""
    if "thresholds" not in cfg:
        raise ValueError("`evaluation.thresholds` is missing (one positive value per channel; "
                         "calibrate them with dfim_fdi.monitor_design or the calibrate_* functions)")
    values = np.array(cfg["thresholds"], dtype=float).reshape(-1)
    if values.size != n_channels:
        raise ValueError(f"`evaluation.thresholds`: {values.size} values for {n_channels} channels")
    ad = cfg.get("adaptive")
    if not ad:
        return FixedThreshold(values)
    if not isinstance(ad, Mapping) or "gain" not in ad:
        raise ValueError("`evaluation.adaptive`: expected a mapping with `gain` (and optional "
                         "`inputs`, `smooth_tau`, `decay_tau`)")
    return ActivityThreshold(values, ad["gain"], sample_time, inputs=ad.get("inputs", (0,)),
                             smooth_tau=float(ad.get("smooth_tau", 0.01)),
                             decay_tau=ad.get("decay_tau", 1.0))
