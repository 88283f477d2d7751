"""Bag writer: rosbag2-compatible MCAP (a bag directory with ``metadata.yaml``, or a bare
``.mcap`` file), written with the ``mcap`` package.

What goes into the file, record by record (the layout rosbag2's MCAP storage plugin writes
and ``ros2 bag`` / ``rosbags`` / ``mcap`` read):

* header with profile ``ros2``;
* one schema per message type: ``encoding="ros2msg"``, ``name="pkg/msg/Type"``, data = the
  full definition text (:mod:`fdi_monitor.bag.schema`);
* one channel per topic: ``message_encoding="cdr"`` and metadata
  ``offered_qos_profiles`` (YAML, :func:`fdi_monitor.bag.qos.qos_profiles_yaml`) and
  ``topic_type_hash`` (RIHS01);
* messages with ``log_time`` = receive time and ``publish_time`` = send time, both in ns,
  data = the CDR bytes unchanged;
* chunks compressed with zstd or lz4 (chunk compression only, never whole-file, so the file
  stays seekable and a torn tail loses at most the chunk being written), each followed by
  its message indexes;
* on close: a ``rosbag2`` metadata record (``ROS_DISTRO``, ``serialized_metadata``), the
  summary (schemas, channels, statistics, chunk indexes) and the footer; then, for a bag
  directory, ``metadata.yaml`` (:mod:`fdi_monitor.bag.metadata`).

Everything goes through the public API of ``mcap.writer.Writer`` (``register_schema``,
``register_channel``, ``add_message``, ``add_metadata``, ``flush``, ``finish``) with its
``chunk_size`` and ``compression`` options.

Crash behaviour: the file is written through an unbuffered sink, so every finished chunk
is handed to the kernel as soon as it is complete: after SIGKILL the file is readable up to
its last complete chunk (:class:`fdi_monitor.bag.reader.BagReader` scans such files, and
:func:`fdi_monitor.bag.recover.recover_bag` rewrites them with a summary).  Chunks are also
closed once they span more than ``max_chunk_age_s`` of log time (``Writer.flush()``, which
finishes the chunk in progress), and the recorder's timer does the same for quiet topics
(:meth:`BagWriter.maybe_flush`), so a SIGKILL loses at most the last ``max_chunk_age_s``
of messages (test_bag.py kills a writer at 1 kHz with 0.25 s: at most 251 messages lost).
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Sequence

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer as McapWriter

from .errors import BagExistsError

from .metadata import (BAG_VERSION, FileEntry, TopicEntry, build_metadata, dump_metadata,
                       dump_yaml)
from .qos import QosProfile, qos_profiles_yaml
from .schema import MessageSchema, resolve_schema

__all__ = ["BagWriter", "COMPRESSIONS", "BagWriterError"]

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


class BagWriterError(RuntimeError):
    """Raised on misuse of a :class:`BagWriter` (closed bag, unknown channel ...)."""


class _UnbufferedSink:
    """File sink handing every ``write`` straight to the kernel (``os.write``).

    The ``mcap`` writer buffers a chunk in memory and writes it (and its message index) in
    one call each, so there are a few system calls per chunk, and a finished chunk never
    waits in a user-space buffer that SIGKILL would throw away.  It is deliberately *not*
    a ``RawIOBase`` subclass: ``mcap.Writer`` would wrap those in a ``BufferedWriter``.
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:  # nothing is buffered here
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class BagWriter:
    """Write a rosbag2-compatible MCAP bag.

    Parameters
    ----------
    path : str or Path
        A bag directory (created; must not exist or be empty), holding
        ``<name>_0.mcap`` and ``metadata.yaml``; or, when it ends with ``.mcap``, a bare
        MCAP file (no ``metadata.yaml``; the ``rosbag2`` metadata record inside carries the
        same information).
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size in bytes at which a chunk is closed (>= 1024).
    max_chunk_age_s : float or None
        Close a chunk once it spans more than this much log time (seconds), so that after
        a crash at most this much data is lost even at low rates.  ``None``: size only.
    ros_distro : str
        Written to ``metadata.yaml`` and the ``rosbag2`` record.
    custom_data : dict of str, optional
        ``custom_data`` of ``metadata.yaml``.
    library : str
        Free-form writer identification in the MCAP header.

    Raises
    ------
    BagExistsError
        When ``path`` exists (a file, or a directory that is not empty).
    ValueError
        On a bad ``compression``, ``chunk_size`` or ``max_chunk_age_s``.

    Notes
    -----
    Everything goes through the public API of ``mcap.writer.Writer``
    (``register_schema``, ``register_channel``, ``add_message``, ``add_metadata``,
    ``flush``, ``finish``); the chunk closed by age is ``Writer.flush()``, which finishes
    the chunk in progress and writes it out.

    Examples
    --------
    >>> w = BagWriter("out_bag", compression="zstd")           # doctest: +SKIP
    >>> ch = w.add_topic("/chatter", "std_msgs/msg/String")    # doctest: +SKIP
    >>> w.write(ch, time.time_ns(), cdr_bytes)                  # doctest: +SKIP
    >>> w.close()                                               # doctest: +SKIP
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = "zstd",
                 chunk_size: int = 1 << 20, max_chunk_age_s: float | None = 1.0,
                 ros_distro: str = "jazzy", custom_data: dict[str, str] | None = None,
                 library: str = "fdi_monitor"):
        if compression not in COMPRESSIONS:
            raise ValueError(f"BagWriter `compression` = {compression!r}: expected one of "
                             f"{sorted(COMPRESSIONS)}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1024:
            raise ValueError(f"BagWriter `chunk_size` = {chunk_size!r}: expected an integer "
                             f">= 1024 (bytes)")
        if max_chunk_age_s is not None and not (max_chunk_age_s > 0):
            raise ValueError(f"BagWriter `max_chunk_age_s` = {max_chunk_age_s!r}: expected a "
                             f"positive number of seconds or None")
        self.path = Path(path)
        self.compression = compression
        self.chunk_size = chunk_size
        self.ros_distro = ros_distro
        self.custom_data = dict(custom_data) if custom_data else None
        self.bare = self.path.suffix == ".mcap"
        if self.bare:
            if self.path.exists():
                raise BagExistsError(f"bag output {self.path}: file exists, not overwriting")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.mcap_path = self.path
        else:
            if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
                raise BagExistsError(f"bag output {self.path}: exists and is not an empty "
                                     f"directory, not overwriting")
            self.path.mkdir(parents=True, exist_ok=True)
            self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self._sink = _UnbufferedSink(self.mcap_path)
        self._mcap = McapWriter(self._sink, chunk_size=chunk_size,
                                compression=COMPRESSIONS[compression],
                                index_types=IndexType.ALL, repeat_channels=True,
                                repeat_schemas=True, use_chunking=True, use_statistics=True,
                                use_summary_offsets=True, enable_crcs=True)
        self._mcap.start(profile="ros2", library=f"{library}; {LIBRARY_IDENTIFIER}")
        self._add_message = self._mcap.add_message
        self._schemas: dict[str, int] = {}
        self._schema_objs: dict[str, MessageSchema] = {}
        self._channels: dict[str, int] = {}          # topic -> channel id
        self._topics: list[TopicEntry] = []          # index = channel id - 1
        self._counts: list[int] = [0]                # index = channel id
        self._tmin = 2**63 - 1
        self._tmax = 0
        self._age_ns = None if max_chunk_age_s is None else int(max_chunk_age_s * 1e9)
        self._chunk_t0: int | None = None
        self.closed = False

    # -- topics ----------------------------------------------------------------------
    def add_topic(self, topic: str, schema: Any, qos: Sequence[QosProfile] = (),
                  serialization_format: str = "cdr") -> int:
        """Register ``topic`` (once) and return its channel id.

        Parameters
        ----------
        topic : str
            Absolute topic name.
        schema : MessageSchema, str or message class
            The message type (a type name is looked up in the rosbags Jazzy type store).
        qos : sequence of QosProfile
            The QoS profiles offered by the topic's publishers.
        serialization_format : str
            ``"cdr"`` for ROS 2.

        Raises
        ------
        ValueError
            When ``topic`` is already registered with another type (rosbag2 keeps one type
            per topic).
        """
        self._check_open()
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise ValueError(f"BagWriter.add_topic `topic` = {topic!r}: expected an absolute "
                             f"topic name starting with '/'")
        schema = resolve_schema(schema)
        qos = list(qos)
        for q in qos:
            if not isinstance(q, QosProfile):
                raise ValueError(f"BagWriter.add_topic `qos` item {q!r}: expected QosProfile")
        if topic in self._channels:
            cid = self._channels[topic]
            known = self._topics[cid - 1]
            if known.type != schema.name:
                raise ValueError(f"BagWriter.add_topic: topic {topic} is already recorded "
                                 f"with type {known.type}, not {schema.name}")
            return cid
        sid = self._schemas.get(schema.name)
        if sid is None:
            sid = self._mcap.register_schema(name=schema.name, encoding=schema.encoding,
                                             data=schema.definition.encode("utf-8"))
            self._schemas[schema.name] = sid
            self._schema_objs[schema.name] = schema
        cid = self._mcap.register_channel(
            topic=topic, message_encoding=serialization_format, schema_id=sid,
            metadata={"offered_qos_profiles": qos_profiles_yaml(qos, BAG_VERSION),
                      "topic_type_hash": schema.type_hash})
        self._channels[topic] = cid
        self._topics.append(TopicEntry(name=topic, type=schema.name,
                                       serialization_format=serialization_format,
                                       offered_qos_profiles=qos,
                                       type_description_hash=schema.type_hash))
        self._counts.append(0)
        assert len(self._topics) == cid, "channel ids are expected to be 1, 2, 3 ..."
        return cid

    def channel_id(self, topic: str) -> int | None:
        """Channel id of a registered topic, or ``None``."""
        return self._channels.get(topic)

    @property
    def topics(self) -> list[TopicEntry]:
        """Registered topics with their current message counts."""
        for i, t in enumerate(self._topics):
            t.message_count = self._counts[i + 1]
        return list(self._topics)

    def schema(self, type_name: str) -> MessageSchema | None:
        return self._schema_objs.get(type_name)

    # -- messages --------------------------------------------------------------------
    def write(self, channel_id: int, log_time_ns: int, data: bytes | memoryview,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one message (its CDR bytes, unchanged) to channel ``channel_id``.

        ``log_time_ns`` is the receive time, ``publish_time_ns`` the send time (defaults to
        the receive time, as rosbag2 does when the middleware gives none).
        """
        if self.closed:
            raise BagWriterError(f"BagWriter {self.path}: write() after close()")
        counts = self._counts
        if not 0 < channel_id < len(counts):
            raise BagWriterError(f"BagWriter.write `channel_id` = {channel_id!r}: not a "
                                 f"registered channel (1..{len(counts) - 1})")
        t = log_time_ns
        pub = t if publish_time_ns is None else publish_time_ns
        self._add_message(channel_id, t, data, pub, sequence)
        counts[channel_id] += 1
        if t < self._tmin:
            self._tmin = t
        if t > self._tmax:
            self._tmax = t
        if self._age_ns is not None:
            t0 = self._chunk_t0
            if t0 is None:
                self._chunk_t0 = t
            elif t - t0 > self._age_ns:
                self.flush()

    @property
    def message_count(self) -> int:
        return sum(self._counts)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {t.name: self._counts[i + 1] for i, t in enumerate(self._topics)}

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the kernel (no fsync)."""
        self._check_open()
        self._mcap.flush()
        self._chunk_t0 = None

    def maybe_flush(self, now_ns: int) -> None:
        """Flush when the open chunk started more than ``max_chunk_age_s`` before
        ``now_ns`` (called from a timer so quiet topics still reach the disk)."""
        if (not self.closed and self._age_ns is not None and self._chunk_t0 is not None
                and now_ns - self._chunk_t0 > self._age_ns):
            self.flush()

    # -- closing ---------------------------------------------------------------------
    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping for the data written so far."""
        count = self.message_count
        start = self._tmin if count else 0
        duration = (self._tmax - self._tmin) if count else 0
        name = self.mcap_path.name
        return build_metadata([FileEntry(name, start, duration, count)], self.topics,
                              ros_distro=self.ros_distro, custom_data=self.custom_data)

    def close(self) -> dict:
        """Write the summary and footer, then ``metadata.yaml`` (bag directory).

        Returns the metadata mapping.  Calling it twice is harmless.
        """
        if self.closed:
            return self.metadata()
        info = self.metadata()
        try:
            self._mcap.add_metadata("rosbag2", {
                "ROS_DISTRO": self.ros_distro,
                # rosbag2 (and rosbags) store the inner mapping, without the outer key.
                "serialized_metadata": dump_yaml(info),
            })
            self._mcap.finish()
        finally:
            self._sink.close()
            self.closed = True
        if not self.bare:
            dump_metadata(info, self.path / "metadata.yaml")
        return info

    def _check_open(self) -> None:
        if self.closed:
            raise BagWriterError(f"BagWriter {self.path}: already closed")

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"BagWriter({str(self.path)!r}, {self.compression}, {state}, " \
               f"{self.message_count} messages)"


def now_ns() -> int:
    """Wall-clock time in ns (log times of live recordings)."""
    return time.time_ns()
