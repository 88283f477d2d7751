"""The ``bag_player`` node: publish a bag's messages at their recorded timing × a rate factor
(online replay, e.g. to feed a live observer node).

Run ``bag_player BAG --ros-args -p rate:=2.0`` (or ``-p bag:=BAG``), ``ros2 run fdi_monitor
bag_player ...`` under ROS 2, or ``python -m fdi_monitor.nodes.player BAG``.

* Messages are read with :class:`fdi_monitor.bag.BagReader` (log-time order; a torn bag
  plays up to its last complete chunk) and published as the recorded CDR bytes, unchanged
  (``publish(bytes)``), so header stamps are those of the recording.
* Message ``k`` is published at ``t_start + (log_time_k - log_time_0) / rate``; ``rate <= 0``
  publishes as fast as possible.  The player sleeps until each due time (no drift: due
  times are absolute), and counts messages published late by more than 10 ms.
* Each topic is published with the QoS recorded for it (first offered profile: its
  reliability and durability; keep-last ``max(depth, 1000)`` so a reliable reader that is a
  little slow does not lose data), unless ``qos`` names a runtime profile.
* ``wait_for_subscribers`` > 0: before starting, wait (up to ``wait_timeout`` s) until every
  played topic has that many subscribers.  At the end the player waits for reliable readers
  to acknowledge everything (DDS backend), then exits 0 (or loops with ``loop``).

Entry point: :func:`main` (the nodes package's ``entry.bag_player`` calls it).
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from fdi_monitor.bag import BagError, BagReader

__all__ = ["BagPlayer", "main", "player_main", "schedule"]

_NS = 1_000_000_000


def _due(t_start_ns: int, first_ns: int, log_time_ns: int, rate: float) -> int:
    """Due time of a message recorded at ``log_time_ns`` when the message recorded at
    ``first_ns`` is published at ``t_start_ns`` and time runs ``rate`` times faster."""
    if not rate > 0:
        return t_start_ns
    return t_start_ns + int((log_time_ns - first_ns) / rate)


def schedule(log_times_ns: Sequence[int], rate: float, t_start_ns: int) -> list[int]:
    """Due times (ns, on the caller's clock) of messages recorded at ``log_times_ns``,
    played ``rate`` times faster from ``t_start_ns`` (what :meth:`BagPlayer.play_once`
    follows)."""
    if not log_times_ns:
        return []
    return [_due(t_start_ns, log_times_ns[0], t, rate) for t in log_times_ns]


class BagPlayer:
    """Bag player node logic on the runtime; parameters in :data:`PARAMETERS`."""

    PARAMETERS = {
        "bag": ("", "bag directory or .mcap file to play (required; may also be given as the "
                    "first command-line argument)"),
        "rate": (1.0, "playback speed factor (2.0 = twice as fast); <= 0: as fast as possible"),
        "topics": ([""], "topics to play (string array); empty: all"),
        "topic_regex": ("", "regular expression (full match) of topics to play"),
        "start_offset": (0.0, "skip the first seconds of the bag"),
        "loop": (False, "play the bag again and again"),
        "qos": ("", "runtime QoS profile name for every publisher; empty: recorded QoS"),
        "wait_for_subscribers": (0, "wait until every topic has this many subscribers"),
        "wait_timeout": (10.0, "seconds to wait for subscribers before playing anyway"),
        "ack_timeout": (10.0, "seconds to wait at the end for reliable readers' "
                              "acknowledgements (DDS backend)"),
    }

    def __init__(self, node: Any, runtime: Any, bag_default: str = ""):
        self.node = node
        self.runtime = runtime
        self.logger = node.get_logger()
        defaults = dict(self.PARAMETERS)
        if bag_default:
            defaults["bag"] = (bag_default, defaults["bag"][1])
        p = {name: node.declare_parameter(name, default, description=desc).value
             for name, (default, desc) in defaults.items()}
        self.params = p
        if not p["bag"]:
            raise runtime.ParameterError("bag_player parameter `bag` is empty: give the bag "
                                         "path (bag_player BAG or -p bag:=BAG)")
        try:
            self.reader = BagReader(p["bag"])
        except BagError as err:
            raise runtime.ParameterError(f"bag_player parameter `bag`: {err}") from None
        if self.reader.truncated:
            self.logger.warning(f"{self.reader.truncation_message()}; playing what is readable")
        wanted = {t for t in p["topics"] if t}
        regex = re.compile(p["topic_regex"]) if p["topic_regex"] else None
        self.topics = []
        for name, info in sorted(self.reader.topics.items()):
            if (wanted or regex) and not (name in wanted or (regex and regex.fullmatch(name))):
                continue
            self.topics.append(name)
        self.publishers: dict[str, Any] = {}
        for name in self.topics:
            info = self.reader.topics[name]
            try:
                cls = runtime.message_class(info.type)
            except (KeyError, ValueError, TypeError):
                cls = None
            if cls is None:
                self.logger.warning(f"topic {name}: type {info.type} unknown to the runtime; "
                                    f"not played")
                continue
            self.publishers[name] = node.create_publisher(cls, name, self._qos(info))
        self.published = 0
        self.late = 0

    def _qos(self, info: Any) -> Any:
        q = self.runtime.qos
        if self.params["qos"]:
            return q.profile(self.params["qos"])
        if not info.offered_qos_profiles:
            return q.DEFAULT.with_(depth=1000)
        o = info.offered_qos_profiles[0]
        return q.QoSProfile(
            reliability=o.reliability if o.reliability in ("reliable", "best_effort")
            else "reliable",
            durability=o.durability if o.durability in ("volatile", "transient_local")
            else "volatile",
            history="keep_last", depth=max(int(o.depth or 0), 1000))

    def wait_for_subscribers(self) -> bool:
        need = int(self.params["wait_for_subscribers"])
        if need <= 0:
            return True
        end = time.monotonic() + float(self.params["wait_timeout"])
        while time.monotonic() < end and self.runtime.ok():
            if all(p.get_subscription_count() >= need for p in self.publishers.values()):
                return True
            time.sleep(0.05)
        self.logger.warning(f"not every topic has {need} subscriber(s) after "
                            f"{self.params['wait_timeout']} s; playing anyway")
        return False

    def play_once(self) -> int:
        """Play the bag once; returns the number of messages published."""
        rate = float(self.params["rate"])
        start = None
        offset = int(float(self.params["start_offset"]) * _NS)
        t_start = time.monotonic_ns()
        first = None
        n = 0
        pubs = self.publishers
        for msg in self.reader.messages(topics=list(pubs)):
            if not self.runtime.ok():
                break
            if start is None:
                start = msg.timestamp
            if msg.timestamp - start < offset:
                continue
            if first is None:
                first = msg.timestamp
                t_start = time.monotonic_ns()
            if rate > 0:
                delay = _due(t_start, first, msg.timestamp, rate) - time.monotonic_ns()
                if delay > 0:
                    time.sleep(delay / _NS)
                elif delay < -10_000_000:
                    self.late += 1
            pubs[msg.topic].publish(msg.data)
            n += 1
        self.published += n
        return n

    def finish(self) -> None:
        timeout = float(self.params["ack_timeout"])
        from fdi_monitor import runtime

        for name, pub in self.publishers.items():
            if not runtime.wait_for_acknowledgments(pub, timeout):
                self.logger.warning(f"{name}: not every reliable reader acknowledged within "
                                    f"{timeout} s")


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point of the ``bag_player`` executable; returns the exit code.

    ``args`` is a full argv (default ``sys.argv``); a first non-ROS argument is the bag.
    """
    from fdi_monitor import runtime

    argv = list(sys.argv if args is None else args)
    user = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    bag_default = user[0] if user and not user[0].startswith("-") else ""
    if any(a in ("-h", "--help") for a in user):
        print(__doc__)
        for name, (default, desc) in BagPlayer.PARAMETERS.items():
            print(f"  {name} (default {default!r}): {desc}")
        return 0
    try:
        runtime.init(argv)
    except runtime.RosArgsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    runtime.announce_backend("bag_player")
    code = 0
    try:
        node = runtime.create_node("bag_player")
        player = BagPlayer(node, runtime, bag_default=str(Path(bag_default)) if bag_default
                           else "")
        player.wait_for_subscribers()
        t0 = time.monotonic()
        while runtime.ok():
            player.play_once()
            if not player.params["loop"]:
                break
        player.finish()
        node.get_logger().info(
            f"published {player.published} messages on {len(player.publishers)} topics in "
            f"{time.monotonic() - t0:.2f} s ({player.late} late by > 10 ms)")
    except runtime.ParameterError as err:
        print(f"error: {err}", file=sys.stderr)
        code = 2
    finally:
        runtime.shutdown()
    return code


#: Name the nodes helper's ``entry.bag_player`` may call.
player_main = main

if __name__ == "__main__":
    sys.exit(main())
