"""Fault-injection profiles: additive sensor or actuator faults as functions of time.

Every profile is a callable ``profile(t) -> value`` that accepts a scalar or a numpy array of
times in seconds and returns values of the same shape.  Profiles add with ``+`` (a
:class:`SumProfile`), so "a step plus a slow drift" is ``Step(...) + Drift(...)``.

A :class:`FaultScenario` maps named channels (``speed``, ``i_rd``, ... or ``x``, ``y``, ``z``)
to profiles and evaluates them as a ``(len(t), n_channels)`` array: the ground-truth fault
signal that simulators add to their measurements or actuators.

Profiles are built from plain data (a parameters file) by :func:`profile_from_spec` and
:func:`scenario_from_spec`; bad specifications raise ``ValueError`` naming the bad field.

Shapes used in the papers: [DFIM] (docs/method.md §4.8: sinusoidal sensor faults starting at 5 s, the
experimental 109-130 s / 14-21 s windows) and [SAT] eq. (31) (docs/method.md §5.8; piecewise actuator
faults), which :mod:`satellite_fdi` builds from :class:`Piecewise`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = [
    "FaultProfile", "Zero", "Step", "Ramp", "Sinusoid", "Intermittent", "Drift", "Piecewise",
    "Segment", "SumProfile", "FaultScenario", "profile_from_spec", "scenario_from_spec",
]


def _check_finite(name: str, value: float, *, allow_inf: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"fault profile field `{name}` = {value!r}: must be a number") from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise ValueError(f"fault profile field `{name}` = {value!r}: must be finite")
    return value


class FaultProfile:
    """Base class: a scalar fault signal ``f(t)``; subclasses implement :meth:`values`."""

    def values(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t):
        arr = np.asarray(t, dtype=float)
        out = self.values(np.atleast_1d(arr)).astype(float, copy=False)
        return out.reshape(arr.shape) if arr.ndim else float(out[0])

    def __add__(self, other: "FaultProfile") -> "SumProfile":
        if not isinstance(other, FaultProfile):
            return NotImplemented
        left = self.terms if isinstance(self, SumProfile) else (self,)
        right = other.terms if isinstance(other, SumProfile) else (other,)
        return SumProfile(tuple(left) + tuple(right))

    def to_spec(self) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError


def _window(t: np.ndarray, start: float, end: float, closed: str) -> np.ndarray:
    if closed == "left":
        return (t >= start) & (t < end)
    return (t > start) & (t <= end)


def _check_window(start: float, end: float, closed: str) -> tuple[float, float]:
    start = _check_finite("start", start, allow_inf=True)
    end = _check_finite("end", end, allow_inf=True)
    if end <= start:
        raise ValueError(f"fault profile window: `end` = {end} must be greater than `start` = {start}")
    if closed not in ("left", "right"):
        raise ValueError(f"fault profile field `closed` = {closed!r}: must be 'left' or 'right'")
    return start, end


@dataclass(frozen=True)
class Zero(FaultProfile):
    """No fault."""

    def values(self, t):
        return np.zeros_like(t)

    def to_spec(self):
        return {"type": "zero"}


@dataclass(frozen=True)
class Step(FaultProfile):
    """Constant bias ``amplitude`` on ``[start, end)`` (a bias fault)."""

    amplitude: float
    start: float = 0.0
    end: float = math.inf
    closed: str = "left"

    def __post_init__(self):
        object.__setattr__(self, "amplitude", _check_finite("amplitude", self.amplitude))
        _check_window(self.start, self.end, self.closed)

    def values(self, t):
        return np.where(_window(t, self.start, self.end, self.closed), self.amplitude, 0.0)

    def to_spec(self):
        return {"type": "step", "amplitude": self.amplitude, "start": self.start, "end": self.end,
                "closed": self.closed}


@dataclass(frozen=True)
class Ramp(FaultProfile):
    """``offset + slope·(t − start)`` on the window; after ``end`` it holds its last value
    if ``hold`` is true (a ramp that stops growing), else it returns to zero."""

    slope: float
    start: float = 0.0
    end: float = math.inf
    offset: float = 0.0
    hold: bool = False
    closed: str = "left"

    def __post_init__(self):
        _check_finite("slope", self.slope)
        _check_finite("offset", self.offset)
        _check_window(self.start, self.end, self.closed)

    def values(self, t):
        inside = _window(t, self.start, self.end, self.closed)
        ramp = self.offset + self.slope * (t - self.start)
        out = np.where(inside, ramp, 0.0)
        if self.hold and math.isfinite(self.end):
            out = np.where(t >= self.end if self.closed == "left" else t > self.end,
                           self.offset + self.slope * (self.end - self.start), out)
        return out

    def to_spec(self):
        return {"type": "ramp", "slope": self.slope, "start": self.start, "end": self.end,
                "offset": self.offset, "hold": self.hold, "closed": self.closed}


@dataclass(frozen=True)
class Sinusoid(FaultProfile):
    """``offset + amplitude·sin(ω (t − time_origin) + phase)`` on the window.

    Give the frequency either in Hz (``frequency_hz``) or in rad/s (``angular_frequency``).
    ``time_origin`` defaults to ``start``, so docs/method.md §4.8's ``20 sin(2π·0.05 (t − 5))`` for ``t ≥ 5`` is
    ``Sinusoid(20, frequency_hz=0.05, start=5)``; eq. (31)'s ``0.2 sin(0.523 t − 1.57)`` is
    ``Sinusoid(0.2, angular_frequency=0.523, phase=-1.57, time_origin=0, start=40)``.
    """

    amplitude: float
    frequency_hz: float | None = None
    angular_frequency: float | None = None
    phase: float = 0.0
    start: float = 0.0
    end: float = math.inf
    offset: float = 0.0
    time_origin: float | None = None
    closed: str = "left"

    def __post_init__(self):
        _check_finite("amplitude", self.amplitude)
        if (self.frequency_hz is None) == (self.angular_frequency is None):
            raise ValueError("sinusoid fault: give exactly one of `frequency_hz` and `angular_frequency`")
        freq = self.frequency_hz if self.frequency_hz is not None else self.angular_frequency
        _check_finite("frequency_hz" if self.frequency_hz is not None else "angular_frequency", freq)
        _check_finite("phase", self.phase)
        _check_finite("offset", self.offset)
        _check_window(self.start, self.end, self.closed)
        if self.time_origin is None and not math.isfinite(self.start):
            raise ValueError("sinusoid fault: `time_origin` is required when `start` is infinite")

    @property
    def omega(self) -> float:
        if self.angular_frequency is not None:
            return float(self.angular_frequency)
        return 2.0 * math.pi * float(self.frequency_hz)

    def values(self, t):
        origin = self.start if self.time_origin is None else self.time_origin
        wave = self.offset + self.amplitude * np.sin(self.omega * (t - origin) + self.phase)
        return np.where(_window(t, self.start, self.end, self.closed), wave, 0.0)

    def to_spec(self):
        spec = {"type": "sinusoid", "amplitude": self.amplitude, "phase": self.phase,
                "start": self.start, "end": self.end, "offset": self.offset, "closed": self.closed}
        if self.frequency_hz is not None:
            spec["frequency_hz"] = self.frequency_hz
        else:
            spec["angular_frequency"] = self.angular_frequency
        if self.time_origin is not None:
            spec["time_origin"] = self.time_origin
        return spec


@dataclass(frozen=True)
class Intermittent(FaultProfile):
    """A bias that comes and goes: ``amplitude`` during the first ``duty`` fraction of every
    ``period`` seconds after ``start`` (a loose connector, an intermittent sensor)."""

    amplitude: float
    period: float
    duty: float = 0.5
    start: float = 0.0
    end: float = math.inf
    closed: str = "left"

    def __post_init__(self):
        _check_finite("amplitude", self.amplitude)
        if _check_finite("period", self.period) <= 0:
            raise ValueError(f"intermittent fault: `period` = {self.period} must be > 0")
        if not 0.0 < _check_finite("duty", self.duty) <= 1.0:
            raise ValueError(f"intermittent fault: `duty` = {self.duty} must be in (0, 1]")
        _check_window(self.start, self.end, self.closed)
        if not math.isfinite(self.start):
            raise ValueError("intermittent fault: `start` must be finite")

    def values(self, t):
        phase = np.mod(t - self.start, self.period) / self.period
        on = _window(t, self.start, self.end, self.closed) & (phase < self.duty)
        return np.where(on, self.amplitude, 0.0)

    def to_spec(self):
        return {"type": "intermittent", "amplitude": self.amplitude, "period": self.period,
                "duty": self.duty, "start": self.start, "end": self.end, "closed": self.closed}


@dataclass(frozen=True)
class Drift(FaultProfile):
    """Slow drift: grows at ``rate`` per second from ``start`` and saturates at ``limit``
    (signed, same sign as the rate); it stays at its reached value after ``end``
    (a drifting sensor does not heal by itself) unless ``reset_at_end``."""

    rate: float
    start: float = 0.0
    end: float = math.inf
    limit: float = math.inf
    reset_at_end: bool = False
    closed: str = "left"

    def __post_init__(self):
        _check_finite("rate", self.rate)
        if _check_finite("limit", self.limit, allow_inf=True) <= 0:
            raise ValueError(f"drift fault: `limit` = {self.limit} must be > 0 (a magnitude)")
        _check_window(self.start, self.end, self.closed)

    def values(self, t):
        elapsed = np.clip(t, self.start, self.end) - self.start
        grown = np.clip(self.rate * elapsed, -self.limit, self.limit)
        active = (t >= self.start) if self.closed == "left" else (t > self.start)
        if self.reset_at_end:
            active = _window(t, self.start, self.end, self.closed)
        return np.where(active, grown, 0.0)

    def to_spec(self):
        return {"type": "drift", "rate": self.rate, "start": self.start, "end": self.end,
                "limit": self.limit, "reset_at_end": self.reset_at_end, "closed": self.closed}


@dataclass(frozen=True)
class Segment:
    """One piece of a :class:`Piecewise` profile: ``profile`` on ``start..end``."""

    start: float
    end: float
    profile: FaultProfile
    closed: str = "left"

    def __post_init__(self):
        _check_window(self.start, self.end, self.closed)
        if not isinstance(self.profile, FaultProfile):
            raise ValueError("piecewise segment: `profile` must be a FaultProfile")


@dataclass(frozen=True)
class Piecewise(FaultProfile):
    """Piecewise-defined profile: in each segment's window, that segment's profile (evaluated
    at absolute time); zero outside every segment.  Windows must not overlap."""

    segments: tuple[Segment, ...]

    def __post_init__(self):
        segs = tuple(self.segments)
        if not segs:
            raise ValueError("piecewise fault: `segments` must not be empty")
        ordered = sorted(segs, key=lambda s: s.start)
        for a, b in zip(ordered, ordered[1:]):
            if b.start < a.end:
                raise ValueError(f"piecewise fault: segments [{a.start}, {a.end}] and "
                                 f"[{b.start}, {b.end}] overlap")
        object.__setattr__(self, "segments", tuple(ordered))

    def values(self, t):
        out = np.zeros_like(t)
        for seg in self.segments:
            inside = _window(t, seg.start, seg.end, seg.closed)
            if inside.any():
                out[inside] = seg.profile.values(t[inside])
        return out

    def to_spec(self):
        return {"type": "piecewise", "segments": [
            {"start": s.start, "end": s.end, "closed": s.closed, "profile": s.profile.to_spec()}
            for s in self.segments]}


@dataclass(frozen=True)
class SumProfile(FaultProfile):
    """Sum of profiles (e.g. a bias plus a drift)."""

    terms: tuple[FaultProfile, ...]

    def values(self, t):
        out = np.zeros_like(t)
        for term in self.terms:
            out = out + term.values(t)
        return out

    def to_spec(self):
        return [term.to_spec() for term in self.terms]


@dataclass(frozen=True)
class Constant(FaultProfile):
    """``value`` at all times (used inside :class:`Piecewise` segments)."""

    value: float

    def __post_init__(self):
        _check_finite("value", self.value)

    def values(self, t):
        return np.full_like(t, self.value)

    def to_spec(self):
        return {"type": "constant", "value": self.value}


__all__.append("Constant")

_BUILDERS: dict[str, tuple[type, frozenset[str]]] = {
    "zero": (Zero, frozenset()),
    "constant": (Constant, frozenset({"value"})),
    "step": (Step, frozenset({"amplitude", "start", "end", "closed"})),
    "ramp": (Ramp, frozenset({"slope", "start", "end", "offset", "hold", "closed"})),
    "sinusoid": (Sinusoid, frozenset({"amplitude", "frequency_hz", "angular_frequency", "phase",
                                      "start", "end", "offset", "time_origin", "closed"})),
    "intermittent": (Intermittent, frozenset({"amplitude", "period", "duty", "start", "end", "closed"})),
    "drift": (Drift, frozenset({"rate", "start", "end", "limit", "reset_at_end", "closed"})),
}


def _number_or_inf(value):
    # YAML has .inf, but parameters files written by hand often say "inf"
    if isinstance(value, str) and value.strip().lower() in ("inf", "+inf", ".inf", "infinity"):
        return math.inf
    if isinstance(value, str) and value.strip().lower() in ("-inf", "-.inf", "-infinity"):
        return -math.inf
    return value


def profile_from_spec(spec: Any, *, where: str = "fault") -> FaultProfile:
    """Build a profile from plain data.

    ``spec`` is a mapping with ``type`` (zero, constant, step, ramp, sinusoid, intermittent,
    drift, piecewise) and that type's fields, or a list of such mappings (their sum).
    ``where`` names the spec's place in error messages.
    """
    if isinstance(spec, FaultProfile):
        return spec
    if isinstance(spec, (list, tuple)):
        if not spec:
            return Zero()
        parts = [profile_from_spec(s, where=f"{where}[{i}]") for i, s in enumerate(spec)]
        total = parts[0]
        for p in parts[1:]:
            total = total + p
        return total
    if not isinstance(spec, Mapping):
        raise ValueError(f"{where}: expected a mapping with `type` or a list of them, got {spec!r}")
    kind = spec.get("type")
    if kind == "piecewise":
        unknown = set(spec) - {"type", "segments"}
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {sorted(unknown)} for type 'piecewise'")
        segments = []
        for i, seg in enumerate(spec.get("segments") or []):
            if not isinstance(seg, Mapping) or "profile" not in seg:
                raise ValueError(f"{where}.segments[{i}]: expected start, end and profile")
            segments.append(Segment(_number_or_inf(seg.get("start", -math.inf)),
                                    _number_or_inf(seg.get("end", math.inf)),
                                    profile_from_spec(seg["profile"], where=f"{where}.segments[{i}].profile"),
                                    seg.get("closed", "left")))
        return Piecewise(tuple(segments))
    if kind not in _BUILDERS:
        raise ValueError(f"{where}: `type` = {kind!r}: must be one of "
                         f"{sorted(list(_BUILDERS) + ['piecewise'])}")
    cls, allowed = _BUILDERS[kind]
    unknown = set(spec) - allowed - {"type"}
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)} for type {kind!r}; "
                         f"allowed: {sorted(allowed)}")
    kwargs = {k: _number_or_inf(v) for k, v in spec.items() if k != "type"}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class FaultScenario:
    """Named channels → fault profiles; channels without a profile are fault-free."""

    channels: tuple[str, ...]
    profiles: Mapping[str, FaultProfile] = field(default_factory=dict)

    def __post_init__(self):
        unknown = set(self.profiles) - set(self.channels)
        if unknown:
            raise ValueError(f"fault scenario: unknown channel(s) {sorted(unknown)}; "
                             f"channels are {list(self.channels)}")

    def evaluate(self, t) -> np.ndarray:
        """Fault values, shape ``(len(t), len(channels))``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.size, len(self.channels)))
        for j, name in enumerate(self.channels):
            prof = self.profiles.get(name)
            if prof is not None:
                out[:, j] = prof(t)
        return out

    def __call__(self, t: float) -> np.ndarray:
        return self.evaluate(np.array([t]))[0]

    def to_spec(self) -> dict:
        return {name: prof.to_spec() for name, prof in self.profiles.items()}


def scenario_from_spec(spec: Mapping[str, Any] | None, channels: Sequence[str], *,
                       where: str = "faults") -> FaultScenario:
    """Build a :class:`FaultScenario` from ``{channel: profile spec}`` (``None`` → no faults)."""
    channels = tuple(channels)
    if spec is None:
        return FaultScenario(channels, {})
    if not isinstance(spec, Mapping):
        raise ValueError(f"{where}: expected a mapping channel → profile, got {type(spec).__name__}")
    profiles: dict[str, FaultProfile] = {}
    for name, prof in spec.items():
        if name not in channels:
            raise ValueError(f"{where}: unknown channel {name!r}; channels are {list(channels)}")
        profiles[name] = profile_from_spec(prof, where=f"{where}.{name}")
    return FaultScenario(channels, profiles)

