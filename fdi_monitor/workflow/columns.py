"""Columns of one topic of a bag: stamps and chosen numeric fields as arrays.

``read_columns(bag, topic, fields) -> TopicColumns`` is the one call through which the
workflow reads bags.  When :mod:`fdi_monitor.bag.columns` provides it, that implementation is
used; otherwise the adapter here, with the same signature, reads the messages with
:class:`fdi_monitor.bag.BagReader` and decodes them with the package's codecs (the struct
codecs of :mod:`fdi_monitor.nodes.fastcdr` for their types, else the DDS backend's message
classes), extracting each field with the observer node's field paths
(:func:`fdi_monitor.nodes.io_mapping.compile_path`).
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["TopicColumns", "ColumnsError", "read_columns", "bag_topics"]


class ColumnsError(ValueError):
    """A topic or field cannot be read as numeric columns (the message says which)."""


@dataclass(frozen=True)
class TopicColumns:
    """``stamp_ns`` (K,) header stamps (int64 ns; the log time when the type has no header),
    ``log_time_ns`` (K,) receive times, ``values`` (K, n) float64 in the order of the fields."""

    topic: str
    type_name: str
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    values: np.ndarray


def bag_topics(bag: str | Path) -> dict[str, str]:
    """``{topic: type}`` of a bag."""
    from fdi_monitor.bag import BagReader

    with BagReader(bag) as reader:
        return {name: info.type for name, info in reader.topics.items()}


def _decoder(type_name: str):
    from fdi_monitor.bag import normalize_type_name
    from fdi_monitor.nodes import fastcdr

    name = normalize_type_name(type_name)
    if name in fastcdr.FAST_TYPES:
        return lambda data: fastcdr.decode(name, data)
    from fdi_monitor.runtime.dds_msgs import get_message_class

    try:
        cls = get_message_class(name)
    except (KeyError, ValueError, AttributeError) as exc:
        raise ColumnsError(f"message type {type_name!r}: no decoder in this package ({exc})") from None
    return lambda data: cls.deserialize(bytes(data))


_CACHE: dict[tuple, tuple[dict, dict]] = {}


def _scan(bag: str | Path) -> tuple[dict[str, str], dict[str, list]]:
    """``({topic: type}, {topic: [(log_time_ns, cdr bytes), ...]})`` in one linear pass over the
    chunks of every file (:func:`fdi_monitor.bag.scan_mcap`, also for a torn recording); the
    last two bags are cached, since a record reads several topics of one bag."""
    from fdi_monitor.bag import scan_mcap
    from fdi_monitor.bag.reader import bag_files

    files, _ = bag_files(Path(bag))
    key = tuple((str(f.resolve()), f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    types: dict[str, str] = {}
    msgs: dict[str, list] = {}
    for f in files:
        scan = scan_mcap(f)
        for ch in scan.channels.values():
            sch = scan.schemas.get(ch.schema_id)
            types.setdefault(ch.topic, sch.name if sch else "")
            msgs.setdefault(ch.topic, [])
        for r in scan.records:
            msgs[r.topic].append((r.log_time, r.data))
    while len(_CACHE) >= 2:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (types, msgs)
    return types, msgs


def _read_columns_local(bag: str | Path, topic: str, fields: Sequence[str]) -> TopicColumns:
    from fdi_monitor.bag import normalize_type_name
    from fdi_monitor.nodes import fastcdr
    from fdi_monitor.nodes.io_mapping import FieldError, compile_path

    fields = list(fields)
    if not fields:
        raise ColumnsError(f"topic {topic}: no fields requested")
    types, msgs = _scan(bag)
    if topic not in types:
        raise ColumnsError(f"bag {bag}: no topic {topic!r} (topics: {', '.join(sorted(types)) or 'none'})")
    type_name = types[topic]
    items = msgs[topic]
    if not items:
        raise ColumnsError(f"bag {bag}: topic {topic!r} has no messages")
    decode = _decoder(type_name)
    try:
        getters = [compile_path(f) for f in fields]
    except FieldError as exc:
        raise ColumnsError(f"topic {topic}: {exc}") from None
    first = decode(items[0][1])
    for f, g in zip(fields, getters):
        try:
            v = g(first)
        except FieldError as exc:
            raise ColumnsError(f"topic {topic} ({type_name}): {exc}") from None
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ColumnsError(f"topic {topic} ({type_name}): field {f!r} is not numeric "
                               f"(got {type(v).__name__} {str(v)[:40]!r})")
    has_header = hasattr(first, "header") and hasattr(first.header, "stamp")
    logs = np.fromiter((t for t, _ in items), dtype=np.int64, count=len(items))
    name = normalize_type_name(type_name)
    idx = None
    if name in fastcdr.FAST_TYPES:
        # flat decode: (sec, nanosec, frame, doubles); a field path maps to a doubles index
        # through a probe message whose doubles are 0.5, 1.5, 2.5, ... (header fields do not)
        n_d = len(fastcdr.decode_flat(name, items[0][1])[3])
        probe = fastcdr.namespace_of(name, 0, 0, "", tuple(i + 0.5 for i in range(n_d)))
        got = [g(probe) for g in getters]
        if all(isinstance(v, float) and v % 1 == 0.5 for v in got):
            idx = [int(v) for v in got]
    if idx is not None:
        flat = fastcdr.decode_flat
        rows = [flat(name, d) for _, d in items]
        stamps = np.fromiter((r[0] * 1_000_000_000 + r[1] for r in rows), dtype=np.int64, count=len(rows))
        values = np.array([[r[3][i] for i in idx] for r in rows], dtype=float)
    else:
        objs = [decode(d) for _, d in items]
        if has_header:
            stamps = np.array([int(o.header.stamp.sec) * 1_000_000_000 + int(o.header.stamp.nanosec)
                               for o in objs], dtype=np.int64)
        else:
            stamps = logs.copy()
        values = np.array([[float(g(o)) for g in getters] for o in objs], dtype=float)
    return TopicColumns(topic, type_name, stamps, logs, values.reshape(len(items), len(fields)))


def read_columns(bag: str | Path, topic: str, fields: Sequence[str]) -> TopicColumns:
    """Stamps and numeric ``fields`` of every message of ``topic`` in ``bag`` (file order).

    Raises
    ------
    ColumnsError
        The bag has no such topic, the topic no messages, a field does not exist or is not a
        number.
    """
    try:
        from fdi_monitor.bag.columns import read_columns as shared  # type: ignore[import-not-found]
    except ImportError:
        shared = None
    if shared is not None:
        try:
            return shared(bag, topic, fields)
        except (KeyError, TypeError, ValueError) as exc:
            raise ColumnsError(str(exc)) from None
    return _read_columns_local(bag, topic, fields)

