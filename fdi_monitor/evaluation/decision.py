"""Decision logic: threshold test with hysteresis, k-of-n persistence, latching, episodes.

Semantics per channel (kernel :func:`fdi_monitor.evaluation._kernels.decide`):

1. *Exceedance with hysteresis.*  ``e(k) = s(k) > τ(k)`` while not exceeding; once exceeding
   it stays so while ``s(k) > release · τ(k)`` (``0 < release ≤ 1``; 1 = no hysteresis).
2. *Persistence* (the raw per-sample flag).  ``c(k)`` is true when at least ``k`` of the last
   ``n`` exceedance samples (including this one) are true (``k = n = 1``: plain test).
3. *Latching.*  Without ``latch``, ``d(k) = c(k)``.  With ``latch`` the detection, once set,
   holds until :meth:`reset` (or :meth:`reset_channel`) — or, with ``release_after_s``,
   until the statistic has stayed at or below the release level ``release · τ`` for that
   long with ``c`` off: the alarm latches across the gaps of a fault near the detection limit
   (no chatter) and clears by itself when the fault is gone.
4. *Level* (ROS diagnostics): 2 ERROR when detected, 1 WARN when ``s > warn_ratio · τ``
   but not (yet) detected, 0 OK otherwise.
5. *Episodes.*  Every rising edge of ``d`` starts an ERROR episode; the logic counts them and,
   within the current (or last) episode, the *duty* (fraction of its samples up to the last
   one with ``c`` on that have ``c`` on)
   and the *bursts* (rising edges of ``c``).  A persistent fault gives one episode, duty ≈ 1,
   one burst; an intermittent fault held by the latch one episode with a duty well below 1
   and one burst per pulse, or, with gaps longer than ``release_after_s``, one episode per
   pulse (:meth:`DecisionLogic.episodes`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from . import _kernels as kern
from .signals import _check_p

__all__ = ["DecisionLogic", "EpisodeSummary"]



@dataclass(frozen=True)
class EpisodeSummary:
    """Per-channel ERROR-episode summary (arrays of shape (p,)).

    ``episodes``: ERROR episodes since the last reset; ``duty``: fraction of the current (or
    last) episode's samples, up to its last raw detection, with the raw flag on (the release
    hold does not count); ``bursts``: rising edges of the raw flag in
    that episode; ``active``: the channel is in an episode now (the latched detection);
    ``raw``: the raw per-sample flag of the last sample.
    """

    episodes: np.ndarray
    duty: np.ndarray
    bursts: np.ndarray
    active: np.ndarray
    raw: np.ndarray

    def intermittent(self, duty_below: float = 0.9) -> np.ndarray:
        """Channels whose current or last episode looks intermittent: more than one burst, or
        a duty below ``duty_below``, or more than one episode."""
        return (self.bursts > 1) | ((self.episodes > 0) & (self.duty < duty_below)) | (self.episodes > 1)


class DecisionLogic:
    """Per-channel threshold decisions.

    Parameters
    ----------
    n_channels : int
    k, n : int
        Persistence: at least ``k`` exceedances in the last ``n`` samples (``1 ≤ k ≤ n``).
    release : float or sequence
        Hysteresis release ratio in (0, 1]; also the level below which a self-releasing latch
        counts quiet time.
    latch : bool
        Hold detections (until reset, or until ``release_after_s`` of quiet).
    warn_ratio : float
        WARN level when the statistic exceeds this fraction of the threshold (> 0).
    release_after_s : float, optional
        With ``latch``: clear a detection by itself once the statistic has stayed at or below
        ``release · τ`` (and the raw flag off) for this long (s, > 0).  ``None``: hold until an
        operator reset.  Needs ``sample_time``.
    sample_time : float, optional
        Sample time (s) converting ``release_after_s`` to ``hold_n = round(release_after_s / T_s)``
        samples (at least 1).

    Raises
    ------
    ValueError
        Naming the bad argument (``release_after_s`` without ``latch`` or without
        ``sample_time`` included).
    """

    def __init__(self, n_channels: int, k: int = 1, n: int = 1, release=1.0, latch: bool = False,
                 warn_ratio: float = 0.8, release_after_s: float | None = None,
                 sample_time: float | None = None):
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
        self.release_after_s = None
        self.hold_n = 0
        if release_after_s is not None:
            if not self.latch:
                raise ValueError(f"`release_after_s` = {release_after_s!r} needs `latch: true` (it is the "
                                 f"quiet time after which a latched detection clears)")
            if (isinstance(release_after_s, bool) or not isinstance(release_after_s, (int, float))
                    or not math.isfinite(release_after_s) or release_after_s <= 0):
                raise ValueError(f"`release_after_s` = {release_after_s!r}: expected a positive number of seconds")
            if (sample_time is None or isinstance(sample_time, bool) or not isinstance(sample_time, (int, float))
                    or not sample_time > 0):
                raise ValueError(f"`sample_time` = {sample_time!r}: a positive number of seconds is needed "
                                 f"with `release_after_s`")
            self.release_after_s = float(release_after_s)
            self.hold_n = max(1, int(round(self.release_after_s / float(sample_time))))
        self.reset()

    def reset(self) -> None:
        """Clear every channel (exceedance memory, persistence window, latches, episodes)."""
        # allocated once, then overwritten in place: the evaluator's fused kernel holds
        # references to these arrays (ResidualEvaluator._fused)
        if hasattr(self, "_exceed"):
            for a in (self._exceed, self._ring, self._rpos, self._counts, self._latched, self._dstate):
                a[...] = 0
            return
        p = self.n_channels
        self._exceed = np.zeros(p, dtype=np.bool_)
        self._ring = np.zeros((self.n, p), dtype=np.bool_)
        self._rpos = np.zeros(1, dtype=np.int64)
        self._counts = np.zeros(p, dtype=np.int64)
        self._latched = np.zeros(p, dtype=np.bool_)
        self._dstate = np.zeros((kern.DS_ROWS, p), dtype=np.int64)

    def reset_channel(self, j: int) -> None:
        """Clear the latch and persistence memory of channel ``j`` only (operator reset; the
        episode count is kept)."""
        if not 0 <= j < self.n_channels:
            raise ValueError(f"`j` = {j}: expected a channel index in [0, {self.n_channels})")
        self._exceed[j] = False
        self._ring[:, j] = False
        self._counts[j] = 0
        self._latched[j] = False
        self._dstate[kern.DS_QUIET, j] = 0
        self._dstate[kern.DS_PREV_RAW, j] = 0

    def episodes(self) -> EpisodeSummary:
        """The live :class:`EpisodeSummary` (after the last processed sample)."""
        ds = self._dstate
        span = ds[kern.DS_EP_SPAN]
        duty = np.where(span > 0, ds[kern.DS_EP_ON] / np.maximum(span, 1), 0.0)
        return EpisodeSummary(ds[kern.DS_EPISODES].copy(), duty, ds[kern.DS_BURSTS].copy(),
                              self._latched.copy(), ds[kern.DS_PREV_RAW].astype(bool))

    def get_state(self) -> dict:
        return {"exceed": self._exceed.tolist(), "ring": self._ring.tolist(), "rpos": self._rpos.tolist(),
                "counts": self._counts.tolist(), "latched": self._latched.tolist(),
                "dstate": self._dstate.tolist()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        for name in ("exceed", "ring", "rpos", "counts", "latched"):   # in place (see reset)
            cur = getattr(self, "_" + name)
            cur[...] = np.array(state[name], dtype=cur.dtype).reshape(cur.shape)
        # a state saved before the episode bookkeeping existed has no `dstate`: the episode
        # counters restart from zero (the detections themselves are fully restored above)
        if "dstate" in state:
            self._dstate[...] = np.array(state["dstate"], dtype=np.int64).reshape(self._dstate.shape)
        else:
            self._dstate[...] = 0
            self._dstate[kern.DS_PREV_RAW] = self._latched

    def _fused_args(self) -> tuple:
        """Arguments of :func:`_kernels.evaluate` (live state references)."""
        return (self.k, self.release, self.latch, self.hold_n, self.warn_ratio, self._exceed, self._ring,
                self._rpos, self._counts, self._latched, self._dstate)

    def batch_detail(self, S: np.ndarray, T: np.ndarray) -> tuple:
        """Decisions for statistics ``S`` and thresholds ``T`` (both (K, p)) →
        ``(detected, level, raw, episodes, duty)`` (K, p) each: see :func:`_kernels.decide`."""
        S = np.ascontiguousarray(S, dtype=float)
        T = np.ascontiguousarray(T, dtype=float)
        if S.shape != T.shape or S.ndim != 2 or S.shape[1] != self.n_channels:
            raise ValueError(f"decision input shapes {S.shape} and {T.shape}: expected (K, {self.n_channels})")
        return kern.decide(S, T, self.k, self.release, self.latch, self.hold_n, self.warn_ratio, self._exceed,
                           self._ring, self._rpos, self._counts, self._latched, self._dstate)

    def batch(self, S: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decisions for statistics ``S`` and thresholds ``T`` (both (K, p)) →
        ``(detected bool (K, p), level int8 (K, p))``."""
        return self.batch_detail(S, T)[:2]

    def step(self, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, lv = self.batch(np.asarray(s, dtype=float).reshape(1, -1), np.asarray(t, dtype=float).reshape(1, -1))
        return d[0], lv[0]

    def to_config(self) -> dict:
        cfg = {"persistence": {"k": self.k, "n": self.n}, "hysteresis": self.release.tolist(),
               "latch": self.latch, "warn_ratio": self.warn_ratio}
        if self.release_after_s is not None:
            cfg["release_after_s"] = self.release_after_s
        return cfg

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int,
                    sample_time: float | None = None) -> "DecisionLogic":
        """Build from the decision keys of a monitor file's ``evaluation`` section:
        ``persistence: {k, n}``, ``hysteresis`` (release ratio), ``latch``, ``release_after_s``
        (s; needs ``sample_time``), ``warn_ratio``."""
        pers = cfg.get("persistence") or {}
        if not isinstance(pers, Mapping):
            raise ValueError(f"`evaluation.persistence` = {pers!r}: expected a mapping {{k: .., n: ..}}")
        return cls(n_channels, k=pers.get("k", 1), n=pers.get("n", pers.get("k", 1)),
                   release=cfg.get("hysteresis", 1.0), latch=cfg.get("latch", False),
                   warn_ratio=cfg.get("warn_ratio", 0.8), release_after_s=cfg.get("release_after_s"),
                   sample_time=sample_time)
