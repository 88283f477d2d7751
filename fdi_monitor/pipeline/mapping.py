"""Message ↔ vector mapping: field paths, unit conversion, the checks on one message.

A node sees messages; the monitor sees ``(t, u, y)`` vectors in the *model's* units.  This
module is the one place that turns one into the other:

* a **field path** (``"position[2]"``, ``"angular_velocity.x"``, ``"wrench.torque.z"``) names one
  float inside a message; :func:`compile_path` turns it into a fast getter and
  :func:`set_path` writes through the same syntax (used by the simulators);
* a **unit conversion** from the topic's unit (SI, REP 103) to the model's unit
  (e.g. a speed that is rad/s on the topic and rpm in the model, factor 60/2π);
* a :class:`StreamMapping` extracts the mapped fields of one message into a vector, and
  reports *why* it could not (missing field, short array, not a number) instead of raising,
  so the observer can count and report bad input (docs/reliability.md).

Stamps are kept as integer nanoseconds (``sec·10⁹ + nanosec``) so that ordering, duplicate
and gap checks are exact; they become float seconds only at the monitor's door.

No ROS or DDS import here: messages are duck-typed objects with attributes.
"""
from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

__all__ = [
    "FieldError", "compile_path", "set_path", "unit_factor", "StreamMapping", "stamp_ns",
    "ns_to_sec", "sec_to_stamp", "RPM_PER_RAD_S",
]

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
"""Multiply a speed in rad/s by this to get rpm."""

_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


class FieldError(ValueError):
    """A field path is malformed, or a message lacks the field it names."""


@functools.lru_cache(maxsize=256)
def _parse(path: str) -> tuple[tuple[str, int | str], ...]:
    if not isinstance(path, str) or not path.strip():
        raise FieldError(f"field path {path!r}: expected a non-empty string like 'position[0]'")
    steps: list[tuple[str, int | str]] = []
    for part in path.strip().split("."):
        m = _TOKEN.fullmatch(part)
        if not m:
            raise FieldError(f"field path {path!r}: bad component {part!r} "
                             "(expected name or name[index])")
        steps.append(("attr", m.group(1)))
        for idx in re.findall(r"\[(\d+)\]", m.group(2)):
            steps.append(("index", int(idx)))
    return tuple(steps)


def compile_path(path: str) -> Callable[[Any], Any]:
    """Return ``get(msg)`` for a field path; ``get`` raises :class:`FieldError` when the
    message has no such attribute or the array is too short (the caller counts it)."""
    steps = _parse(path)

    def get(msg: Any) -> Any:
        obj = msg
        for kind, key in steps:
            if kind == "attr":
                try:
                    obj = getattr(obj, key)  # type: ignore[arg-type]
                except AttributeError:
                    raise FieldError(f"message {type(msg).__name__} has no field {key!r} "
                                     f"(path {path!r})") from None
            else:
                try:
                    obj = obj[key]
                except (IndexError, TypeError):
                    try:
                        length = len(obj)
                    except TypeError:
                        length = "no"
                    raise FieldError(f"field {path!r}: index {key} out of range "
                                     f"(array has {length} elements)") from None
        return obj

    get.path = path  # type: ignore[attr-defined]
    return get


def set_path(msg: Any, path: str, value: float) -> None:
    """Write ``value`` at ``path`` in ``msg``; list fields grow with zeros to reach the index
    (simulators fill e.g. ``position[3]`` of a fresh message)."""
    steps = _parse(path)
    obj = msg
    for i, (kind, key) in enumerate(steps):
        last = i == len(steps) - 1
        if kind == "attr":
            if last:
                setattr(obj, key, value)  # type: ignore[arg-type]
                return
            nxt = getattr(obj, key)  # type: ignore[arg-type]
            if steps[i + 1][0] == "index" and not isinstance(nxt, list):
                nxt = list(nxt)
                setattr(obj, key, nxt)  # type: ignore[arg-type]
            obj = nxt
        else:
            while len(obj) <= key:  # type: ignore[operator]
                obj.append(0.0)
            if last:
                obj[key] = value
                return
            obj = obj[key]


# Conversion factors *to* the SI base of each quantity; a topic→model factor is the ratio.
_UNITS: dict[str, tuple[str, float]] = {
    "rad/s": ("angular_velocity", 1.0),
    "rpm": ("angular_velocity", 1.0 / RPM_PER_RAD_S),
    "deg/s": ("angular_velocity", math.pi / 180.0),
    "a": ("current", 1.0),
    "ma": ("current", 1e-3),
    "hz": ("frequency", 1.0),
    "n·m": ("torque", 1.0), "n.m": ("torque", 1.0), "nm": ("torque", 1.0), "n m": ("torque", 1.0),
    "n*m": ("torque", 1.0),
    "v": ("voltage", 1.0),
    "rad": ("angle", 1.0),
    "1": ("dimensionless", 1.0), "": ("dimensionless", 1.0), "-": ("dimensionless", 1.0),
}


def unit_factor(topic_unit: str, model_unit: str) -> float:
    """Factor ``k`` with ``model_value = k · topic_value``.

    ``unit_factor('rad/s', 'rpm') == 60/2π``.  Raises ``ValueError`` naming both units when
    they are unknown or measure different quantities (rpm vs A).
    """
    a = _UNITS.get(str(topic_unit).strip().lower())
    b = _UNITS.get(str(model_unit).strip().lower())
    if a is None or b is None:
        bad = topic_unit if a is None else model_unit
        raise ValueError(f"unit {bad!r}: unknown; known units are "
                         f"{sorted(k for k in _UNITS if k)}")
    if a[0] != b[0]:
        raise ValueError(f"units {topic_unit!r} ({a[0]}) and {model_unit!r} ({b[0]}) measure "
                         "different quantities")
    return a[1] / b[1]


