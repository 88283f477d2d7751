"""Bag reader: iterate ``(topic, type, timestamp_ns, cdr_bytes)`` from a rosbag2 bag
directory or a bare ``.mcap`` file, including files torn by a crash.

Two paths:

* **indexed** (the file ends with a valid footer): the ``mcap`` package's seeking reader,
  messages in log-time order — the order ``ros2 bag play`` and ``rosbags`` use;
* **scan** (no footer: the writer was killed): :func:`scan_mcap` walks the records from the
  start of the file, decompresses each chunk and checks its CRC, and stops at the first
  record that is incomplete or fails its check.  Everything in complete chunks is returned,
  in file order (= receive order for the recorder).  ``BagReader.truncated`` is then
  ``True`` and ``BagReader.scan_stop`` says where and why reading stopped.

A bag directory without ``metadata.yaml`` (a recording that never closed) is read from
its ``*.mcap`` files.
"""
from __future__ import annotations

import heapq
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, NamedTuple

from .errors import BagError, BagNotFoundError
from .metadata import load_metadata, parse_topics
from .qos import QosProfile, parse_qos_profiles

__all__ = ["BagMessage", "BagRecord", "TopicInfo", "ScanResult", "BagReader", "read_messages",
           "scan_mcap", "iter_mcap_records", "mcap_is_complete", "bag_files"]

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 20  # opcode + length + (summary_start, summary_offset_start, crc)

# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")       # channel_id, sequence, log_time, publish_time
_CHUNK_HEAD = struct.Struct("<QQQI")     # start, end, uncompressed size, uncompressed crc
_REC_HEAD = struct.Struct("<BQ")


class BagMessage(NamedTuple):
    """One message: what the replay and the tools consume."""

    topic: str
    type: str
    timestamp: int          # log time (receive time), ns
    data: bytes             # CDR bytes as recorded


class BagRecord(NamedTuple):
    """One message with every MCAP field."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class TopicInfo:
    """A topic of a bag, from ``metadata.yaml`` or the MCAP channel/schema records."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""
    definition: str = ""
    schema_encoding: str = "ros2msg"
    message_count: int = 0


@dataclass
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


@dataclass
class ScanResult:
    """What :func:`scan_mcap` found in a file."""

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    records: list = field(default_factory=list)   # BagRecord, file order
    compression: str = ""
    chunks: int = 0
    complete: bool = False        # reached the DataEnd record
    stop_offset: int = 0          # file offset where reading stopped
    stop_reason: str = ""
    metadata: dict = field(default_factory=dict)  # MCAP metadata records by name


def mcap_is_complete(path: Path) -> bool:
    """``True`` when ``path`` ends with an MCAP footer and magic (a finished file)."""
    try:
        size = os.path.getsize(path)
        if size < len(MAGIC) * 2 + _FOOTER_LEN:
            return False
        with open(path, "rb") as f:
            f.seek(size - len(MAGIC) - _FOOTER_LEN)
            tail = f.read()
    except OSError:
        return False
    return (tail[-8:] == MAGIC and tail[0] == OP_FOOTER
            and _U64.unpack_from(tail, 1)[0] == 20)


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError("string runs past its record")
    return bytes(buf[pos:pos + n]).decode("utf-8"), pos + n


def _parse_schema(body: memoryview) -> _Schema:
    (sid,) = _U16.unpack_from(body, 0)
    name, pos = _string(body, 2)
    encoding, pos = _string(body, pos)
    (n,) = _U32.unpack_from(body, pos)
    return _Schema(sid, name, encoding, bytes(body[pos + 4:pos + 4 + n]))


def _parse_channel(body: memoryview) -> _Channel:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, pos = _string(body, 4)
    encoding, pos = _string(body, pos)
    (n,) = _U32.unpack_from(body, pos)
    pos += 4
    end = pos + n
    meta = {}
    while pos < end:
        k, pos = _string(body, pos)
        v, pos = _string(body, pos)
        meta[k] = v
    return _Channel(cid, sid, topic, encoding, meta)


