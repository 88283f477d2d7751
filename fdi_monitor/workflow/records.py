"""Signals named ``TOPIC.FIELD`` and fault-free records read from bags, on one time base.

A *signal* is a topic and a field path inside its messages
(``/im/measurement.vector.x``: topic ``/im/measurement``, field ``vector.x``; a topic name
never contains a dot, so the first dot after the topic separates them).  A *record* is one
bag's inputs ``u`` (K, m) and outputs ``y`` (K, p) sampled on a common time base ``t``.

Alignment (:func:`align`): the time base is the header stamps of the first output topic.
Every other topic whose stamps are the same is taken sample for sample (the usual case: a
drive publishes its measurements and inputs with one stamp).  A topic at another rate or
with other stamps is resampled onto the base: **inputs by zero-order hold** (the value of
the latest message stamped at or before ``t``: a drive holds its command between updates,
and this never looks into the future) and **outputs by linear interpolation** between the
two neighbouring stamps.  Base samples before every topic has started, or after one has
ended, are dropped.  Duplicate stamps keep the first message (counted in ``notes``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from fdi_monitor.bag import BagError, TopicColumns, read_topic_columns

__all__ = ["Signal", "parse_signal", "Record", "RecordError", "align", "read_record", "signals_from_spec"]


class RecordError(ValueError):
    """A bag cannot give a usable record (the message names the bag and what is missing)."""


@dataclass(frozen=True)
class Signal:
    """One numeric field of one topic, with the name and unit the model will carry."""

    topic: str
    field: str
    name: str = ""
    unit: str = ""

    @property
    def label(self) -> str:
        return self.name or f"{self.topic}.{self.field}"

    def to_dict(self) -> dict:
        return {"topic": self.topic, "field": self.field, "name": self.label, "unit": self.unit}


def parse_signal(text: str | Mapping, name: str = "", unit: str = "") -> Signal:
    """``"TOPIC.FIELD"`` (or ``{topic, field, name, unit}``) → :class:`Signal`.

    Raises ``ValueError`` naming the text when it has no topic or no field.
    """
    if isinstance(text, Mapping):
        unknown = set(text) - {"topic", "field", "name", "unit"}
        if unknown or "topic" not in text or "field" not in text:
            raise ValueError(f"signal {dict(text)!r}: expected keys topic, field (and optional name, unit)")
        return Signal(str(text["topic"]), str(text["field"]), str(text.get("name", name) or ""),
                      str(text.get("unit", unit) or ""))
    text = str(text).strip()
    if "." not in text:
        raise ValueError(f"signal {text!r}: expected TOPIC.FIELD, e.g. /im/measurement.vector.x")
    topic, fld = text.split(".", 1)
    if not topic or not fld:
        raise ValueError(f"signal {text!r}: expected TOPIC.FIELD, e.g. /im/measurement.vector.x")
    return Signal(topic, fld, name, unit)


def signals_from_spec(items: Sequence, names: Sequence[str] = (), units: Sequence[str] = ()) -> list[Signal]:
    """A list of ``TOPIC.FIELD`` strings or mappings, with optional names and units."""
    out = []
    for i, it in enumerate(items):
        out.append(parse_signal(it, names[i] if i < len(names) else "", units[i] if i < len(units) else ""))
    return out


@dataclass
class Record:
    """One bag's aligned data: ``t`` (K,) s from the first stamp, ``u`` (K, m), ``y`` (K, p),
    the absolute first stamp ``t0_ns``, the sample time, and what alignment did (``notes``)."""

    bag: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    t0_ns: int
    sample_time: float
    notes: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(len(self.t) * self.sample_time)

    def slice(self, start: int, stop: int) -> "Record":
        return Record(self.bag, self.t[start:stop] - self.t[start], self.u[start:stop], self.y[start:stop],
                      int(self.t0_ns + round(self.t[start] * 1e9)), self.sample_time,
                      dict(self.notes, sliced=[int(start), int(stop)]))


def _dedupe(cols: TopicColumns) -> tuple[np.ndarray, np.ndarray, int]:
    order = np.argsort(cols.stamp_ns, kind="stable")
    s = cols.stamp_ns[order]
    v = cols.values[order]
    keep = np.ones(len(s), dtype=bool)
    keep[1:] = s[1:] != s[:-1]
    return s[keep], v[keep], int((~keep).sum())


def align(bag: str, inputs: Sequence[tuple[Signal, TopicColumns]], outputs: Sequence[tuple[Signal, TopicColumns]],
          ) -> Record:
    """Align per-topic columns on the first output topic's stamps (module docstring)."""
    base_s, _, dups = _dedupe(outputs[0][1])
    notes: dict = {"time_base": outputs[0][0].topic, "duplicate_stamps": dups, "resampled": {}}
    lo, hi = base_s[0], base_s[-1]
    prepared = []
    for role, pairs in (("input", inputs), ("output", outputs)):
        for sig, cols in pairs:
            s, v, d = _dedupe(cols)
            lo, hi = max(lo, s[0]), min(hi, s[-1])
            prepared.append((role, sig, s, v))
    base = base_s[(base_s >= lo) & (base_s <= hi)]
    if base.size < 2:
        raise RecordError(f"bag {bag}: the topics {sorted({p[1].topic for p in prepared})} do not overlap in time")
    cols_u, cols_y = [], []
    for role, sig, s, v in prepared:
        inside = (s >= lo) & (s <= hi)
        if np.array_equal(s[inside], base):
            col = v[inside, 0]
        elif role == "input":
            idx = np.searchsorted(s, base, side="right") - 1
            col = v[idx, 0]
            notes["resampled"][sig.label] = "zero-order hold"
        else:
            col = np.interp(base.astype(float), s.astype(float), v[:, 0])
            notes["resampled"][sig.label] = "linear interpolation"
        (cols_u if role == "input" else cols_y).append(col)
    dt = np.diff(base) * 1e-9
    ts = float(np.median(dt))
    gaps = int(np.sum(dt > 1.5 * ts))
    notes.update({"samples": int(base.size), "gaps": gaps, "max_step_s": float(dt.max()),
                  "jitter_s": float(np.abs(dt - ts).max())})
    t = (base - base[0]) * 1e-9
    return Record(str(bag), t, np.column_stack(cols_u), np.column_stack(cols_y), int(base[0]), ts, notes)


