"""Bags as columns: numeric fields of a topic read into numpy arrays, and the reverse.

The offline tools (identification, calibration, validation, replay) want a topic's numbers
as arrays, not a message object per sample.  :func:`read_columns` walks the bag's MCAP
records once (:func:`fdi_monitor.bag.reader.iter_mcap_records`, so a killed recording is
read up to its last complete chunk), collects where each message of the topic starts, and
decodes the requested fields of all messages that share a layout at once with the codec
generated from the definition stored in the bag (:mod:`fdi_monitor.bag.codec`): one
vectorised gather per field, no per-message Python.  :func:`encode_columns` is the
reverse for types without sequences: one structured array filled column by column, cut
into one CDR message per row.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .codec import CodecError, MessageCodec, codec_for, codec_for_type, \
    field_values, split_records
from .errors import BagError, BagTruncatedWarning
from .reader import (OP_CHANNEL, OP_MESSAGE, OP_SCHEMA, _U32, ScanResult, _parse_channel,
                     _parse_schema, bag_files, chunk_data, iter_mcap_records,
                     mcap_is_complete)

__all__ = ["TopicColumns", "read_columns", "read_topic_columns", "read_payloads", "encode_columns"]

_NS = 1_000_000_000
_MAX_LAYOUTS = 64          # distinct string-length layouts decoded in bulk per topic


@dataclass(frozen=True)
class TopicColumns:
    """The numeric fields of one topic of a bag, one row per message.

    Attributes
    ----------
    topic : str
    type_name : str
        ``pkg/msg/Type``.
    fields : tuple of str
        The dotted field paths, in the order of the columns of ``values``.
    stamp_ns : numpy.ndarray of int64, shape (K,)
        ``header.stamp`` in ns (the log time for types without a ``header``).
    log_time_ns : numpy.ndarray of int64, shape (K,)
        Receive time recorded in the bag.
    values : numpy.ndarray of float64, shape (K, len(fields))
        Every field cast to float64 (exact for all but 64-bit integers beyond 2**53).
    truncated : bool
        ``True`` when the bag was read up to the end of its last complete chunk.
    undecodable : dict of int to (str, bytes)
        Read with ``undecodable="report"``: row → (why, the message's CDR bytes) of every
        message that does not decode (its values are NaN, its stamp 0); empty otherwise.

    Rows are in the order the messages are stored (for the recorder: receive order).
    """

    topic: str
    type_name: str
    fields: tuple[str, ...]
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    values: np.ndarray
    truncated: bool = False
    undecodable: Mapping[int, tuple[str, bytes]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamp_ns)

    def column(self, field: str) -> np.ndarray:
        """The column of ``field`` (one of :attr:`fields`)."""
        try:
            return self.values[:, self.fields.index(field)]
        except ValueError:
            raise KeyError(f"TopicColumns of {self.topic}: field {field!r} was not read "
                           f"(read: {', '.join(self.fields)})") from None


@dataclass
class _Raw:
    """Where the messages of one topic are: per buffer (a decompressed chunk), the start
    and end of each message record's body (channel id first, CDR data from +22)."""

    schema_id: int
    pieces: list = field(default_factory=list)    # (uint8 array, starts, ends)


def _collect_indexed(path: Path, topics: set[str]):
    """The message spans of the wanted topics of a complete file, from its summary: only
    the chunks holding those topics are decompressed, and the messages are located by the
    chunk's message index records (no walk over the records).  ``None`` when the file has
    no summary with chunk and message indexes."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        try:
            summary = make_reader(fh).get_summary()
        except Exception:  # noqa: BLE001 - an unreadable summary: walk the records instead
            return None
        if summary is None or not summary.chunk_indexes or any(
                not ci.message_index_offsets for ci in summary.chunk_indexes):
            return None        # no message indexes: which chunk holds what is unknown
        fh.seek(0)
        raw_file = fh.read()
    wanted = {cid: ch for cid, ch in summary.channels.items() if ch.topic in topics}
    raw: dict[str, _Raw] = {}
    for ch in wanted.values():
        raw.setdefault(ch.topic, _Raw(ch.schema_id))
    view = memoryview(raw_file)
    for ci in summary.chunk_indexes:
        here = [cid for cid in ci.message_index_offsets if cid in wanted]
        if not here:
            continue
        start = ci.chunk_start_offset + 9
        try:
            data, _ = chunk_data(view[start:ci.chunk_start_offset + ci.chunk_length])
        except ValueError as err:
            raise BagError(f"{path}: chunk at offset {ci.chunk_start_offset}: {err}") from None
        buf = np.frombuffer(data, dtype=np.uint8)
        for cid in here:
            off = ci.message_index_offsets[cid]
            (nbytes,) = _U32.unpack_from(view, off + 11)
            entries = np.frombuffer(raw_file, dtype="<u8", count=nbytes // 8,
                                    offset=off + 15).reshape(-1, 2)
            rec = np.sort(entries[:, 1].astype(np.int64))      # storage order
            if len(rec) and (rec[-1] + 31 > len(buf) or np.any(buf[rec] != OP_MESSAGE)
                             or np.any(_gather(buf, rec, 9, np.dtype("<u2")) != cid)):
                return None      # the index does not point at this channel's messages
            length = _gather(buf, rec, 1, np.dtype("<u8")).astype(np.int64)
            raw[wanted[cid].topic].pieces.append((buf, rec + 9, rec + 9 + length))
    return raw, dict(summary.schemas), ScanResult(complete=True)


def _collect(path: Path, topics: set[str]) -> tuple[dict[str, _Raw], dict, ScanResult]:
    """The message spans of each wanted topic: from the indexes of a complete file, else
    by one walk over the records (a killed recording)."""
    if mcap_is_complete(path):
        found = _collect_indexed(path, topics)
        if found is not None:
            return found
    res = ScanResult()
    schemas: dict = {}
    raw: dict[str, _Raw] = {}
    by_channel: dict[int, tuple] = {}
    current: dict[int, tuple] = {}      # channel -> (buffer, starts, ends) being filled
    last = None
    for op, buf, s, e in iter_mcap_records(path, res):
        if op == OP_MESSAGE:
            cid = buf[s] | (buf[s + 1] << 8)
            if cid in by_channel:
                if buf is not last:
                    _close_pieces(current, by_channel)
                    last = buf
                piece = current.get(cid)
                if piece is None:
                    piece = current[cid] = (buf, [], [])
                piece[1].append(s)
                piece[2].append(e)
        elif op == OP_CHANNEL:
            ch = _parse_channel(buf[s:e])
            if ch.topic in topics:
                entry = raw.get(ch.topic)
                if entry is None:
                    entry = raw[ch.topic] = _Raw(ch.schema_id)
                by_channel[ch.id] = entry
        elif op == OP_SCHEMA:
            sch = _parse_schema(buf[s:e])
            schemas[sch.id] = sch
    _close_pieces(current, by_channel)
    return raw, schemas, res


def _close_pieces(current: dict, by_channel: dict) -> None:
    for cid, (buf, starts, ends) in current.items():
        by_channel[cid].pieces.append((np.frombuffer(buf, dtype=np.uint8),
                                       np.asarray(starts, dtype=np.int64),
                                       np.asarray(ends, dtype=np.int64)))
    current.clear()


def _rows(big: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """The ``size`` bytes at each of ``starts`` in ``big``, as a ``(K, size)`` array (one
    row copy each, through a sliding-window view: no per-byte index array)."""
    return np.lib.stride_tricks.sliding_window_view(big, size)[starts]


def _gather(big: np.ndarray, starts: np.ndarray, offset: int, dtype: np.dtype) -> np.ndarray:
    """``dtype`` values at ``starts + offset`` of the byte array ``big``."""
    return _rows(big, starts + offset, dtype.itemsize).view(dtype).reshape(len(starts))


def _decode_bulk(codec: MessageCodec, big: np.ndarray, starts: np.ndarray,
                 lengths: np.ndarray, paths: Sequence[str],
                 bad: dict[int, str] | None = None) -> tuple[dict, np.ndarray]:
    """Decode ``paths`` of the messages at ``starts`` layout by layout.

    Each round takes the first message not decoded yet, generates the layout it follows
    and decodes every message that follows the same layout (the first one always does).
    Returns the columns (NaN where not decoded) and a mask of the messages left for the
    per-message decoder: none in the common case; all when a field lies behind a sequence;
    the rest after ``_MAX_LAYOUTS`` layouts.

    A message that does not decode raises :class:`BagError`, or, when ``bad`` is given, is
    entered there (index → reason) and left NaN; so is one whose strings are not UTF-8
    (what a typed message class refuses).
    """
    k = len(starts)
    out = {p: np.full(k, np.nan) for p in paths}
    todo = np.ones(k, dtype=bool)          # not decoded yet
    layouts = 0
    while layouts < _MAX_LAYOUTS:
        left = np.flatnonzero(todo)
        if not len(left):
            break
        first = int(left[0])
        s0 = int(starts[first])
        try:
            lay = codec.layout_of(memoryview(big[s0:s0 + int(lengths[first])]))
            if lengths[first] < lay.size:
                raise CodecError(f"message of {lengths[first]} bytes, its fields need "
                                 f"{lay.size}")
        except CodecError as err:
            if bad is None:
                raise BagError(f"{codec.type_name}: message {first} does not decode ({err})") \
                    from None
            bad[first] = str(err)
            todo[first] = False
            continue
        layouts += 1
        if any(p not in lay.dtype.names for p in paths):
            break                          # a field lies behind a sequence: per message
        cand = left[lengths[left] >= lay.size]
        records = _rows(big, starts[cand], lay.size).view(lay.dtype).reshape(len(cand))
        ok = lay.matches(records)
        rows = cand[ok]
        records = records[ok]
        if bad is not None:
            for path, n in lay.strings:
                if n <= 1:
                    continue
                text = records[f"{path}.__bytes"]
                values = text[:1] if len(text) and (text == text[0]).all() else np.unique(text)
                for value in values:
                    try:
                        bytes(value).decode("utf-8")
                    except UnicodeDecodeError as err:
                        for i in rows[text == value]:
                            bad[int(i)] = f"string {path} is not UTF-8 ({err})"
                        todo[rows[text == value]] = False
                keep = ~np.isin(rows, np.fromiter(bad, np.int64, len(bad)))
                rows, records = rows[keep], records[keep]
        for p in paths:
            out[p][rows] = records[p]
        todo[rows] = False
    return out, todo


def read_topic_columns(bag: str | os.PathLike, fields: Mapping[str, Sequence[str]], *,
                       undecodable: str = "raise") -> dict[str, TopicColumns]:
    """Read several topics of ``bag`` in one pass: ``{topic: [field, ...]}`` →
    ``{topic: TopicColumns}``.  See :func:`read_columns`."""
    if undecodable not in ("raise", "report"):
        raise ValueError(f"read_topic_columns `undecodable` = {undecodable!r}: expected "
                         f"'raise' or 'report'")
    path = Path(bag)
    wanted = {t: tuple(f) for t, f in fields.items()}
    files, _ = bag_files(path)
    per_topic: dict[str, list] = {t: [] for t in wanted}
    known: dict[str, str] = {}
    truncated_files: list[str] = []
    for f in files:
        raw, schemas, res = _collect(f, set(wanted))
        if not res.complete:
            truncated_files.append(f"{f.name}: {res.stop_reason}")
        for topic, entry in raw.items():
            sch = schemas.get(entry.schema_id)
            if sch is None:
                raise BagError(f"bag {path}: topic {topic} has no schema record, its messages "
                               f"cannot be decoded")
            known[topic] = sch.name
            per_topic[topic].append((sch, entry))
    missing = [t for t in wanted if t not in known]
    if missing:
        avail = _topic_list(files)
        raise BagError(f"bag {path}: no topic {missing[0]} (topics: {', '.join(avail) or 'none'})")
    out: dict[str, TopicColumns] = {}
    for topic, paths in wanted.items():
        out[topic] = _decode_topic(path, topic, paths, per_topic[topic], bool(truncated_files),
                                   undecodable == "report")
    if truncated_files:
        parts = ", ".join(f"{t}: {len(c)} messages" for t, c in out.items())
        span = max((float(c.log_time_ns[-1] - c.log_time_ns[0]) / _NS
                    for c in out.values() if len(c)), default=0.0)
        warnings.warn(f"bag {path} is truncated (a killed recording): read up to the last "
                      f"complete chunk, {parts} over {span:.3f} s; run `fdi-monitor "
                      f"bag-recover {path}` to make it a complete bag", BagTruncatedWarning,
                      stacklevel=3)
    return out


def _topic_list(files: list[Path]) -> list[str]:
    from .reader import BagReader

    topics: set[str] = set()
    for f in files:
        topics.update(BagReader(f).topics)
    return sorted(topics)


def _decode_topic(bag: Path, topic: str, paths: tuple[str, ...], parts: list,
                  truncated: bool, report_undecodable: bool = False) -> TopicColumns:
    if not parts:
        raise BagError(f"bag {bag}: no topic {topic}")
    sch = parts[0][0]
    definition = sch.data.decode("utf-8", errors="replace")
    try:
        codec = codec_for(sch.name, definition)
    except CodecError as err:
        raise BagError(f"bag {bag}, topic {topic}: {err}") from None
    numeric = codec.numeric_fields()
    for p in paths:
        if p not in numeric:
            raise BagError(f"bag {bag}, topic {topic} [{codec.type_name}]: field {p!r} "
                           f"{_why_not(codec, p)} (numeric fields: {', '.join(numeric)})")
    header = codec.has_header()
    stamp_paths = ("header.stamp.sec", "header.stamp.nanosec") if header else ()
    all_paths = tuple(dict.fromkeys(paths + stamp_paths))
    cols: dict[str, list] = {p: [] for p in all_paths}
    logs: list[np.ndarray] = []
    undecodable: dict[int, tuple[str, bytes]] = {}
    offset = 0
    for _sch, entry in parts:
        if not entry.pieces:
            continue
        if len(entry.pieces) == 1:
            big, body, ends = entry.pieces[0]
        else:
            base = np.cumsum([0] + [len(p[0]) for p in entry.pieces[:-1]])
            big = np.concatenate([p[0] for p in entry.pieces])
            body = np.concatenate([p[1] + b for p, b in zip(entry.pieces, base)])
            ends = np.concatenate([p[2] + b for p, b in zip(entry.pieces, base)])
        logs.append(_gather(big, body, 6, np.dtype("<u8")).astype(np.int64))
        starts = body + 22
        lengths = ends - starts
        bad: dict[int, str] | None = {} if report_undecodable else None
        decoded, todo = _decode_bulk(codec, big, starts, lengths, all_paths, bad)
        for i in np.flatnonzero(todo):
            s = int(starts[i])
            try:
                msg = codec.decode(memoryview(big[s:s + int(lengths[i])]))
            except CodecError as err:
                if bad is None:
                    raise
                bad[int(i)] = str(err)
                continue
            for p in all_paths:
                decoded[p][i] = float(field_values(msg, p))
        for i, why in sorted((bad or {}).items()):
            s = int(starts[i])
            undecodable[offset + i] = (why, bytes(big[s:s + int(lengths[i])]))
        offset += len(starts)
        for p in all_paths:
            cols[p].append(decoded[p])
    log_time = np.concatenate(logs) if logs else np.zeros(0, np.int64)
    merged = {p: (np.concatenate(v) if v else np.zeros(0)) for p, v in cols.items()}
    if header:
        sec, nsec = merged["header.stamp.sec"], merged["header.stamp.nanosec"]
        if undecodable:
            rows = np.fromiter(undecodable, np.int64, len(undecodable))
            sec[rows] = nsec[rows] = 0      # no stamp (NaN does not cast to int)
        stamp = sec.astype(np.int64) * _NS + nsec.astype(np.int64)
    else:
        stamp = log_time.copy()
    values = np.column_stack([merged[p] for p in paths]) if paths else \
        np.zeros((len(log_time), 0))
    return TopicColumns(topic, codec.type_name, paths, stamp, log_time,
                        np.ascontiguousarray(values, dtype=np.float64), truncated, undecodable)


def _why_not(codec: MessageCodec, path: str) -> str:
    """Why ``path`` is not a numeric field of the codec's type (for the error message)."""
    typename = codec.type_name
    parts = path.split(".")
    for i, part in enumerate(parts):
        fields = dict(codec.fielddefs.get(typename, ((), ()))[1])
        if part.isdigit():
            return "does not exist"
        if part not in fields:
            return "does not exist"
        node, payload = int(fields[part][0]), fields[part][1]
        last = i == len(parts) - 1
        if node == 4:
            return "is a sequence (or lies inside one): not a column"
        if node == 1:
            return "is not numeric" if last or payload[0] not in ("string",) else \
                "does not exist"
        if node == 2:
            if last:
                return "is a message, not a number (name one of its fields)"
            typename = payload
        if node == 3:
            if last:
                return "is an array (name an element, e.g. {path}.0)".format(path=path)
            return "does not exist"
    return "does not exist"


def read_columns(bag: str | os.PathLike, topic: str, fields: Sequence[str], *,
                 undecodable: str = "raise") -> TopicColumns:
    """The numeric ``fields`` of every message of ``topic`` in ``bag``, as columns.

    Parameters
    ----------
    bag : str or Path
        Bag directory or ``.mcap`` file (a killed recording is read up to its last complete
        chunk, with a :class:`~fdi_monitor.bag.errors.BagTruncatedWarning`).
    topic : str
        Topic name.
    fields : sequence of str
        Dotted paths of numeric fields (``"vector.x"``, ``"angular_velocity.z"``,
        ``"orientation_covariance.4"`` for an element of a fixed array).
    undecodable : {"raise", "report"}
        What a message that does not decode does: raise :class:`BagError`, or be reported
        in :attr:`TopicColumns.undecodable` with its bytes (its row NaN, stamp 0) so that
        the caller judges it (the replay counts it as a malformed input, as the live node).

    Returns
    -------
    TopicColumns

    Raises
    ------
    BagError
        One line naming the bag, the topic and the field, for a path that is not a bag, a
        file that is not MCAP, a missing topic (the available topics are listed), or a
        field that does not exist or is not numeric (the numeric fields are listed).

    Notes
    -----
    Messages are decoded by the codec generated from the definition stored in the bag
    (:class:`~fdi_monitor.bag.codec.MessageCodec`): all messages whose layout (string
    lengths) agree are decoded in bulk; fields behind a sequence are decoded message by
    message.
    """
    fields = tuple(fields)
    if not isinstance(topic, str) or not topic:
        raise BagError(f"read_columns `topic` = {topic!r}: expected a topic name")
    return read_topic_columns(bag, {topic: fields}, undecodable=undecodable)[topic]


def read_payloads(bag: str | os.PathLike, topic: str) -> tuple[np.ndarray, list[bytes]]:
    """The log times and CDR payloads of every message of ``topic`` in ``bag``, in storage
    order, located as :func:`read_columns` locates them (chunk indexes of a complete file:
    only the chunks holding the topic are decompressed and no other record is parsed).

    For a topic whose messages are decoded one by one (a type with sequences, such as
    ``diagnostic_msgs/msg/DiagnosticArray``) among topics of many more messages.

    Raises
    ------
    BagError
        Not a bag, or no topic ``topic`` (the available topics are listed).
    """
    path = Path(bag)
    files, _ = bag_files(path)
    logs: list[np.ndarray] = []
    payloads: list[bytes] = []
    found = False
    for f in files:
        raw, _schemas, _res = _collect(f, {topic})
        entry = raw.get(topic)
        if entry is None:
            continue
        found = True
        for buf, body, ends in entry.pieces:
            logs.append(_gather(buf, body, 6, np.dtype("<u8")).astype(np.int64))
            payloads += [buf[s:e].tobytes() for s, e in zip((body + 22).tolist(), ends.tolist())]
    if not found:
        avail = _topic_list(files)
        raise BagError(f"bag {path}: no topic {topic} (topics: {', '.join(avail) or 'none'})")
    return (np.concatenate(logs) if logs else np.zeros(0, np.int64)), payloads


def encode_columns(type_name: str, frame_id: str, stamp_ns: np.ndarray, values: np.ndarray,
                   fields: Sequence[str], *, definition: str | None = None) -> list[bytes]:
    """CDR bytes (little endian, with encapsulation header) of K messages of a type without
    sequences, built column by column.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` with a ``std_msgs/msg/Header header`` first field.
    frame_id : str
        ``header.frame_id`` of every message.
    stamp_ns : array of int, shape (K,)
        ``header.stamp`` in ns.
    values : array of float, shape (K, len(fields))
        Values of ``fields`` (cast to each field's type); fields not named are 0, other
        strings empty.
    fields : sequence of str
        Dotted numeric field paths.
    definition : str, optional
        ``ros2msg`` text of the type (default: the rosbags ROS 2 Jazzy type store's).

    Returns
    -------
    list of bytes
        One CDR payload per row, equal to what the type's serialiser writes.

    Raises
    ------
    ValueError
        When the type has a sequence, has no header, a field is not numeric, or the shapes
        do not agree.
    """
    codec = codec_for(type_name, definition) if definition is not None else \
        codec_for_type(type_name)
    fields = tuple(fields)
    stamp = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
    vals = np.asarray(values, dtype=np.float64)
    if vals.ndim == 1 and len(fields) == 1:
        vals = vals[:, None]
    if vals.shape != (len(stamp), len(fields)):
        raise ValueError(f"encode_columns `values` shape {vals.shape}: expected "
                         f"({len(stamp)}, {len(fields)}) for {len(stamp)} stamps and fields "
                         f"{list(fields)}")
    if not codec.has_header():
        raise ValueError(f"encode_columns `type_name` = {type_name!r}: has no "
                         f"std_msgs/msg/Header header field")
    numeric = codec.numeric_fields()
    for p in fields:
        if p not in numeric:
            raise ValueError(f"encode_columns field {p!r} of {codec.type_name}: "
                             f"{_why_not(codec, p)} (numeric fields: {', '.join(numeric)})")
    lay = codec.layout_for_strings({"header.frame_id": frame_id})
    try:
        records = codec.encode_records(lay, len(stamp))
    except CodecError as err:
        raise ValueError(f"encode_columns `type_name`: {err}") from None
    records["header.stamp.sec"] = stamp // _NS
    records["header.stamp.nanosec"] = stamp % _NS
    if frame_id:
        records["header.frame_id.__bytes"] = frame_id.encode()
    for j, p in enumerate(fields):
        records[p] = vals[:, j]
    return split_records(records)