def _parse_metadata(body: memoryview) -> tuple[str, dict]:
    name, pos = _string(body, 0)
    (n,) = _U32.unpack_from(body, pos)
    pos += 4
    end = pos + n
    meta = {}
    while pos < end:
        k, pos = _string(body, pos)
        v, pos = _string(body, pos)
        meta[k] = v
    return name, meta


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def iter_mcap_records(path: Path, res: ScanResult | None = None
                      ) -> Iterator[tuple[int, memoryview, int, int]]:
    """Walk the records of an MCAP file from its start, without its summary.

    Yields ``(opcode, buffer, body_start, body_end)`` for every top-level record except
    chunks, and for every record inside each chunk (``buffer`` is then the decompressed
    chunk).  A chunk's records are yielded only after the whole chunk decompressed to its
    declared size, passed its CRC and parsed into whole records.  The walk stops at the
    first record that is incomplete (truncated file) or bad, or at ``DataEnd`` / the
    footer; ``res`` (when given) receives the counts, the chunk compression, the MCAP
    metadata records and where and why the walk stopped.

    Raises
    ------
    BagError
        When the file does not start with the MCAP magic.
    """
    path = Path(path)
    res = res if res is not None else ScanResult()
    with open(path, "rb") as f:
        raw = f.read()
    buf = memoryview(raw)
    if len(buf) < 8 or bytes(buf[:8]) != MAGIC:
        raise BagError(f"{path}: not an MCAP file (it does not start with the MCAP magic "
                       f"bytes)")
    pos = 8
    end = len(buf)
    while True:
        if pos == end:
            res.stop_reason = "end of file before the DataEnd record"
            break
        if pos + 9 > end:
            res.stop_reason = "truncated record header"
            break
        op, length = _REC_HEAD.unpack_from(buf, pos)
        body_start = pos + 9
        if body_start + length > end:
            res.stop_reason = f"truncated record (opcode 0x{op:02x}, {length} bytes declared, " \
                              f"{end - body_start} present)"
            break
        if op == OP_DATA_END:
            res.complete = True
            pos = body_start + length
            res.stop_reason = "DataEnd"
            break
        if op == OP_FOOTER:
            res.complete = True
            res.stop_reason = "footer"
            break
        try:
            if op == OP_CHUNK:
                inner, spans = _open_chunk(buf[body_start:body_start + length], res)
                for iop, s, e in spans:
                    yield iop, inner, s, e
                res.chunks += 1
            elif op == OP_METADATA:
                name, meta = _parse_metadata(buf[body_start:body_start + length])
                res.metadata[name] = meta
            else:
                yield op, buf, body_start, body_start + length
        except BagError:
            raise
        except Exception as err:  # a torn or corrupt record: stop here, keep what is good
            res.stop_reason = f"bad record (opcode 0x{op:02x}) at offset {pos}: {err}"
            break
        pos = body_start + length
    res.stop_offset = pos


def chunk_data(body: memoryview) -> tuple[bytes, str]:
    """The records of one chunk (the body of a chunk record), decompressed and checked
    against the declared size and CRC; and the chunk's compression name.

    Raises
    ------
    ValueError
        When the data runs past the record, decompresses to another size or fails its CRC.
    """
    _, _, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
    compression, p = _string(body, 28)
    (csize,) = _U64.unpack_from(body, p)
    p += 8
    if p + csize > len(body):
        raise ValueError("chunk data runs past its record")
    data = _decompress(compression, bytes(body[p:p + csize]), usize)
    if len(data) != usize:
        raise ValueError(f"chunk decompressed to {len(data)} bytes, {usize} declared")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch")
    return data, compression


def _open_chunk(body: memoryview, res: ScanResult) -> tuple[memoryview, list]:
    """Decompress and check one chunk; return its data and its records' spans."""
    data, compression = chunk_data(body)
    usize = len(data)
    inner = memoryview(data)
    spans = []
    q = 0
    unpack = _REC_HEAD.unpack_from
    while q < usize:
        if q + 9 > usize:
            raise ValueError("record header runs past the chunk")
        iop, ilen = unpack(inner, q)
        if q + 9 + ilen > usize:
            raise ValueError("record runs past the chunk")
        spans.append((iop, q + 9, q + 9 + ilen))
        q += 9 + ilen
    res.compression = compression or res.compression
    return inner, spans


def scan_mcap(path: Path, *, keep_records: bool = True) -> ScanResult:
    """Read an MCAP file record by record, without its summary.

    Stops at the first record that is incomplete (truncated file), a chunk that does not
    decompress to its declared size or fails its CRC, or the ``DataEnd`` record
    (:func:`iter_mcap_records`).  Messages in complete chunks (and unchunked messages) are
    returned in file order.

    Raises
    ------
    BagError
        When the file does not start with the MCAP magic.
    """
    res = ScanResult()
    channels: dict[int, _Channel] = res.channels
    schemas: dict[int, _Schema] = res.schemas
    records = res.records
    for op, buf, s, e in iter_mcap_records(path, res):
        if op == OP_MESSAGE:
            cid, seq, log_time, pub_time = _MSG_HEAD.unpack_from(buf, s)
            ch = channels.get(cid)
            if ch is None:
                res.stop_reason = f"message on unknown channel {cid}"
                break
            if keep_records:
                sch = schemas.get(ch.schema_id)
                records.append(BagRecord(ch.topic, sch.name if sch else "", log_time,
                                         pub_time, seq, bytes(buf[s + 22:e])))
            else:
                records.append(None)
        elif op == OP_SCHEMA:
            sch = _parse_schema(buf[s:e])
            schemas[sch.id] = sch
        elif op == OP_CHANNEL:
            ch = _parse_channel(buf[s:e])
            channels[ch.id] = ch
    return res


