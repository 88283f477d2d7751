"""Fault-triggered snapshots: a ring buffer of recent messages and the trigger logic.

The recorder feeds every message it records to a :class:`SnapshotBuffer` and every
``/diagnostics`` message to :meth:`SnapshotBuffer.on_diagnostics`.  When one
``DiagnosticStatus`` goes to ERROR (its level becomes 2 while it was not 2 before, or it
is first seen at ERROR), a *snapshot* opens: the messages of the last ``pre_s`` seconds
are copied out of the ring, the messages of the following ``post_s`` seconds are added as
they arrive, and once the window is over the snapshot is handed back to the caller, which
writes it as a separate bag (:func:`write_snapshot`).

Rules (all counted in :attr:`SnapshotBuffer.stats`, nothing is dropped silently):

* time is the messages' log (receive) time in ns — the same clock as the bag;
* at most ``max_per_hour`` snapshots start within any 3600 s; further triggers are
  *suppressed*;
* a trigger while a window is open is *merged* into it (its status name is added to the
  snapshot's triggers; the window is not extended, so a flapping channel cannot hold a
  snapshot open forever);
* the ring holds at most ``pre_s`` seconds and at most ``max_buffer_bytes`` of payload;
  messages pushed out by the byte cap are counted as ``evicted_by_size``.

Pure Python, no ROS/DDS: tested directly with synthetic streams.
"""
from __future__ import annotations

import re
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, NamedTuple

from .cdr import CdrError, decode_diagnostic_levels

__all__ = ["SnapshotConfig", "Snapshot", "SnapshotBuffer", "BufferedMessage", "write_snapshot"]

LEVEL_ERROR = 2
_NS = 1_000_000_000
_HOUR_NS = 3600 * _NS


class BufferedMessage(NamedTuple):
    log_time: int
    topic: str
    data: bytes
    publish_time: int


