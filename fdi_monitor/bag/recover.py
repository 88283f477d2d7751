"""Recover a bag whose recorder was killed (SIGKILL, power loss of the process, OOM).

The recorder writes finished chunks straight to the kernel, so a killed recording leaves
an ``.mcap`` file made of complete chunks plus, possibly, one torn chunk at the end, no
summary, no footer, and no ``metadata.yaml``.  :func:`recover_bag` scans every such file
(:func:`fdi_monitor.bag.reader.scan_mcap`), keeps the messages of every complete chunk,
rewrites the file with the same schemas, channels (QoS, type hash), timestamps and chunk
compression, adds summary and footer, and writes ``metadata.yaml``; the result is an
ordinary bag for ``ros2 bag``, ``rosbags`` and ``mcap``.

Command line: ``fdi-monitor bag-recover BAG [--output DIR] [--no-backup]``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BagError, BagExistsError
from .metadata import FileEntry, build_metadata, dump_metadata, parse_topics
from .qos import parse_qos_profiles
from .reader import BagReader, bag_files, mcap_is_complete, scan_mcap
from .schema import MessageSchema
from .writer import BagWriter

__all__ = ["RecoveryReport", "recover_bag", "rewrite_mcap"]


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` did."""

    output: Path
    recovered_files: list[str] = field(default_factory=list)
    messages: int = 0
    chunks: int = 0
    stop_reasons: dict[str, str] = field(default_factory=dict)
    lost_bytes: int = 0


def _compression_name(c: str) -> str:
    return c if c in ("zstd", "lz4") else "none"


def rewrite_mcap(src: Path, dst: Path) -> tuple[dict, object]:
    """Rewrite the readable part of ``src`` (any MCAP file) as a complete bare MCAP file
    ``dst``.  Returns the writer's metadata mapping and the scan result."""
    scan = scan_mcap(src)
    writer = BagWriter(dst, compression=_compression_name(scan.compression),
                       max_chunk_age_s=None, library="fdi_monitor bag-recover")
    try:
        ids = {}
        for cid, ch in sorted(scan.channels.items()):
            sch = scan.schemas.get(ch.schema_id)
            if sch is None:
                raise BagError(f"{src}: channel {ch.topic} refers to missing schema "
                                 f"{ch.schema_id}")
            schema = MessageSchema(name=sch.name,
                                   definition=sch.data.decode("utf-8", errors="replace"),
                                   type_hash=ch.metadata.get("topic_type_hash", ""),
                                   encoding=sch.encoding or "ros2msg")
            ids[ch.topic] = writer.add_topic(
                ch.topic, schema, parse_qos_profiles(ch.metadata.get("offered_qos_profiles")),
                serialization_format=ch.message_encoding)
        for r in scan.records:
            writer.write(ids[r.topic], r.log_time, r.data, r.publish_time, r.sequence)
        info = writer.close()
    except BaseException:
        writer.close()
        raise
    return info, scan


def recover_bag(path: str | os.PathLike, output: str | os.PathLike | None = None, *,
                backup: bool = True) -> RecoveryReport:
    """Make a killed recording a complete bag again.

    Parameters
    ----------
    path : str or Path
        Bag directory or bare ``.mcap`` file.
    output : str or Path, optional
        Where to write the recovered bag (a new directory, or a ``.mcap`` path for a bare
        file).  Default: in place.
    backup : bool
        In place only: keep each torn original as ``<file>.truncated``.

    Returns
    -------
    RecoveryReport
    """
    path = Path(path)
    files, info = bag_files(path)
    bare = path.is_file() and path.suffix == ".mcap"
    report = RecoveryReport(output=Path(output) if output else path)

    if output is not None:
        out = Path(output)
        if out.exists():
            raise BagExistsError(f"bag-recover output {out}: exists, not overwriting")
        if bare:
            meta, scan = rewrite_mcap(files[0], out if out.suffix == ".mcap"
                                      else out.with_suffix(".mcap"))
            report.recovered_files.append(str(files[0]))
            report.messages += meta["message_count"]
            report.chunks += scan.chunks
            report.stop_reasons[str(files[0])] = scan.stop_reason
            report.lost_bytes += os.path.getsize(files[0]) - scan.stop_offset
            return report
        out.mkdir(parents=True)
        entries, topics = [], {}
        for i, f in enumerate(files):
            dst = out / f"{out.name}_{i}.mcap"
            meta, scan = rewrite_mcap(f, dst)
            _collect(report, f, meta, scan, mcap_is_complete(f))
            entries.append(FileEntry(dst.name, **_file_times(meta)))
            _merge_topics(topics, meta)
        dump_metadata(build_metadata(entries, list(topics.values())), out / "metadata.yaml")
        return report

    # In place.
    entries, topics = [], {}
    for f in files:
        if mcap_is_complete(f):
            meta = BagReaderMeta.of(f)
        else:
            tmp = f.with_name(f.stem + ".recovering.mcap")
            if tmp.exists():
                tmp.unlink()
            meta, scan = rewrite_mcap(f, tmp)
            _collect(report, f, meta, scan, False)
            if backup:
                f.replace(f.with_name(f.name + ".truncated"))
            else:
                f.unlink()
            tmp.replace(f)
        entries.append(FileEntry(f.name, **_file_times(meta)))
        _merge_topics(topics, meta)
    if not bare:
        if info is not None and (path / "metadata.yaml").exists() and not report.recovered_files:
            return report  # nothing to do: complete files and metadata present
        dump_metadata(build_metadata(entries, list(topics.values()),
                                     ros_distro=(info or {}).get("ros_distro", "jazzy"),
                                     custom_data=(info or {}).get("custom_data")),
                      path / "metadata.yaml")
    return report


def _collect(report: RecoveryReport, f: Path, meta: dict, scan, complete: bool) -> None:
    if not complete:
        report.recovered_files.append(str(f))
    report.messages += meta["message_count"]
    report.chunks += scan.chunks
    report.stop_reasons[str(f)] = scan.stop_reason
    report.lost_bytes += max(0, os.path.getsize(f) - scan.stop_offset) if not complete else 0


def _file_times(meta: dict) -> dict:
    return {"starting_time_ns": meta["starting_time"]["nanoseconds_since_epoch"],
            "duration_ns": meta["duration"]["nanoseconds"],
            "message_count": meta["message_count"]}


def _merge_topics(topics: dict, meta: dict) -> None:
    for t in parse_topics(meta):
        if t.name in topics:
            topics[t.name].message_count += t.message_count
        else:
            topics[t.name] = t


class BagReaderMeta:
    """Metadata mapping of one complete MCAP file (from its summary)."""

    @staticmethod
    def of(f: Path) -> dict:
        reader = BagReader(f)
        first, last, n = None, None, 0
        for r in reader.records():
            first = r.log_time if first is None else min(first, r.log_time)
            last = r.log_time if last is None else max(last, r.log_time)
            n += 1
        from .metadata import TopicEntry

        topics = [TopicEntry(t.name, t.type, t.serialization_format, t.offered_qos_profiles,
                             t.type_description_hash, t.message_count)
                  for t in reader.topics.values()]
        entry = FileEntry(f.name, first or 0, (last - first) if n else 0, n)
        return build_metadata([entry], topics)

