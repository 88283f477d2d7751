"""ResidualEvaluator: evaluation signal → threshold → decision logic, per channel."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from . import _kernels as kern
from .decision import DecisionLogic
from .signals import EvaluationSignal, signal_from_config
from .thresholds import (ActivityThreshold, FixedThreshold, NoiseAdaptation, noise_adaptation_from_config,
                         threshold_from_config)

__all__ = ["ResidualEvaluator", "EvaluationResult"]

_NO_F = np.zeros(0)


@dataclass
class EvaluationResult:
    """``evaluation`` (statistic), ``threshold``, ``detected`` (bool, latched if the decision
    latches), ``level`` (0/1/2), ``raw`` (the per-sample flag before latching), ``episodes``
    (ERROR episodes so far) and ``duty`` (fraction of the current or last episode with the
    raw flag on; see :mod:`.decision`); shaped (p,) for a step, (K, p) for a batch."""

    evaluation: np.ndarray
    threshold: np.ndarray
    detected: np.ndarray
    level: np.ndarray
    raw: np.ndarray
    episodes: np.ndarray
    duty: np.ndarray


class ResidualEvaluator:
    """Streaming and batch residual evaluation (the evaluation of paper [DFIM], generalised; docs/seed000.md).

    Parameters
    ----------
    signal : EvaluationSignal
        Maps the fault signal (p channels) to a non-negative statistic.
    threshold : FixedThreshold or ActivityThreshold
        Per-channel thresholds (the adaptive one reads the observer input ``u``).
    decision : DecisionLogic, optional
        Hysteresis / persistence / latching (default: plain test).
    channels : sequence of str, optional
        Channel names (for diagnostics).
    noise : NoiseAdaptation, optional
        Scales the threshold by the fault signal's measured noise level (channels where it
        is on); its ratio is :attr:`noise_ratio` after every call.
    """

    _NO_Z = np.zeros((0, 0))

    def __init__(self, signal: EvaluationSignal, threshold, decision: DecisionLogic | None = None,
                 channels: Sequence[str] | None = None, noise: NoiseAdaptation | None = None):
        if not isinstance(signal, EvaluationSignal):
            raise TypeError(f"`signal`: expected an EvaluationSignal, got {type(signal).__name__}")
        if not isinstance(threshold, (FixedThreshold, ActivityThreshold)):
            raise TypeError(f"`threshold`: expected FixedThreshold or ActivityThreshold, got {type(threshold).__name__}")
        p = signal.n_channels
        if threshold.n_channels != p:
            raise ValueError(f"`threshold`: {threshold.n_channels} channels, signal has {p}")
        decision = decision if decision is not None else DecisionLogic(p)
        if decision.n_channels != p:
            raise ValueError(f"`decision`: {decision.n_channels} channels, signal has {p}")
        if noise is not None:
            if not isinstance(noise, NoiseAdaptation):
                raise TypeError(f"`noise`: expected a NoiseAdaptation, got {type(noise).__name__}")
            if noise.n_channels != p:
                raise ValueError(f"`noise`: {noise.n_channels} channels, signal has {p}")
        self.noise = noise
        self.noise_ratio: np.ndarray | None = None   # (K, p) of the last call (None without `noise`)
        self.signal, self.threshold, self.decision = signal, threshold, decision
        self.n_channels = p
        self.channels = tuple(channels) if channels is not None else tuple(f"c{j}" for j in range(p))
        if len(self.channels) != p:
            raise ValueError(f"`channels`: {len(self.channels)} names for {p} channels")
        self._packed: tuple | None = None   # built on first use (see _fused)
        # highest input index the activity threshold reads (-1: the threshold reads no input)
        self._u_col = int(threshold.inputs.max()) if isinstance(threshold, ActivityThreshold) else -1

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        self.signal.reset()
        self.threshold.reset()
        self.decision.reset()
        if self.noise is not None:
            self.noise.reset()

    def reset_latches(self, channel: int | None = None) -> None:
        """Operator reset of latched detections (all channels, or one)."""
        if channel is None:
            for j in range(self.n_channels):
                self.decision.reset_channel(j)
        else:
            self.decision.reset_channel(channel)

    def get_state(self) -> dict:
        state = {"signal": self.signal.get_state(), "threshold": self.threshold.get_state(),
                 "decision": self.decision.get_state()}
        if self.noise is not None:
            state["noise"] = self.noise.get_state()
        return state

    def set_state(self, state: Mapping[str, Any]) -> None:
        self.signal.set_state(state["signal"])
        self.threshold.set_state(state["threshold"])
        self.decision.set_state(state["decision"])
        if self.noise is not None:
            self.noise.set_state(state["noise"])

    # -- processing ----------------------------------------------------------------------
    def _fused(self) -> tuple:
        """``(F, I, B)``: the packed parameter/state arrays of :func:`_kernels.evaluate`.

        Built on first use: the stages' parameters are copied in, and their state arrays
        are *moved* in, i.e. the stages' state attributes become views of the packed arrays
        (the stages only ever update their state in place, see their ``reset`` and
        ``set_state``), so the stage-by-stage methods and the fused kernel advance the very
        same state.  Re-packed (from the stages' current values) when a stage's state is no
        longer a view of these arrays: another evaluator took over a shared stage object, or
        this evaluator is a copy (``copy.deepcopy``, pickle) whose views became arrays.
        """
        packed = self._packed
        if (packed is None or self.signal._pre.base is not packed[0]
                or self.decision._exceed.base is not packed[2]
                or (self._u_col >= 0 and self.threshold._act.base is not packed[0])
                or (self.noise is not None and self.noise._m.base is not packed[0])):
            packed = self._packed = self._pack()
        return packed

    def _pack(self) -> tuple:
        sig, thr, dec = self.signal, self.threshold, self.decision
        (use_pre, pre_a, pre, sig_code, s0, s1, s2, st0, st1, buf, pos) = sig._fused_args()
        (thr_code, base, gain, idx, a_s, lam, inv_ts, us, up, act, started) = thr._fused_args()
        (k_req, release, latch, hold_n, warn_ratio, exceed, ring, rpos, counts, latched,
         dstate) = dec._fused_args()
        p = self.n_channels
        noise = self.noise
        if noise is not None:
            nz_level, nz_m, nz_prev, nz_started, eta, margin = noise._fused_args()
        else:   # placeholders of the unused noise slots
            nz_level, nz_m, nz_prev, nz_started, eta, margin = _NO_F, _NO_F, _NO_F, np.zeros(1, np.int64), 0.0, 1.0
        f_vecs = [pre_a, pre, s0, s1, s2, st0, st1, buf, base, gain, lam, us, up, act, release,
                  np.array([a_s, inv_ts, warn_ratio, eta, margin], dtype=float), nz_level, nz_m, nz_prev]
        i_vecs = [pos, started, rpos, counts, idx, dstate, nz_started]
        if len(f_vecs) != kern.N_F_VECS or len(i_vecs) != kern.N_I_VECS:   # pragma: no cover - layout invariant
            raise AssertionError("fused layout: vector count")
        f_off = np.cumsum([0] + [v.size for v in f_vecs])
        H = kern.I_HEADER
        i_off = H + np.cumsum([0] + [v.size for v in i_vecs])
        F = np.concatenate([np.asarray(v, dtype=float).reshape(-1) for v in f_vecs])
        I = np.zeros(int(i_off[-1]), dtype=np.int64)
        I[:kern.O_PRE_A] = [int(use_pre), sig_code, thr_code, k_req, int(latch), buf.shape[0], idx.size,
                            ring.shape[0], hold_n, int(noise is not None)]
        I[kern.O_PRE_A:kern.O_POS] = f_off[:kern.N_F_VECS]      # pre_a .. release, the scalars, noise
        I[kern.O_POS:kern.I_HEADER] = i_off[:kern.N_I_VECS]
        for v, o in zip(i_vecs, i_off):
            I[o:o + v.size] = v.reshape(-1)
        B = np.concatenate([exceed.reshape(-1), ring.reshape(-1), latched.reshape(-1)]).astype(np.bool_)
        if B.size != p * (2 + ring.shape[0]):   # pragma: no cover - layout invariant
            raise AssertionError("fused layout: decision state size")
        # move the stage state into the packed arrays (views; values were copied above)
        moves = [(sig, pre, F, f_off[1]), (sig, st0, F, f_off[5]), (sig, st1, F, f_off[6]),
                 (sig, buf, F, f_off[7]), (thr, us, F, f_off[11]), (thr, up, F, f_off[12]),
                 (thr, act, F, f_off[13]), (sig, pos, I, i_off[0]), (thr, started, I, i_off[1]),
                 (dec, rpos, I, i_off[2]), (dec, counts, I, i_off[3]), (dec, dstate, I, i_off[5]),
                 (dec, exceed, B, 0), (dec, ring, B, p), (dec, latched, B, p + ring.size)]
        if noise is not None:
            moves += [(noise, nz_m, F, f_off[17]), (noise, nz_prev, F, f_off[18]),
                      (noise, nz_started, I, i_off[6])]
        for obj, arr, dst, o in moves:
            _move_state(obj, arr, dst[int(o):int(o) + arr.size].reshape(arr.shape))
        return F, I, B

    def batch(self, X: np.ndarray, U: np.ndarray | None = None) -> EvaluationResult:
        """Evaluate a block: ``X`` (K, p) fault signals, ``U`` (K, m) inputs (needed only
        by an activity-adaptive threshold)."""
        S, T, D, L, _, R, N, Y = kern.evaluate_detail(*self._checked_block(X, U))
        return EvaluationResult(S, T, D, L, R, N, Y)

    def _z(self, K: int) -> np.ndarray:
        """The noise-ratio output of the kernel for a block of ``K`` (kept as :attr:`noise_ratio`)."""
        if self.noise is None:
            return self._NO_Z
        z = self.noise_ratio = np.empty((K, self.n_channels))
        return z

    def batch_pattern(self, X: np.ndarray, U: np.ndarray | None = None) -> tuple:
        """:meth:`batch` as a tuple ``(S, T, D, L, P)`` where ``P`` (K,) is the detection bit
        pattern ``Σ_j D[:, j] 2^j`` (the index of :class:`SignatureIsolator`'s tables)."""
        return kern.evaluate(*self._checked_block(X, U))

    def _checked_block(self, X, U) -> tuple:
        """The arguments of the fused kernel for a block (sizes checked: the kernel does not)."""
        F, I, B = self._fused()
        X = np.ascontiguousarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_channels:
            raise ValueError(f"`X`: shape {X.shape}, expected (K, {self.n_channels})")
        if self._u_col >= 0:
            if U is None:
                raise ValueError("`U` (observer inputs) is required by the activity-adaptive threshold")
            U = np.ascontiguousarray(U, dtype=float).reshape(X.shape[0], -1)
            if U.shape[1] <= self._u_col:
                # checked here: the compiled kernel does not bounds-check
                raise ValueError(f"activity input `u`: shape {U.shape}, needs column {self._u_col}")
        else:
            U = X   # unused by a fixed threshold
        return X, U, F, I, B, self._z(X.shape[0])

    def step(self, x: np.ndarray, u: np.ndarray | None = None) -> EvaluationResult:
        """Evaluate one sample ``x`` (p,) [with the observer input ``u`` (m,)]."""
        x, u = self._checked_sample(x, u)
        F, I, B = self._fused()
        S, T, D, L, _, R, N, Y = kern.evaluate_detail(x.reshape(1, -1), u.reshape(1, -1), F, I, B, self._z(1))
        return EvaluationResult(S[0], T[0], D[0], L[0], R[0], N[0], Y[0])

    def step_pattern(self, x: np.ndarray, u: np.ndarray | None = None) -> tuple:
        """:meth:`step` as a tuple ``(s, τ, d, level, pattern)`` (``pattern`` an int, see
        :meth:`batch_pattern`): the same compiled loop as the batch, on one sample."""
        x, u = self._checked_sample(x, u)
        F, I, B = self._fused()
        return kern.evaluate_one(x, u, F, I, B, self._z(1))

    def _checked_sample(self, x, u) -> tuple:
        """``(x, u)`` of one sample as contiguous float vectors, sizes checked (``u`` is ``x``
        when the threshold reads no input)."""
        x = np.ascontiguousarray(x, dtype=float).reshape(-1)
        if x.shape[0] != self.n_channels:
            raise ValueError(f"`x`: {x.shape[0]} values, expected {self.n_channels} channels")
        if self._u_col >= 0:
            if u is None:
                raise ValueError("`u` (observer input) is required by the activity-adaptive threshold")
            u = np.ascontiguousarray(u, dtype=float).reshape(-1)
            if u.shape[0] <= self._u_col:
                raise ValueError(f"activity input `u`: {u.shape[0]} values, needs index {self._u_col}")
        else:
            u = x
        return x, u

    def statistic(self, X: np.ndarray) -> np.ndarray:
        """Statistic only, from a fresh signal state (for calibration); state is restored."""
        saved = self.signal.get_state()
        self.signal.reset()
        try:
            return self.signal.batch(np.asarray(X, dtype=float))
        finally:
            self.signal.set_state(saved)

    # -- config ------------------------------------------------------------------------
    def to_config(self) -> dict:
        cfg = {**self.signal.to_config(), **self.threshold.to_config(), **self.decision.to_config()}
        if self.noise is not None:
            cfg.update(self.noise.to_config())
        return cfg

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int, sample_time: float,
                    channels: Sequence[str] | None = None) -> "ResidualEvaluator":
        """Build from the ``evaluation`` section of a monitor file (docs/seed000.md)."""
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`evaluation`: expected a mapping, got {type(cfg).__name__}")
        signal = signal_from_config(cfg, n_channels, sample_time)
        threshold = threshold_from_config(cfg, n_channels, sample_time)
        decision = DecisionLogic.from_config(cfg, n_channels, sample_time)
        noise = noise_adaptation_from_config(cfg, n_channels, sample_time)
        return cls(signal, threshold, decision, channels, noise)


def _move_state(obj: Any, arr: np.ndarray, view: np.ndarray) -> None:
    """Point the attribute of ``obj`` that holds ``arr`` to ``view`` (same values)."""
    if arr.size == 0:
        return   # a placeholder of an unused kernel slot
    for name, val in vars(obj).items():
        if val is arr:
            setattr(obj, name, view)
            return
    # not an attribute (e.g. the unused `started` of a fixed threshold): nothing to move
