"""Decision logic: threshold test with hysteresis, k-of-n persistence and latching.

Semantics per channel (kernel :func:`fdi_monitor.evaluation._kernels.decide`):

1. *Exceedance with hysteresis.*  ``e(k) = s(k) > τ(k)`` while not exceeding; once exceeding
   it stays so while ``s(k) > release · τ(k)`` (``0 < release ≤ 1``; 1 = no hysteresis).
2. *Persistence.*  ``c(k)`` is true when at least ``k`` of the last ``n`` exceedance
   samples (including this one) are true (``k = n = 1``: plain test).
3. *Latching.*  With ``latch`` the detection, once set, holds until :meth:`reset` (or
   :meth:`reset_channel`); without it ``d(k) = c(k)``.
4. *Level* (ROS diagnostics): 2 ERROR when detected, 1 WARN when ``s > warn_ratio · τ``
   but not (yet) detected, 0 OK otherwise.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from . import _kernels as kern
from .signals import _check_p

__all__ = ["DecisionLogic"]


class DecisionLogic:
    """Per-channel threshold decisions.

    Parameters
    ----------
    n_channels : int
    k, n : int
        Persistence: at least ``k`` exceedances in the last ``n`` samples (``1 ≤ k ≤ n``).
    release : float or sequence
        Hysteresis release ratio in (0, 1].
    latch : bool
        Hold detections until reset.
    warn_ratio : float
        WARN level when the statistic exceeds this fraction of the threshold (> 0).
    """

    def __init__(self, n_channels: int, k: int = 1, n: int = 1, release=1.0, latch: bool = False,
                 warn_ratio: float = 0.8):
        self.n_channels = _check_p(n_channels)
        for name, v in (("persistence.k", k), ("persistence.n", n)):
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"`{name}` = {v!r}: expected a positive integer")
        if k > n:
            raise ValueError(f"`persistence.k` = {k} exceeds `persistence.n` = {n}: need 1 ≤ k ≤ n")
        self.k, self.n = int(k), int(n)
        rel = np.array(release, dtype=float).reshape(-1)
        if rel.size == 1:
            rel = np.full(self.n_channels, float(rel[0]))
        if rel.size != self.n_channels or np.any(rel <= 0) or np.any(rel > 1):
            raise ValueError(f"`hysteresis` (release ratio) = {rel.tolist()}: expected values in (0, 1], "
                             f"1 or {self.n_channels} of them")
        self.release = rel
        if not isinstance(latch, (bool, np.bool_)):
            raise ValueError(f"`latch` = {latch!r}: expected true or false")
        self.latch = bool(latch)
        if not (isinstance(warn_ratio, (int, float)) and warn_ratio > 0):
            raise ValueError(f"`warn_ratio` = {warn_ratio!r}: expected a positive number")
        self.warn_ratio = float(warn_ratio)
        self.reset()

    def reset(self) -> None:
        """Clear every channel (exceedance memory, persistence window, latches)."""
        # allocated once, then overwritten in place: the evaluator's fused kernel holds
        # references to these arrays (ResidualEvaluator._fused)
        if hasattr(self, "_exceed"):
            for a in (self._exceed, self._ring, self._rpos, self._counts, self._latched):
                a[...] = 0
            return
        p = self.n_channels
        self._exceed = np.zeros(p, dtype=np.bool_)
        self._ring = np.zeros((self.n, p), dtype=np.bool_)
        self._rpos = np.zeros(1, dtype=np.int64)
        self._counts = np.zeros(p, dtype=np.int64)
        self._latched = np.zeros(p, dtype=np.bool_)

    def reset_channel(self, j: int) -> None:
        """Clear the latch and persistence memory of channel ``j`` only (operator reset)."""
        if not 0 <= j < self.n_channels:
            raise ValueError(f"`j` = {j}: expected a channel index in [0, {self.n_channels})")
        self._exceed[j] = False
        self._ring[:, j] = False
        self._counts[j] = 0
        self._latched[j] = False

    def get_state(self) -> dict:
        return {"exceed": self._exceed.tolist(), "ring": self._ring.tolist(), "rpos": self._rpos.tolist(),
                "counts": self._counts.tolist(), "latched": self._latched.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        for name in ("exceed", "ring", "rpos", "counts", "latched"):   # in place (see reset)
            cur = getattr(self, "_" + name)
            cur[...] = np.array(state[name], dtype=cur.dtype).reshape(cur.shape)

    def _fused_args(self) -> tuple:
        """Arguments of :func:`_kernels.evaluate` (live state references)."""
        return (self.k, self.release, self.latch, self.warn_ratio, self._exceed, self._ring,
                self._rpos, self._counts, self._latched)

    def batch(self, S: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decisions for statistics ``S`` and thresholds ``T`` (both (K, p)) →
        ``(detected bool (K, p), level int8 (K, p))``."""
        S = np.ascontiguousarray(S, dtype=float)
        T = np.ascontiguousarray(T, dtype=float)
        if S.shape != T.shape or S.ndim != 2 or S.shape[1] != self.n_channels:
            raise ValueError(f"decision input shapes {S.shape} and {T.shape}: expected (K, {self.n_channels})")
        return kern.decide(S, T, self.k, self.release, self.latch, self.warn_ratio, self._exceed,
                           self._ring, self._rpos, self._counts, self._latched)

    def step(self, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, lv = self.batch(np.asarray(s, dtype=float).reshape(1, -1), np.asarray(t, dtype=float).reshape(1, -1))
        return d[0], lv[0]

    def to_config(self) -> dict:
        return {"persistence": {"k": self.k, "n": self.n}, "hysteresis": self.release.tolist(),
                "latch": self.latch, "warn_ratio": self.warn_ratio}

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int) -> "DecisionLogic":
        pers = cfg.get("persistence") or {}
        if not isinstance(pers, Mapping):
            raise ValueError(f"`evaluation.persistence` = {pers!r}: expected a mapping {{k: .., n: ..}}")
        return cls(n_channels, k=pers.get("k", 1), n=pers.get("n", pers.get("k", 1)),
                   release=cfg.get("hysteresis", 1.0), latch=cfg.get("latch", False),
                   warn_ratio=cfg.get("warn_ratio", 0.8))
