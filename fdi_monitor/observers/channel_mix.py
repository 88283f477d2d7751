"""Several residual generators on the same signals, one chosen per fault channel.

``ChannelMixObserver([obs_0, obs_1, …], source=[s_0, …, s_{l−1}])`` runs every member observer
on each sample and reports, for fault channel ``j``, member ``s_j``'s ``f_hat[j]``,
``fault_signal[j]``, ``residual[j]`` and ``y_hat[j]``: e.g. the PI multiobserver for the
current sensors (no cross flags, fast on current steps) and an augmented Kalman filter on a
richer model for the speed sensor (:mod:`fdi_monitor.observers.kalman_bias`).  ``x_hat`` is
the members' state estimates side by side and ``validities`` the first member's.

Every member must have the same sample time, outputs and number of fault channels; the
composite's ``step`` and ``run_batch`` call the members' ``step`` and ``run_batch``, so they
agree exactly when the members do.

Config::

    observer:
      kind: channel_mix
      observers: [{kind: pi_multiobserver, ...}, {kind: kalman_bias, ...}]
      source: [1, 0, 0]        # member per fault channel
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from . import ObserverBatch, ObserverStep, create, register

__all__ = ["ChannelMixObserver"]


class ChannelMixObserver:
    """Per-channel choice among member observers (module docstring).

    Parameters
    ----------
    observers : sequence of observers
        Members (observer protocol), at least one.
    source : sequence of int
        Member index for each fault channel.

    Raises
    ------
    ValueError
        Members with different sample times or channel counts, or a bad ``source``.
    """

    kind = "channel_mix"

    def __init__(self, observers: Sequence[Any], source: Sequence[int]):
        obs = list(observers)
        if not obs:
            raise ValueError("`observers`: at least one member observer is required")
        ts = {float(o.sample_time) for o in obs}
        if len(ts) != 1:
            raise ValueError(f"`observers`: members have different sample times {sorted(ts)}")
        names = {tuple(o.fault_names) for o in obs}
        if len(names) != 1:
            raise ValueError(f"`observers`: members have different fault channels {sorted(names)}")
        src = np.asarray(source, dtype=int).reshape(-1)
        l = len(obs[0].fault_names)
        if src.size != l or np.any(src < 0) or np.any(src >= len(obs)):
            raise ValueError(f"`source` = {list(source)}: expected {l} member indices in [0, {len(obs)})")
        self.observers = obs
        self.source = src
        self.sample_time = float(obs[0].sample_time)
        self.fault_names = tuple(obs[0].fault_names)
        self.output_names = tuple(getattr(obs[0], "output_names", self.fault_names))
        self.model = getattr(obs[0], "model", None)
        self._cols = np.arange(l)

    def reset(self, u0: np.ndarray | None = None, y0: np.ndarray | None = None) -> None:
        for o in self.observers:
            o.reset(u0, y0)

    def _mix(self, outs: list, axis_rows: bool):
        src, cols = self.source, self._cols

        def pick(name):
            stack = np.stack([np.asarray(getattr(o, name)) for o in outs])   # (members, [K,] l)
            return stack[src, ..., cols].T if axis_rows else stack[src, cols]

        x = np.concatenate([np.asarray(o.x_hat) for o in outs], axis=-1)
        return x, pick("y_hat"), pick("f_hat"), pick("residual"), pick("fault_signal"), np.asarray(outs[0].validities)

    def step(self, u: np.ndarray, y: np.ndarray) -> ObserverStep:
        outs = [o.step(u, y) for o in self.observers]
        return ObserverStep(*self._mix(outs, False))

    def run_batch(self, U: np.ndarray, Y: np.ndarray) -> ObserverBatch:
        outs = [o.run_batch(U, Y) for o in self.observers]
        return ObserverBatch(*self._mix(outs, True))

    def get_state(self) -> dict:
        return {"kind": self.kind, "members": [o.get_state() for o in self.observers]}

    def set_state(self, state: Mapping[str, Any]) -> None:
        members = state.get("members")
        if not isinstance(members, list) or len(members) != len(self.observers):
            raise ValueError(f"state: `members` must list {len(self.observers)} member states")
        for o, s in zip(self.observers, members):
            o.set_state(s)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_dir: str | Path = ".") -> "ChannelMixObserver":
        """``{kind: channel_mix, observers: [member configs], source: [member per channel]}``."""
        known = {"kind", "observers", "source"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"observer config: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        members = cfg.get("observers")
        if not isinstance(members, list) or not members:
            raise ValueError("observer config: `observers` must be a non-empty list of observer configs")
        if "source" not in cfg:
            raise ValueError("observer config: `source` (member index per fault channel) is missing")
        return cls([create(m, base_dir) for m in members], cfg["source"])


register(ChannelMixObserver.kind, ChannelMixObserver)