def stamp_ns(header_stamp: Any) -> int:
    """``builtin_interfaces/Time`` → integer nanoseconds."""
    return int(header_stamp.sec) * 1_000_000_000 + int(header_stamp.nanosec)


def ns_to_sec(ns: int) -> float:
    return ns * 1e-9


def sec_to_stamp(t: float) -> tuple[int, int]:
    """Seconds → ``(sec, nanosec)`` rounded to the nearest nanosecond (no float drift:
    simulators pass ``k·T_s`` computed in integer nanoseconds where they can)."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


@dataclass
class Extracted:
    """Result of :meth:`StreamMapping.extract`: values in model units, or a reason."""

    values: np.ndarray | None
    problem: str | None = None          # "wrong_length", "missing_field", "not_a_number"
    detail: str = ""
    bad_channels: tuple[int, ...] = ()  # indices whose values are not finite (values kept)


class StreamMapping:
    """Map ``len(fields)`` message fields to a vector in model units.

    Parameters
    ----------
    fields : sequence of str
        Field paths, one per vector entry (e.g. ``["position[0]", "position[1]"]``).
    topic_units, model_units : sequence of str
        Unit of each entry on the topic (SI) and in the model; ``scales`` overrides them.
    scales : sequence of float, optional
        Explicit factors ``model = scale · topic`` (e.g. when the model uses a unit this
        module does not know).
    names : sequence of str, optional
        Entry names used in messages (default ``fields``).
    """

    def __init__(self, fields: Sequence[str], topic_units: Sequence[str] | None = None,
                 model_units: Sequence[str] | None = None, scales: Sequence[float] | None = None,
                 names: Sequence[str] | None = None):
        fields = list(fields)
        if not fields:
            raise ValueError("StreamMapping: `fields` must name at least one field")
        self.fields = tuple(fields)
        self._getters = [compile_path(f) for f in fields]
        n = len(fields)
        self.names = tuple(names) if names is not None else self.fields
        if len(self.names) != n:
            raise ValueError(f"StreamMapping: `names` has {len(self.names)} entries, "
                             f"expected {n} (one per field)")
        if scales is not None and len(scales) > 0:
            if len(scales) != n:
                raise ValueError(f"StreamMapping: `scales` has {len(scales)} entries, expected {n}")
            self.scales = np.array([float(s) for s in scales])
            if not np.all(np.isfinite(self.scales)) or np.any(self.scales == 0):
                raise ValueError(f"StreamMapping: `scales` = {list(scales)}: must be finite and non-zero")
        else:
            topic_units = list(topic_units) if topic_units is not None else [""] * n
            model_units = list(model_units) if model_units is not None else list(topic_units)
            if len(topic_units) != n or len(model_units) != n:
                raise ValueError(f"StreamMapping: `topic_units` ({len(topic_units)}) and "
                                 f"`model_units` ({len(model_units)}) must have {n} entries")
            self.scales = np.array([unit_factor(a, b) for a, b in zip(topic_units, model_units)])
        # exact unit factors are 1.0 for most entries; skip the multiply for them
        self._identity = bool(np.all(self.scales == 1.0))

    def __len__(self) -> int:
        return len(self.fields)

    def extract(self, msg: Any) -> Extracted:
        """Values of the mapped fields in model units; never raises on bad messages."""
        out = np.empty(len(self._getters))
        for i, get in enumerate(self._getters):
            try:
                v = get(msg)
            except FieldError as exc:
                kind = "wrong_length" if "out of range" in str(exc) else "missing_field"
                return Extracted(None, kind, str(exc))
            try:
                out[i] = float(v)
            except (TypeError, ValueError):
                return Extracted(None, "not_a_number", f"field {self.fields[i]!r} = {v!r} is not a number")
        return self.convert(out)

    def convert(self, topic_values: Any) -> Extracted:
        """Values already read from a message (topic units, one per field) → model units,
        with the finiteness check of :meth:`extract` (the replay reads columns of a bag).

        Parameters
        ----------
        topic_values : array_like
            ``len(self)`` numbers in topic units.

        Returns
        -------
        Extracted
            ``problem`` is ``"non_finite"`` (values kept, ``bad_channels`` set) when an entry
            is NaN or infinite after the conversion.
        """
        out = np.array(topic_values, dtype=float).reshape(-1)
        if out.shape[0] != len(self._getters):
            return Extracted(None, "wrong_length", f"{out.shape[0]} values for {len(self._getters)} fields")
        if not self._identity:
            out *= self.scales
        finite = np.isfinite(out)
        if not finite.all():
            bad = tuple(int(i) for i in np.flatnonzero(~finite))
            return Extracted(out, "non_finite",
                             "non-finite value in " + ", ".join(self.names[i] for i in bad), bad)
        return Extracted(out)

    def to_topic(self, model_values: np.ndarray) -> np.ndarray:
        """Inverse conversion: model units → topic units."""
        return np.asarray(model_values, dtype=float) / self.scales

    def fill(self, msg: Any, topic_values: Sequence[float]) -> None:
        """Write topic-unit values into ``msg`` at the mapped fields (simulators)."""
        for path, v in zip(self.fields, topic_values):
            set_path(msg, path, float(v))