def bag_files(path: Path) -> tuple[list[Path], dict | None]:
    """Storage files of a bag and its metadata mapping (``None`` when absent).

    Raises
    ------
    BagNotFoundError
        When ``path`` is neither an ``.mcap`` file nor a directory with one, or
        ``metadata.yaml`` lists files that are missing.
    BagError
        When ``metadata.yaml`` names another storage than MCAP.
    """
    path = Path(path)
    if path.is_file():
        if path.name == "metadata.yaml":
            return bag_files(path.parent)
        return [path], None
    if path.is_dir():
        meta_path = path / "metadata.yaml"
        if meta_path.exists():
            info = load_metadata(meta_path)
            if info.get("storage_identifier", "mcap") != "mcap":
                raise BagError(f"bag {path}: storage_identifier = "
                               f"{info.get('storage_identifier')!r}; only MCAP bags are read")
            files = [path / Path(p).name for p in info.get("relative_file_paths", [])]
            missing = [f.name for f in files if not f.exists()]
            if missing:
                raise BagNotFoundError(f"bag {path}: metadata.yaml lists files that are "
                                       f"missing: {', '.join(missing)}")
            return files, info
        files = sorted(p for p in path.glob("*.mcap") if p.is_file())
        if files:
            return files, None
        raise BagNotFoundError(f"bag {path}: a directory without metadata.yaml or .mcap "
                               f"files, not a bag")
    raise BagNotFoundError(f"bag {path}: no such file or directory")


