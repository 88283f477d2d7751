"""The ``recorder`` node: record topics into a rosbag2-compatible MCAP bag, with
fault-triggered snapshots.

Run ``recorder --ros-args -p output:=run1 -p topic_regex:='/dfim/.*'`` (console script),
``ros2 run fdi_monitor recorder ...`` under ROS 2, or ``python -m fdi_monitor.nodes.recorder``.

How it works
------------
* Every ``discovery_period`` s the node lists the graph's topics
  (``get_topic_names_and_types``) and subscribes to each new topic that matches the
  selection (``topics`` list and/or ``topic_regex``, minus ``exclude_regex``; nothing given
  means all topics) and that has at least one publisher.
* Subscriptions are ``raw=True``: the callback receives the CDR bytes the middleware
  received and they go into the bag unchanged (no deserialisation, no re-serialisation).
  Log time = receive time (``time.time_ns()``), as rosbag2.
* Subscription QoS follows the publishers, as rosbag2 does: reliable unless some publisher
  is best effort, transient local only if every publisher is, and ``keep_all`` history
  so that a burst never overwrites unread samples.  The publishers' offered QoS are stored
  per topic (``offered_qos_profiles`` in the channel metadata and ``metadata.yaml``).
* SIGINT/SIGTERM: the node stops taking new work, drains what the middleware already
  holds, writes pending snapshots, closes the bag (summary, footer, ``metadata.yaml``) and
  exits 0.  After SIGKILL the bag is readable up to its last complete chunk; see
  ``fdi-monitor bag-recover`` in ``docs/recorder.md``.
* Snapshots (``snapshot.enabled``): a ring buffer of the last ``snapshot.pre_s`` seconds;
  when a ``DiagnosticStatus`` on ``snapshot.diagnostics_topic`` goes to ERROR a separate bag
  holding ``[t - pre_s, t + post_s]`` is written to ``snapshot.directory``, at most
  ``snapshot.max_per_hour`` per hour (:mod:`fdi_monitor.bag.snapshot`).

Entry point: :func:`main` (the nodes package's ``entry.recorder`` calls it).
"""
from __future__ import annotations

import queue
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from fdi_monitor.bag import (BagWriter, QosProfile, SnapshotBuffer, SnapshotConfig,
                             schema_from_class, write_snapshot)
from fdi_monitor.bag.schema import MessageSchema

__all__ = ["TopicSelector", "RecorderCore", "RecorderNode", "main", "recorder_main",
           "default_output_name"]


