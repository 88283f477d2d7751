"""Observers: the common streaming protocol, its result types and a registry (CONTRACTS.md).

Every observer class implements::

    kind: str; output_names; fault_names; sample_time
    reset(u0=None, y0=None)            # warm start from the first sample if given
    step(u, y) -> ObserverStep
    run_batch(U, Y) -> ObserverBatch   # the same numbers as the step loop
    get_state() -> dict; set_state(state)   # plain data (lists / floats)
    from_config(cfg, base_dir) -> Observer  # classmethod

and registers itself with :func:`register`; :func:`create` builds one from a config mapping
``{"kind": ..., ...}`` (relative paths inside ``cfg`` are resolved against ``base_dir``).

Observer implementations are imported lazily by :func:`create` (``_BUILTIN`` maps a kind to
its module) so that importing this package stays cheap and a broken optional observer
cannot break the others.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

__all__ = ["Observer", "ObserverStep", "ObserverBatch", "register", "create", "registered_kinds", "get_class"]


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass(slots=True)   # one per sample: slots make it cheaper to build
class ObserverStep:
    """Result of one observer step (CONTRACTS.md "Observers").

    Attributes
    ----------
    x_hat : ndarray (n,)
        State estimate x̂(k) at this sample (stacked local states for a multiobserver), the
        one ``y_hat`` is computed from; the observer's internal state then moves to x̂(k+1).
    y_hat : ndarray (p,)
        Output estimate at this sample (computed from x̂(k), f̂(k)).
    f_hat : ndarray (l,)
        Unknown-input (fault) estimate at this sample, in fault units.
    residual : ndarray (p,)
        Residual at this sample (docs/method.md §4.7 implementable form for the PI observer,
        ``y − C x̂`` for descriptor observers).
    fault_signal : ndarray (l,)
        The signal the evaluation layer tests (DFIM: ``M f̂`` in sensor units).
    validities : ndarray (N,) or empty
        Validities used at this sample.
    """

    x_hat: np.ndarray
    y_hat: np.ndarray
    f_hat: np.ndarray
    residual: np.ndarray
    fault_signal: np.ndarray
    validities: np.ndarray = field(default_factory=_empty)


@dataclass
class ObserverBatch:
    """The fields of :class:`ObserverStep` stacked on axis 0 (K samples)."""

    x_hat: np.ndarray
    y_hat: np.ndarray
    f_hat: np.ndarray
    residual: np.ndarray
    fault_signal: np.ndarray
    validities: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __len__(self) -> int:
        return int(self.y_hat.shape[0])

    def __getitem__(self, k: int) -> ObserverStep:
        """Sample ``k`` as an :class:`ObserverStep`."""
        v = self.validities[k] if self.validities.size else np.zeros(0)
        return ObserverStep(self.x_hat[k], self.y_hat[k], self.f_hat[k], self.residual[k],
                            self.fault_signal[k], v)

    @classmethod
    def from_steps(cls, steps: list[ObserverStep]) -> "ObserverBatch":
        """Stack a list of steps (used by the generic step-loop fallback and by tests)."""
        if not steps:
            raise ValueError("`steps`: at least one ObserverStep is required")
        return cls(**{f.name: np.stack([np.asarray(getattr(s, f.name)) for s in steps])
                      for f in fields(ObserverStep)})


@runtime_checkable
class Observer(Protocol):
    """What every observer offers (docs/CONTRACTS.md "Observers").

    ``isinstance(obj, Observer)`` checks that the members exist (not their signatures):
    use it at a boundary that accepts any observer, e.g. ``FaultMonitor``.

    Attributes
    ----------
    kind : str
        The registry key (``"pi_multiobserver"``, ``"descriptor"``, …).
    output_names, fault_names : sequence of str
        Names of the p outputs and the l fault channels.
    sample_time : float
        Sample period in seconds.
    """

    kind: str
    output_names: Sequence[str]
    fault_names: Sequence[str]
    sample_time: float

    def reset(self, u0: np.ndarray | None = None, y0: np.ndarray | None = None) -> None:
        """Restart; with ``u0``/``y0`` warm-start from the first sample."""

    def step(self, u: np.ndarray, y: np.ndarray) -> ObserverStep:
        """One sample: estimates and residual at sample ``k``, state moved to ``k + 1``."""

    def run_batch(self, U: np.ndarray, Y: np.ndarray) -> ObserverBatch:
        """Samples ``0..K−1`` from the current state: the same numbers as a step loop."""

    def get_state(self) -> dict:
        """The state as plain data (lists and floats)."""

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state`."""

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_dir: str | Path = ".") -> "Observer":
        """Build one from its config mapping (paths relative to ``base_dir``)."""


_REGISTRY: dict[str, type] = {}

# kind -> module that registers it when imported (lazy, see module docstring)
_BUILTIN: dict[str, str] = {
    "pi_multiobserver": "fdi_monitor.observers.pi_multiobserver",
    "descriptor": "fdi_monitor.observers.descriptor",
    "kalman_bias": "fdi_monitor.observers.kalman_bias",
    "channel_mix": "fdi_monitor.observers.channel_mix",
}


def register(kind: str, cls: type) -> type:
    """Register observer class ``cls`` under ``kind``; returns ``cls`` (usable as a helper
    inside a decorator).  Re-registering the same class is a no-op; a different class under
    an existing kind is an error."""
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"`kind` = {kind!r}: expected a non-empty string")
    if not hasattr(cls, "from_config"):
        raise TypeError(f"`cls` = {cls!r}: expected an observer class with a `from_config` classmethod")
    old = _REGISTRY.get(kind)
    if old is not None and old is not cls and old.__qualname__ != cls.__qualname__:
        raise ValueError(f"observer kind {kind!r} is already registered to {old.__module__}.{old.__qualname__}")
    _REGISTRY[kind] = cls
    return cls


def get_class(kind: str) -> type:
    """Observer class registered for ``kind`` (imports the built-in module if needed)."""
    if kind not in _REGISTRY and kind in _BUILTIN:
        importlib.import_module(_BUILTIN[kind])
    if kind not in _REGISTRY:
        raise ValueError(f"observer `kind` = {kind!r}: expected one of {sorted(registered_kinds())}")
    return _REGISTRY[kind]


def registered_kinds() -> list[str]:
    """Kinds known now (registered or built in)."""
    return sorted(set(_REGISTRY) | set(_BUILTIN))


def create(cfg: Mapping[str, Any], base_dir: str | Path = ".") -> Observer:
    """Build an observer from ``cfg`` (a mapping with ``kind``); relative paths inside it are
    relative to ``base_dir`` (e.g. the monitor file's directory)."""
    if not isinstance(cfg, Mapping):
        raise TypeError(f"observer config: expected a mapping with `kind`, got {type(cfg).__name__}")
    if "kind" not in cfg:
        raise ValueError(f"observer config: `kind` is missing (expected one of {registered_kinds()})")
    return get_class(str(cfg["kind"])).from_config(dict(cfg), Path(base_dir))