class BagReader:
    """Read a rosbag2 MCAP bag (directory or bare file), tolerating a torn file.

    Parameters
    ----------
    path : str or Path
        Bag directory, its ``metadata.yaml``, or an ``.mcap`` file.
    allow_truncated : bool
        When ``False``, a file without footer raises ``BagError`` instead of being
        scanned.

    Attributes
    ----------
    files : list of Path
    metadata : dict or None
        ``rosbag2_bagfile_information`` from ``metadata.yaml``.
    topics : dict of str to TopicInfo
    truncated : bool
        ``True`` when at least one file had no valid footer and was scanned.
    scan_stop : dict of Path to str
        For scanned files: why the scan stopped.
    start_ns, end_ns : int
        Log time of the first and the last message (0 when the bag is empty).

    Raises
    ------
    BagNotFoundError
        When ``path`` is not a bag.
    BagError
        When a file is not MCAP, or is truncated and ``allow_truncated`` is false.
    """

    def __init__(self, path: str | os.PathLike, *, allow_truncated: bool = True):
        self.path = Path(path)
        self.files, self.metadata = bag_files(self.path)
        self.truncated = False
        self.scan_stop: dict[Path, str] = {}
        self._scans: dict[Path, ScanResult] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.compression = ""
        self.start_ns = 0
        self.end_ns = 0
        counts: dict[str, int] = {}
        for f in self.files:
            if mcap_is_complete(f):
                self._load_summary(f, counts)
            else:
                if not allow_truncated:
                    raise BagError(f"bag {self.path}: {f.name} has no footer (truncated "
                                   f"recording); run `fdi-monitor bag-recover {self.path}`")
                scan = scan_mcap(f)
                self.truncated = True
                self._scans[f] = scan
                self.scan_stop[f] = f"{scan.stop_reason} (offset {scan.stop_offset})"
                self.compression = self.compression or scan.compression
                self._add_topics(scan.schemas, scan.channels)
                for r in scan.records:
                    counts[r.topic] = counts.get(r.topic, 0) + 1
                self._span_of_records(scan.records)
        if self.metadata is not None:
            for t in parse_topics(self.metadata):
                info = self.topics.get(t.name)
                if info is None:
                    info = self.topics[t.name] = TopicInfo(t.name, t.type)
                info.serialization_format = t.serialization_format
                info.offered_qos_profiles = t.offered_qos_profiles or info.offered_qos_profiles
                info.type_description_hash = (t.type_description_hash
                                              or info.type_description_hash)
        for name, info in self.topics.items():
            info.message_count = counts.get(name, 0)

    # -- loading ---------------------------------------------------------------------
    def _add_topics(self, schemas: dict, channels: dict) -> None:
        for ch in channels.values():
            sch = schemas.get(ch.schema_id)
            if ch.topic in self.topics:
                continue
            self.topics[ch.topic] = TopicInfo(
                name=ch.topic, type=sch.name if sch else "",
                serialization_format=ch.message_encoding,
                offered_qos_profiles=parse_qos_profiles(ch.metadata.get("offered_qos_profiles")),
                type_description_hash=ch.metadata.get("topic_type_hash", ""),
                definition=(sch.data.decode("utf-8", errors="replace") if sch else ""),
                schema_encoding=sch.encoding if sch else "")

    def _load_summary(self, f: Path, counts: dict[str, int]) -> None:
        from mcap.reader import make_reader

        with open(f, "rb") as fh:
            summary = make_reader(fh).get_summary()
        if summary is None:  # valid footer but no summary: scan instead
            scan = scan_mcap(f)
            self._scans[f] = scan
            self._add_topics(scan.schemas, scan.channels)
            for r in scan.records:
                counts[r.topic] = counts.get(r.topic, 0) + 1
            self._span_of_records(scan.records)
            return
        schemas = {k: _Schema(s.id, s.name, s.encoding, bytes(s.data))
                   for k, s in summary.schemas.items()}
        channels = {k: _Channel(c.id, c.schema_id, c.topic, c.message_encoding,
                                dict(c.metadata)) for k, c in summary.channels.items()}
        self._add_topics(schemas, channels)
        if summary.chunk_indexes and not self.compression:
            self.compression = summary.chunk_indexes[0].compression
        if summary.statistics is not None:
            st = summary.statistics
            if st.message_count:
                self._extend_span(st.message_start_time, st.message_end_time)
            for cid, n in summary.statistics.channel_message_counts.items():
                topic = channels[cid].topic
                counts[topic] = counts.get(topic, 0) + n

    def _extend_span(self, first: int, last: int) -> None:
        self.start_ns = first if not self.start_ns else min(self.start_ns, first)
        self.end_ns = max(self.end_ns, last)

    def _span_of_records(self, records: list) -> None:
        if records:
            times = [r.log_time for r in records]
            self._extend_span(min(times), max(times))

    # -- what is in it -----------------------------------------------------------------
    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    @property
    def duration_ns(self) -> int:
        """Log time from the first to the last message."""
        return self.end_ns - self.start_ns

    def truncation_message(self) -> str:
        """One line for a truncated bag (``""`` when the bag is complete): that it is
        truncated, how much of it is readable and how to make it complete again."""
        if not self.truncated:
            return ""
        return (f"bag {self.path} is truncated (a killed recording): {self.message_count} "
                f"messages over {self.duration_ns / 1e9:.3f} s are readable, up to the last "
                f"complete chunk; run `fdi-monitor bag-recover {self.path}` to make it a "
                f"complete bag")

    # -- iteration -------------------------------------------------------------------

    def _iter_file(self, f: Path, topics: set[str] | None, start: int | None,
                   stop: int | None) -> Iterator[BagRecord]:
        scan = self._scans.get(f)
        if scan is not None:
            for r in scan.records:
                if topics is not None and r.topic not in topics:
                    continue
                if start is not None and r.log_time < start:
                    continue
                if stop is not None and r.log_time >= stop:
                    continue
                yield r
            return
        from mcap.reader import make_reader

        with open(f, "rb") as fh:
            reader = make_reader(fh)
            for schema, channel, msg in reader.iter_messages(
                    topics=list(topics) if topics is not None else None,
                    start_time=start, end_time=stop, log_time_order=True):
                yield BagRecord(channel.topic, schema.name if schema else "", msg.log_time,
                                msg.publish_time, msg.sequence, bytes(msg.data))

    def records(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                stop_ns: int | None = None) -> Iterator[BagRecord]:
        """All message records (``start_ns <= log_time < stop_ns``), log-time order across
        files (file order inside a scanned file)."""
        wanted = set(topics) if topics is not None else None
        its = [self._iter_file(f, wanted, start_ns, stop_ns) for f in self.files]
        if len(its) == 1:
            yield from its[0]
        else:
            yield from heapq.merge(*its, key=lambda r: r.log_time)

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """``(topic, type, timestamp_ns, cdr_bytes)`` tuples; see :meth:`records`."""
        for r in self.records(topics, start_ns, stop_ns):
            yield BagMessage(r.topic, r.type, r.log_time, r.data)

    __iter__ = messages

    def close(self) -> None:
        self._scans.clear()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None
                  ) -> Iterator[BagMessage]:
    """Shortcut: ``BagReader(path).messages(topics)``."""
    yield from BagReader(path).messages(topics)