@dataclass(frozen=True)
class SnapshotConfig:
    """Snapshot parameters.

    Parameters
    ----------
    pre_s : float
        N: seconds of data before the ERROR transition (>= 0).
    post_s : float
        M: seconds of data after it (>= 0).
    max_per_hour : int
        Cap on snapshots started in any sliding hour (>= 1).
    max_buffer_bytes : int
        Cap on the payload bytes held by the ring (>= 1).
    status_names : tuple of str
        Only these ``DiagnosticStatus.name`` trigger; empty: all.
    """

    pre_s: float = 10.0
    post_s: float = 5.0
    max_per_hour: int = 6
    max_buffer_bytes: int = 256 * 1024 * 1024
    status_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("pre_s", "post_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                raise ValueError(f"snapshot `{name}` = {v!r}: expected seconds >= 0")
        for name in ("max_per_hour", "max_buffer_bytes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"snapshot `{name}` = {v!r}: expected an integer >= 1")
        object.__setattr__(self, "status_names", tuple(self.status_names))


@dataclass
class Snapshot:
    """One snapshot: the window and its messages (log-time order of arrival)."""

    trigger_ns: int
    window_start_ns: int
    window_end_ns: int
    triggers: list[str] = field(default_factory=list)
    reason: str = ""
    messages: list[BufferedMessage] = field(default_factory=list)


class SnapshotBuffer:
    """Ring buffer + ERROR-transition trigger; see the module docstring."""

    def __init__(self, config: SnapshotConfig | None = None):
        if config is not None and not isinstance(config, SnapshotConfig):
            raise ValueError(f"SnapshotBuffer `config` = {config!r}: expected SnapshotConfig")
        self.config = config or SnapshotConfig()
        self._pre = int(round(self.config.pre_s * _NS))
        self._post = int(round(self.config.post_s * _NS))
        self._ring: deque[BufferedMessage] = deque()
        self._ring_bytes = 0
        self._levels: dict[str, int] = {}
        self._started: deque[int] = deque()
        self._open: Snapshot | None = None
        self._done: list[Snapshot] = []
        self.stats = {"triggered": 0, "suppressed": 0, "merged": 0, "evicted_by_size": 0,
                      "diagnostics_undecodable": 0}

    # -- data ------------------------------------------------------------------------
    def add(self, topic: str, log_time_ns: int, data: bytes,
            publish_time_ns: int | None = None) -> "list[Snapshot] | tuple":
        """Buffer one message; returns the snapshots completed by its arrival (a list, or
        an empty tuple in the common case)."""
        msg = BufferedMessage(log_time_ns, topic, data,
                              log_time_ns if publish_time_ns is None else publish_time_ns)
        snap = self._open
        if snap is not None:
            if log_time_ns > snap.window_end_ns:      # the window is over: hand it back
                self._open = None
                self._done.append(snap)
            elif log_time_ns >= snap.window_start_ns:
                snap.messages.append(msg)
        ring = self._ring
        ring.append(msg)
        self._ring_bytes += len(data)
        horizon = log_time_ns - self._pre
        while ring[0].log_time < horizon:
            self._ring_bytes -= len(ring.popleft().data)
        if self._ring_bytes > self.config.max_buffer_bytes:
            while self._ring_bytes > self.config.max_buffer_bytes and len(ring) > 1:
                self._ring_bytes -= len(ring.popleft().data)
                self.stats["evicted_by_size"] += 1
        if self._done:
            done, self._done = self._done, []
            return done
        return ()

    def poll(self, now_ns: int) -> list[Snapshot]:
        """Snapshots whose window ended before ``now_ns`` (call from a timer too)."""
        snap = self._open
        if snap is not None and now_ns > snap.window_end_ns:
            self._open = None
            self._done.append(snap)
        done, self._done = self._done, []
        return done

    def flush(self) -> list[Snapshot]:
        """Close the open window now (shutdown) and return all pending snapshots."""
        if self._open is not None:
            self._done.append(self._open)
            self._open = None
        done, self._done = self._done, []
        return done

    # -- triggers --------------------------------------------------------------------
    def trigger(self, t_ns: int, name: str = "", reason: str = "") -> Snapshot | None:
        """Start a snapshot at ``t_ns`` (or merge / suppress it).  Returns the snapshot
        when one was opened."""
        snap = self._open
        if snap is not None and t_ns <= snap.window_end_ns:
            snap.triggers.append(name)
            self.stats["merged"] += 1
            return None
        self._done.extend(self.poll(t_ns))
        started = self._started
        while started and started[0] <= t_ns - _HOUR_NS:
            started.popleft()
        if len(started) >= self.config.max_per_hour:
            self.stats["suppressed"] += 1
            return None
        started.append(t_ns)
        start = t_ns - self._pre
        snap = Snapshot(trigger_ns=t_ns, window_start_ns=start, window_end_ns=t_ns + self._post,
                        triggers=[name], reason=reason,
                        messages=[m for m in self._ring if m.log_time >= start])
        self._open = snap
        self.stats["triggered"] += 1
        return snap

    def on_diagnostics(self, log_time_ns: int, data: bytes) -> list[Snapshot]:
        """Inspect one ``DiagnosticArray`` (CDR); open a snapshot on an ERROR transition.

        Returns the snapshots opened (usually none).  Undecodable payloads are counted in
        ``stats["diagnostics_undecodable"]``.
        """
        try:
            _, statuses = decode_diagnostic_levels(data)
        except CdrError:
            self.stats["diagnostics_undecodable"] += 1
            return []
        opened = []
        wanted = self.config.status_names
        for st in statuses:
            if wanted and st.name not in wanted:
                continue
            prev = self._levels.get(st.name)
            self._levels[st.name] = st.level
            if st.level == LEVEL_ERROR and prev != LEVEL_ERROR:
                snap = self.trigger(log_time_ns, st.name, st.message)
                if snap is not None:
                    opened.append(snap)
        return opened

    @property
    def open_snapshot(self) -> Snapshot | None:
        return self._open

    @property
    def buffered(self) -> int:
        return len(self._ring)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "error"


def write_snapshot(snapshot: Snapshot, directory: str | Path,
                   topics: Mapping[str, tuple], *, compression: str = "zstd",
                   prefix: str = "snapshot") -> Path:
    """Write ``snapshot`` as a rosbag2 bag directory inside ``directory``.

    ``topics`` maps each topic to ``(schema, qos_profiles)`` as given to
    :meth:`BagWriter.add_topic`.  The bag is named
    ``<prefix>_<UTC trigger time>_<first status name>``; ``custom_data`` records the
    trigger time, window and trigger names.
    """
    from .writer import BagWriter

    directory = Path(directory)
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(snapshot.trigger_ns / _NS))
    stamp += f"_{snapshot.trigger_ns % _NS // 1_000_000:03d}"
    base = directory / f"{prefix}_{stamp}_{_safe(snapshot.triggers[0] if snapshot.triggers else '')}"
    path, k = base, 1
    while path.exists():
        path = base.with_name(f"{base.name}_{k}")
        k += 1
    custom = {"fdi_monitor.snapshot.trigger_ns": str(snapshot.trigger_ns),
              "fdi_monitor.snapshot.window_start_ns": str(snapshot.window_start_ns),
              "fdi_monitor.snapshot.window_end_ns": str(snapshot.window_end_ns),
              "fdi_monitor.snapshot.triggers": ",".join(snapshot.triggers),
              "fdi_monitor.snapshot.reason": snapshot.reason}
    with BagWriter(path, compression=compression, custom_data=custom,
                   max_chunk_age_s=None) as w:
        ids: dict[str, int] = {}
        for m in snapshot.messages:
            cid = ids.get(m.topic)
            if cid is None:
                if m.topic not in topics:
                    continue
                schema, qos = topics[m.topic]
                cid = ids[m.topic] = w.add_topic(m.topic, schema, qos)
            w.write(cid, m.log_time, m.data, m.publish_time)
    return path