def read_record(bag: str | Path, inputs: Sequence[Signal], outputs: Sequence[Signal]) -> Record:
    """Read the mapped fields of ``bag`` (one :func:`read_columns` call per topic) and align
    them (:func:`align`).

    Raises
    ------
    RecordError
        A topic is missing, a field is not numeric, or the topics do not overlap.
    """
    if not inputs or not outputs:
        raise RecordError("at least one input and one output signal are needed")
    by_topic: dict[str, list[str]] = {}
    for sig in list(inputs) + list(outputs):
        by_topic.setdefault(sig.topic, [])
        if sig.field not in by_topic[sig.topic]:
            by_topic[sig.topic].append(sig.field)
    try:
        cols = read_topic_columns(bag, by_topic)    # one pass over the bag for every topic
    except BagError as exc:
        raise RecordError(str(exc)) from None
    except OSError as exc:
        raise RecordError(f"bag {bag}: cannot read ({exc})") from None

    def one(sig: Signal) -> TopicColumns:
        c = cols[sig.topic]
        j = by_topic[sig.topic].index(sig.field)
        return TopicColumns(c.topic, c.type_name, (sig.field,), c.stamp_ns, c.log_time_ns,
                            c.values[:, j:j + 1], c.truncated)

    return align(str(bag), [(s, one(s)) for s in inputs], [(s, one(s)) for s in outputs])