def default_output_name(now: float | None = None) -> str:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` (local time), the name ``ros2 bag record`` uses."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S", time.localtime(now))


class TopicSelector:
    """Which topics to record.

    Parameters
    ----------
    topics : sequence of str
        Exact topic names (empty strings ignored).
    regex : str
        Python regular expression that must match the whole topic name (``re.fullmatch``).
    exclude : str
        Regular expression of topics never recorded (takes precedence).

    A topic is recorded when it is listed or matches ``regex``; with neither given, every
    topic is recorded.
    """

    def __init__(self, topics: Sequence[str] = (), regex: str = "", exclude: str = ""):
        self.topics = {t for t in topics if t}
        for t in self.topics:
            if not t.startswith("/"):
                raise ValueError(f"recorder `topics` entry {t!r}: expected an absolute topic "
                                 f"name starting with '/'")
        try:
            self.regex = re.compile(regex) if regex else None
        except re.error as err:
            raise ValueError(f"recorder `topic_regex` = {regex!r}: not a valid regular "
                             f"expression ({err})") from None
        try:
            self.exclude = re.compile(exclude) if exclude else None
        except re.error as err:
            raise ValueError(f"recorder `exclude_regex` = {exclude!r}: not a valid regular "
                             f"expression ({err})") from None

    @property
    def records_all(self) -> bool:
        return not self.topics and self.regex is None

    def __call__(self, topic: str) -> bool:
        if self.exclude is not None and self.exclude.fullmatch(topic):
            return False
        if self.records_all:
            return True
        return topic in self.topics or (self.regex is not None
                                        and self.regex.fullmatch(topic) is not None)


@dataclass
class _Route:
    topic: str
    channel: int | None      # channel in the main bag, None when not recorded there
    to_ring: bool
    is_diagnostics: bool
    count: int = 0


class RecorderCore:
    """Recording logic without middleware: topics -> bag writer, ring buffer, snapshots.

    Parameters
    ----------
    writer : BagWriter or None
        Main bag (``None``: snapshots only).
    snapshot : SnapshotConfig or None
        Snapshot settings (``None``: no snapshots).
    snapshot_dir : Path
        Where snapshot bags go (created on first use).
    diagnostics_topic : str
        Topic whose ``DiagnosticArray`` messages trigger snapshots.
    compression : str
        Compression of snapshot bags.
    log : callable, optional
        ``log(level, text)`` with level ``"info"``, ``"warning"`` or ``"error"``.
    clock : callable, optional
        Returns ns (log time); default ``time.time_ns``.
    """

    def __init__(self, writer: BagWriter | None, snapshot: SnapshotConfig | None = None,
                 snapshot_dir: Path | str = "snapshots", diagnostics_topic: str = "/diagnostics",
                 compression: str = "zstd", log: Callable[[str, str], None] | None = None,
                 clock: Callable[[], int] = time.time_ns):
        self.writer = writer
        self.ring = SnapshotBuffer(snapshot) if snapshot is not None else None
        self.snapshot_dir = Path(snapshot_dir)
        self.diagnostics_topic = diagnostics_topic
        self.compression = compression
        self.log = log or (lambda level, text: None)
        self.clock = clock
        self.routes: dict[str, _Route] = {}
        self.topic_specs: dict[str, tuple[MessageSchema, list[QosProfile]]] = {}
        self.snapshots_written: list[Path] = []
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._closed = False

    def add_topic(self, topic: str, schema: MessageSchema, qos: Sequence[QosProfile],
                  record: bool = True) -> Callable[[bytes], None]:
        """Register ``topic``; returns the callback that takes one message's CDR bytes."""
        qos = list(qos)
        channel = self.writer.add_topic(topic, schema, qos) if (record and self.writer) else None
        is_diag = self.ring is not None and topic == self.diagnostics_topic
        route = _Route(topic, channel, self.ring is not None and record, is_diag)
        self.routes[topic] = route
        self.topic_specs[topic] = (schema, qos)
        return self._make_callback(route)

    def _make_callback(self, route: _Route) -> Callable[[bytes], None]:
        # Specialised closures: the common case (bag only) does one clock read, one write
        # and one increment per message.
        clock = self.clock
        topic = route.topic
        writer = self.writer
        ring = self.ring
        cid = route.channel

        if cid is not None and not route.to_ring and not route.is_diagnostics:
            write = writer.write

            def on_message(data: bytes) -> None:
                write(cid, clock(), data)
                route.count += 1
            return on_message

        def on_message_full(data: bytes) -> None:
            t = clock()
            if cid is not None:
                writer.write(cid, t, data)
            route.count += 1
            if ring is not None:
                done = ring.add(topic, t, data) if route.to_ring else ring.poll(t)
                if route.is_diagnostics:
                    for snap in ring.on_diagnostics(t, data):
                        self.log("warning", f"snapshot opened at ERROR of "
                                            f"{', '.join(snap.triggers)}: {snap.reason}")
                if done:
                    self._submit(done)
        return on_message_full

    def tick(self, now_ns: int | None = None) -> None:
        """Periodic work: flush old chunks, finish snapshot windows."""
        now = self.clock() if now_ns is None else now_ns
        if self.writer is not None:
            self.writer.maybe_flush(now)
        if self.ring is not None:
            done = self.ring.poll(now)
            if done:
                self._submit(done)

    # Snapshot bags are written by one background thread so that a 15 s window at 1 kHz
    # does not stall the recording callbacks.
    def _submit(self, snaps) -> None:
        if self._queue is None:
            self._queue = queue.Queue()
            self._thread = threading.Thread(target=self._snapshot_worker,
                                            name="snapshot-writer", daemon=True)
            self._thread.start()
        for s in snaps:
            self._queue.put(s)

    def _snapshot_worker(self) -> None:
        while True:
            snap = self._queue.get()
            if snap is None:
                return
            try:
                self.snapshot_dir.mkdir(parents=True, exist_ok=True)
                path = write_snapshot(snap, self.snapshot_dir, self.topic_specs,
                                      compression=self.compression)
                self.snapshots_written.append(path)
                self.log("info", f"snapshot written: {path} ({len(snap.messages)} messages, "
                                 f"triggers {', '.join(snap.triggers)})")
            except Exception as err:  # noqa: BLE001 - a failed snapshot must not stop recording
                self.log("error", f"snapshot at {snap.trigger_ns} ns could not be written: {err}")

    @property
    def counts(self) -> dict[str, int]:
        return {t: r.count for t, r in self.routes.items()}

    def close(self) -> dict | None:
        """Finish: write pending snapshots (windows cut at shutdown), close the bag."""
        if self._closed:
            return None
        self._closed = True
        if self.ring is not None:
            pending = self.ring.flush()
            if pending:
                self._submit(pending)
            stats = self.ring.stats
            if stats["suppressed"] or stats["merged"] or stats["evicted_by_size"]:
                self.log("info", f"snapshot statistics: {stats}")
        if self._queue is not None:
            self._queue.put(None)
            self._thread.join()
        return self.writer.close() if self.writer is not None else None


# ------------------------------------------------------------------------------ QoS
def _policy_name(policy: Any) -> str:
    """Lower-case policy name from an rclpy enum, a cyclonedds policy or a string."""
    if isinstance(policy, str):
        return policy.lower()
    name = getattr(policy, "name", None)           # rclpy enums: RELIABLE, KEEP_LAST ...
    if isinstance(name, str):
        return name.lower()
    text = type(policy).__name__                    # cyclonedds: Reliability.BestEffort ...
    text = repr(policy) if text in ("type", "object") else text
    text = text.split("(")[0].split(".")[-1]
    return re.sub(r"(?<!^)(?=[A-Z])", "_", text).lower()


def offered_qos(node: Any, topic: str) -> list[QosProfile]:
    """QoS profiles offered by the publishers of ``topic`` (empty if none is known).

    ``node.get_publishers_info_by_topic`` is rclpy's graph query; the DDS backend's node
    has the same method (``docs/runtime.md``), its profiles use lower-case strings."""
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        p = info.qos_profile
        out.append(QosProfile(history=_policy_name(p.history), depth=int(p.depth),
                              reliability=_policy_name(p.reliability),
                              durability=_policy_name(p.durability)))
    return out


def subscription_qos(offered: Sequence[QosProfile], runtime_qos: Any) -> Any:
    """rosbag2's adaptation: reliable unless a publisher is best effort; transient local
    only if all publishers are; keep_all so a burst never overwrites unread samples."""
    reliability = ("best_effort" if any(q.reliability == "best_effort" for q in offered)
                   else "reliable")
    durability = ("transient_local" if offered and all(q.durability == "transient_local"
                                                       for q in offered) else "volatile")
    return runtime_qos.QoSProfile(reliability=reliability, durability=durability,
                                  history="keep_all", depth=0)


# ------------------------------------------------------------------------------ node
class RecorderNode:
    """The recorder node on the runtime (rclpy or Cyclone DDS backend).

    Parameters are declared on ``node`` (see :data:`PARAMETERS` and ``docs/recorder.md``).
    """

    PARAMETERS = {
        "output": ("", "bag directory to create, or a path ending in .mcap for a bare MCAP "
                       "file; empty: rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory"),
        "topics": ([""], "exact topic names to record (string array; empty entries ignored)"),
        "topic_regex": ("", "regular expression (full match) of topics to record; with "
                            "`topics` also empty every topic is recorded"),
        "exclude_regex": ("", "regular expression (full match) of topics never recorded"),
        "compression": ("zstd", "MCAP chunk compression: zstd, lz4 or none"),
        "chunk_size": (1 << 20, "uncompressed MCAP chunk size in bytes"),
        "max_chunk_age": (1.0, "close a chunk after this many seconds so that at most this "
                               "much is lost on SIGKILL; 0 disables"),
        "discovery_period": (0.5, "seconds between two looks at the graph for new topics"),
        "record_bag": (True, "write the main bag; false records snapshots only"),
        "max_duration": (0.0, "stop after this many seconds (0: until SIGINT/SIGTERM)"),
        "snapshot.enabled": (False, "write fault-triggered snapshot bags"),
        "snapshot.directory": ("", "where snapshot bags go; empty: <output>_snapshots"),
        "snapshot.pre_s": (10.0, "N: seconds kept before the ERROR transition"),
        "snapshot.post_s": (5.0, "M: seconds recorded after it"),
        "snapshot.max_per_hour": (6, "cap on snapshots started in any sliding hour"),
        "snapshot.max_buffer_mb": (256.0, "cap on the ring buffer payload (MiB)"),
        "snapshot.diagnostics_topic": ("/diagnostics", "DiagnosticArray topic that triggers"),
        "snapshot.status_names": ([""], "DiagnosticStatus names that trigger; empty: all"),
    }

    def __init__(self, node: Any, runtime: Any):
        self.node = node
        self.runtime = runtime
        self.logger = node.get_logger()
        p = {name: node.declare_parameter(name, default, description=desc).value
             for name, (default, desc) in self.PARAMETERS.items()}
        self.params = p
        compression = str(p["compression"]).lower()
        if compression not in ("zstd", "lz4", "none"):
            raise runtime.ParameterError(f"recorder parameter `compression` = "
                                         f"{p['compression']!r}: expected zstd, lz4 or none")
        if not p["discovery_period"] > 0:
            raise runtime.ParameterError(f"recorder parameter `discovery_period` = "
                                         f"{p['discovery_period']!r}: expected seconds > 0")
        try:
            self.selector = TopicSelector(p["topics"], p["topic_regex"], p["exclude_regex"])
            snap_cfg = None
            if p["snapshot.enabled"]:
                snap_cfg = SnapshotConfig(
                    pre_s=float(p["snapshot.pre_s"]), post_s=float(p["snapshot.post_s"]),
                    max_per_hour=int(p["snapshot.max_per_hour"]),
                    max_buffer_bytes=int(float(p["snapshot.max_buffer_mb"]) * 1024 * 1024),
                    status_names=tuple(s for s in p["snapshot.status_names"] if s))
        except ValueError as err:
            raise runtime.ParameterError(str(err)) from None
        output = Path(p["output"] or default_output_name())
        self.output = output
        writer = None
        if p["record_bag"]:
            age = float(p["max_chunk_age"])
            writer = BagWriter(output, compression=compression, chunk_size=int(p["chunk_size"]),
                               max_chunk_age_s=age if age > 0 else None,
                               library="fdi_monitor recorder")
        snap_dir = Path(p["snapshot.directory"] or f"{output.with_suffix('')}_snapshots")
        self.core = RecorderCore(writer, snap_cfg, snap_dir,
                                 str(p["snapshot.diagnostics_topic"]), compression,
                                 log=self._log)
        self.subscriptions: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._t_start = time.monotonic()
        self.stop_requested = False
        self.discover()
        node.create_timer(float(p["discovery_period"]), self._on_timer)
        what = "all topics" if self.selector.records_all else \
            f"topics {sorted(self.selector.topics)} regex {p['topic_regex']!r}"
        self.logger.info(f"recording {what} to {output if writer else '(snapshots only)'} "
                         f"[{compression}]")

    def _log(self, level: str, text: str) -> None:
        getattr(self.logger, level)(text)

    def _wanted(self, topic: str) -> tuple[bool, bool]:
        """(record in the main bag, needed for the snapshot trigger)."""
        record = self.selector(topic)
        trigger = self.core.ring is not None and topic == self.core.diagnostics_topic
        return record, trigger

    def discover(self) -> int:
        """Subscribe to new matching topics; returns how many were added."""
        added = 0
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions or topic in self._skipped:
                continue
            record, trigger = self._wanted(topic)
            if not (record or trigger):
                continue
            offered = offered_qos(self.node, topic)
            if not offered and not self._has_publisher(topic):
                continue   # only subscribers so far: wait for a publisher
            if len(types) != 1:
                self.logger.warning(f"topic {topic} has several types {types}: recording "
                                    f"{types[0]} only")
            try:
                cls = self.runtime.message_class(types[0])
            except (KeyError, AttributeError, ValueError, TypeError):
                cls = None
            if cls is None:
                self.logger.warning(f"topic {topic}: type {types[0]} is unknown to the runtime;"
                                    f" not recorded")
                self._skipped.add(topic)
                continue
            schema = schema_from_class(cls)
            callback = self.core.add_topic(topic, schema, offered, record=record)
            qos = subscription_qos(offered, self.runtime.qos)
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, callback, qos, raw=True)
            self.logger.info(f"subscribed to {topic} [{schema.name}] "
                             f"{qos.reliability}/{qos.durability}")
            added += 1
        return added

    def _has_publisher(self, topic: str) -> bool:
        try:
            return self.node.count_publishers(topic) > 0
        except Exception:  # noqa: BLE001 - backends without count_publishers
            return True

    def _on_timer(self) -> None:
        self.discover()
        self.core.tick()
        limit = float(self.params["max_duration"])
        if limit > 0 and time.monotonic() - self._t_start >= limit:
            self.stop_requested = True

    def close(self) -> dict | None:
        info = self.core.close()
        total = sum(self.core.counts.values())
        self.logger.info(f"recorded {total} messages on {len(self.core.routes)} topics"
                         + (f" -> {self.output}" if self.core.writer else "")
                         + (f"; {len(self.core.snapshots_written)} snapshots"
                            if self.core.ring is not None else ""))
        return info


def _spin_until_stopped(runtime: Any, node: Any, rec: RecorderNode, stop: threading.Event
                        ) -> None:
    while not stop.is_set() and not rec.stop_requested and runtime.ok():
        runtime.spin_once(node, timeout_sec=0.1)


def _drain(runtime: Any, node: Any, rec: RecorderNode, quiet_s: float = 0.2,
           limit_s: float = 3.0) -> None:
    """Deliver what the middleware already holds: spin until no message arrived for
    ``quiet_s`` (bounded by ``limit_s``)."""
    end = time.monotonic() + limit_s
    last = sum(rec.core.counts.values())
    quiet_since = time.monotonic()
    while time.monotonic() < end and runtime.ok():
        runtime.spin_once(node, timeout_sec=0.05)
        now_total = sum(rec.core.counts.values())
        if now_total != last:
            last, quiet_since = now_total, time.monotonic()
        elif time.monotonic() - quiet_since >= quiet_s:
            break


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point of the ``recorder`` executable; returns the exit code.

    ``args`` is a full argv (default ``sys.argv``), ROS arguments after ``--ros-args``.
    """
    from fdi_monitor import runtime

    argv = list(sys.argv if args is None else args)
    try:
        runtime.init(argv)
    except runtime.RosArgsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    runtime.announce_backend("recorder")
    # Our own SIGINT/SIGTERM handlers: the runtime's would make the executor return in the
    # middle of a batch of taken samples; ours only set a flag, the loop below stops
    # between two spins, then drains the middleware before closing the bag.
    stop = threading.Event()
    previous = {}

    def on_signal(signum, _frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except (ValueError, OSError):
            pass
    code = 0
    rec = None
    try:
        node = runtime.create_node("recorder")
        rec = RecorderNode(node, runtime)
        _spin_until_stopped(runtime, node, rec, stop)
        _drain(runtime, node, rec)
    except (runtime.ParameterError, runtime.RosNameError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        code = 2
    finally:
        try:
            if rec is not None:
                rec.close()
        finally:
            # give the runtime its handlers back first: its shutdown restores the originals
            for sig, prev in previous.items():
                try:
                    signal.signal(sig, prev)
                except (ValueError, OSError, TypeError):
                    pass
            runtime.shutdown()
    return code


#: Name the nodes helper's ``entry.recorder`` may call.
recorder_main = main

if __name__ == "__main__":
    sys.exit(main())
