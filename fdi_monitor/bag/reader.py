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

from .metadata import load_metadata, parse_topics
from .qos import QosProfile, parse_qos_profiles

__all__ = ["BagMessage", "BagRecord", "TopicInfo", "ScanResult", "BagReader", "read_messages",
           "scan_mcap", "mcap_is_complete", "bag_files"]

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


def scan_mcap(path: Path, *, keep_records: bool = True) -> ScanResult:
    """Read an MCAP file record by record, without its summary.

    Stops at the first record that is incomplete (truncated file), a chunk that does not
    decompress to its declared size or fails its CRC, or the ``DataEnd`` record.
    Messages in complete chunks (and unchunked messages) are returned in file order.

    Raises
    ------
    ValueError
        When the file does not start with the MCAP magic and a header record.
    """
    path = Path(path)
    with open(path, "rb") as f:
        raw = f.read()
    buf = memoryview(raw)
    res = ScanResult()
    if len(buf) < 8 or bytes(buf[:8]) != MAGIC:
        raise ValueError(f"{path}: not an MCAP file (bad magic)")
    pos = 8
    end = len(buf)
    channels: dict[int, _Channel] = res.channels
    schemas: dict[int, _Schema] = res.schemas
    records = res.records

    def handle(op: int, body: memoryview) -> None:
        if op == OP_MESSAGE:
            cid, seq, log_time, pub_time = _MSG_HEAD.unpack_from(body, 0)
            ch = channels.get(cid)
            if ch is None:
                raise ValueError(f"message on unknown channel {cid}")
            if keep_records:
                sch = schemas.get(ch.schema_id)
                records.append(BagRecord(ch.topic, sch.name if sch else "", log_time,
                                         pub_time, seq, bytes(body[22:])))
            else:
                records.append(None)
        elif op == OP_SCHEMA:
            s = _parse_schema(body)
            schemas[s.id] = s
        elif op == OP_CHANNEL:
            c = _parse_channel(body)
            channels[c.id] = c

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
        body = buf[body_start:body_start + length]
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
                inner = memoryview(data)
                q = 0
                n_before = len(records)
                # Parse into locals first: a chunk counts only if all of it is sound.
                while q < usize:
                    if q + 9 > usize:
                        raise ValueError("record header runs past the chunk")
                    iop, ilen = _REC_HEAD.unpack_from(inner, q)
                    if q + 9 + ilen > usize:
                        raise ValueError("record runs past the chunk")
                    try:
                        handle(iop, inner[q + 9:q + 9 + ilen])
                    except Exception:
                        del records[n_before:]
                        raise
                    q += 9 + ilen
                res.chunks += 1
                res.compression = compression or res.compression
            elif op == OP_METADATA:
                name, meta = _parse_metadata(body)
                res.metadata[name] = meta
            else:
                handle(op, body)
        except Exception as err:  # a torn or corrupt record: stop here, keep what is good
            res.stop_reason = f"bad record (opcode 0x{op:02x}) at offset {pos}: {err}"
            break
        pos = body_start + length
    res.stop_offset = pos
    return res


def bag_files(path: Path) -> tuple[list[Path], dict | None]:
    """Storage files of a bag and its metadata mapping (``None`` when absent).

    Raises
    ------
    FileNotFoundError
        When ``path`` is neither an ``.mcap`` file nor a directory with one.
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
                raise ValueError(f"{path}: storage_identifier = "
                                 f"{info.get('storage_identifier')!r}: only mcap bags are read")
            files = [path / Path(p).name for p in info.get("relative_file_paths", [])]
            missing = [f for f in files if not f.exists()]
            if missing:
                raise FileNotFoundError(f"{path}: metadata.yaml lists missing files "
                                        f"{[str(m) for m in missing]}")
            return files, info
        files = sorted(p for p in path.glob("*.mcap") if p.is_file())
        if files:
            return files, None
    raise FileNotFoundError(f"bag `{path}`: expected a .mcap file or a bag directory "
                            f"containing metadata.yaml and/or .mcap files")


class BagReader:
    """Read a rosbag2 MCAP bag (directory or bare file), tolerating a torn file.

    Parameters
    ----------
    path : str or Path
        Bag directory, its ``metadata.yaml``, or an ``.mcap`` file.
    allow_truncated : bool
        When ``False``, a file without footer raises ``ValueError`` instead of being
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
    """

    def __init__(self, path: str | os.PathLike, *, allow_truncated: bool = True):
        self.path = Path(path)
        self.files, self.metadata = bag_files(self.path)
        self.truncated = False
        self.scan_stop: dict[Path, str] = {}
        self._scans: dict[Path, ScanResult] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.compression = ""
        counts: dict[str, int] = {}
        for f in self.files:
            if mcap_is_complete(f):
                self._load_summary(f, counts)
            else:
                if not allow_truncated:
                    raise ValueError(f"{f}: MCAP file has no footer (truncated); open with "
                                     f"allow_truncated=True or run `fdi-monitor bag-recover`")
                scan = scan_mcap(f)
                self.truncated = True
                self._scans[f] = scan
                self.scan_stop[f] = f"{scan.stop_reason} (offset {scan.stop_offset})"
                self.compression = self.compression or scan.compression
                self._add_topics(scan.schemas, scan.channels)
                for r in scan.records:
                    counts[r.topic] = counts.get(r.topic, 0) + 1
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
            return
        schemas = {k: _Schema(s.id, s.name, s.encoding, bytes(s.data))
                   for k, s in summary.schemas.items()}
        channels = {k: _Channel(c.id, c.schema_id, c.topic, c.message_encoding,
                                dict(c.metadata)) for k, c in summary.channels.items()}
        self._add_topics(schemas, channels)
        if summary.chunk_indexes and not self.compression:
            self.compression = summary.chunk_indexes[0].compression
        if summary.statistics is not None:
            for cid, n in summary.statistics.channel_message_counts.items():
                topic = channels[cid].topic
                counts[topic] = counts.get(topic, 0) + n

    # -- iteration -------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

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

