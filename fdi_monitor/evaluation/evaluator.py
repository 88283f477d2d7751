"""ResidualEvaluator: evaluation signal → threshold → decision logic, per channel."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .decision import DecisionLogic
from .signals import EvaluationSignal, signal_from_config
from .thresholds import ActivityThreshold, FixedThreshold, threshold_from_config

__all__ = ["ResidualEvaluator", "EvaluationResult"]


@dataclass
class EvaluationResult:
    """``evaluation`` (statistic), ``threshold``, ``detected`` (bool), ``level`` (0/1/2);
    shaped (p,) for a step, (K, p) for a batch."""

    evaluation: np.ndarray
    threshold: np.ndarray
    detected: np.ndarray
    level: np.ndarray


class ResidualEvaluator:
    """Streaming and batch residual evaluation (SPEC B.8/B.11 generalised).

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
    """

    def __init__(self, signal: EvaluationSignal, threshold, decision: DecisionLogic | None = None,
                 channels: Sequence[str] | None = None):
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
        self.signal, self.threshold, self.decision = signal, threshold, decision
        self.n_channels = p
        self.channels = tuple(channels) if channels is not None else tuple(f"c{j}" for j in range(p))
        if len(self.channels) != p:
            raise ValueError(f"`channels`: {len(self.channels)} names for {p} channels")

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        self.signal.reset()
        self.threshold.reset()
        self.decision.reset()

    def reset_latches(self, channel: int | None = None) -> None:
        """Operator reset of latched detections (all channels, or one)."""
        if channel is None:
            for j in range(self.n_channels):
                self.decision.reset_channel(j)
        else:
            self.decision.reset_channel(channel)

    def get_state(self) -> dict:
        return {"signal": self.signal.get_state(), "threshold": self.threshold.get_state(),
                "decision": self.decision.get_state()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        self.signal.set_state(state["signal"])
        self.threshold.set_state(state["threshold"])
        self.decision.set_state(state["decision"])

    # -- processing ----------------------------------------------------------------------
    def batch(self, X: np.ndarray, U: np.ndarray | None = None) -> EvaluationResult:
        """Evaluate a block: ``X`` (K, p) fault signals, ``U`` (K, m) inputs (needed only
        by an activity-adaptive threshold)."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2:
            raise ValueError(f"`X`: shape {X.shape}, expected (K, {self.n_channels})")
        if isinstance(self.threshold, ActivityThreshold):
            if U is None:
                raise ValueError("`U` (observer inputs) is required by the activity-adaptive threshold")
            U = np.asarray(U, dtype=float).reshape(X.shape[0], -1)
        S = self.signal.batch(X)
        T = self.threshold.batch(U if U is not None else X)
        D, L = self.decision.batch(S, T)
        return EvaluationResult(S, T, D, L)

    def step(self, x: np.ndarray, u: np.ndarray | None = None) -> EvaluationResult:
        r = self.batch(np.asarray(x, dtype=float).reshape(1, -1),
                       None if u is None else np.asarray(u, dtype=float).reshape(1, -1))
        return EvaluationResult(r.evaluation[0], r.threshold[0], r.detected[0], r.level[0])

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
        return {**self.signal.to_config(), **self.threshold.to_config(), **self.decision.to_config()}

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], n_channels: int, sample_time: float,
                    channels: Sequence[str] | None = None) -> "ResidualEvaluator":
        """Build from the ``evaluation`` section of a monitor file (docs/seed000.md)."""
        if not isinstance(cfg, Mapping):
            raise ValueError(f"`evaluation`: expected a mapping, got {type(cfg).__name__}")
        signal = signal_from_config(cfg, n_channels, sample_time)
        threshold = threshold_from_config(cfg, n_channels, sample_time)
        decision = DecisionLogic.from_config(cfg, n_channels)
        return cls(signal, threshold, decision, channels)
