"""The process-wide state of the DDS backend: one domain participant and its configuration.

A :class:`Context` is what ``runtime.init()`` creates: the parsed ``--ros-args``, the
``ROS_DOMAIN_ID``, one Cyclone DDS ``DomainParticipant`` shared by every node of the process
(as rmw_cyclonedds has one per context), the topics, the ROS graph view
(:class:`~fdi_monitor.runtime.dds.graph.Graph`) and the SIGINT/SIGTERM handlers that turn a
signal into a shutdown request.  The Cyclone configuration follows
``ROS_AUTOMATIC_DISCOVERY_RANGE`` (:func:`discovery_config_xml`); the writers' and
readers' timing settings are explained in ``docs/runtime.md`` ("Dead subscribers").
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import weakref

from fdi_monitor.runtime import rosargs

__all__ = ["Context", "RuntimeShutdown", "discovery_config_xml", "domain_id_from_env"]


class RuntimeShutdown(RuntimeError):
    """Raised when using the runtime after :func:`fdi_monitor.runtime.shutdown`."""


#: Participant lease announced to every other participant (Cyclone's default is 10 s).
#: Two failures pull in opposite directions.  A SIGKILLed process stops acknowledging; a
#: reliable keep-all writer blocks once its history of unacknowledged samples is full (about
#: 3.5 s at 1 kHz) and stays blocked until the dead reader's lease expires: a long lease
#: stalls every subscriber.  A live process that stalls for longer than the lease (a loaded
#: machine, a debugger) is dropped by its writers, and what they wrote meanwhile is lost
#: without a trace: a short lease loses data.  3 s expires before the history fills at the
#: plants' rates (stall 9 ms measured) and lets a subscriber stall 2.5 s without losing a
#: sample (with 1 s it lost 3.2 s of recording); docs/runtime.md ("Dead subscribers").
LEASE_DURATION_S = 3.0
_LEASE_XML = f"<LeaseDuration>{LEASE_DURATION_S:g}s</LeaseDuration>"


def discovery_config_xml(range_: str | None = None) -> str:
    """Cyclone DDS configuration for ``ROS_AUTOMATIC_DISCOVERY_RANGE``.

    Parameters
    ----------
    range_ : str or None
        The variable's value; None reads the environment.

    Returns
    -------
    str
        A ``<CycloneDDS>`` XML fragment.  ``LOCALHOST`` (also for an unset variable,
        stricter than Jazzy's SUBNET default, and for unknown values, as rcl does):
        multicast off, participant index ``auto`` with ``MaxAutoParticipantIndex`` 32 and a
        unicast peer on 127.0.0.1 (as rmw_cyclonedds), and the loopback interface only so
        that no packet leaves the host.  ``SUBNET`` / ``SYSTEM_DEFAULT``: Cyclone's default
        discovery (multicast on the default interface).  ``OFF``: multicast off, no peers, a
        per-process discovery tag.  Every range adds the lease and verbosity settings of
        ``docs/runtime.md``.
    """
    value = (range_ if range_ is not None else os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
             ).strip().upper()
    if value == "":
        # Jazzy's rcl defaults to SUBNET when the variable is unset; this package defaults to
        # LOCALHOST on purpose so that nothing leaves the host unless asked for (SUBNET).
        value = "LOCALHOST"
    if value in ("SUBNET", "SYSTEM_DEFAULT"):
        return (f"<CycloneDDS><Domain id=\"any\"><Discovery>{_LEASE_XML}</Discovery>"
                "</Domain></CycloneDDS>")
    if value == "OFF":
        return ("<CycloneDDS><Domain id=\"any\"><General><AllowMulticast>false</AllowMulticast>"
                "<Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces></General>"
                "<Discovery><ParticipantIndex>none</ParticipantIndex>"
                f"<Tag>ros_discovery_off_{os.getpid()}</Tag>{_LEASE_XML}</Discovery>"
                "</Domain></CycloneDDS>")
    return ("<CycloneDDS><Domain id=\"any\"><General>"
            "<Interfaces><NetworkInterface address=\"127.0.0.1\"/></Interfaces>"
            "<AllowMulticast>false</AllowMulticast></General>"
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            "<MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
            f"<Peers><Peer address=\"127.0.0.1\"/></Peers>{_LEASE_XML}</Discovery>"
            "</Domain></CycloneDDS>")


def domain_id_from_env() -> int:
    """``ROS_DOMAIN_ID`` as an int (0 when unset).

    Raises
    ------
    ValueError
        If the variable is not an integer in [0, 232].
    """
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID={text!r}: expected an integer in [0, 232]") from None
    if not 0 <= value <= 232:
        raise ValueError(f"ROS_DOMAIN_ID={value}: expected an integer in [0, 232]")
    return value


class Context:
    """Process-wide DDS state: parsed ROS arguments, the participant, the graph, the nodes.

    Parameters
    ----------
    args : list of str or None
        A full argv (``sys.argv`` when None); ``--ros-args`` are parsed at once.

    Raises
    ------
    fdi_monitor.runtime.RosArgsError
        For malformed ROS arguments.
    """

    def __init__(self, args=None):
        self.args = rosargs.parse_ros_args(sys.argv if args is None else args)
        self.domain_id = domain_id_from_env()
        self._lock = threading.RLock()
        self._participant = None
        self._domain = None
        self._graph = None
        self._topics: dict = {}
        self._nodes: list = []
        self._shutdown = False
        self._shutdown_requested = False
        self._guards: "weakref.WeakSet" = weakref.WeakSet()
        self._prev_handlers: dict = {}
        self.signal_received = None

    # -- lifecycle
    def ok(self) -> bool:
        return not self._shutdown

    def ensure_ok(self) -> None:
        if self._shutdown:
            raise RuntimeShutdown("fdi_monitor.runtime was shut down; call runtime.init() again")

    @property
    def participant(self):
        """The DomainParticipant (created with the graph on first use)."""
        with self._lock:
            self.ensure_ok()
            if self._participant is None:
                self._create_participant()
            return self._participant

    @property
    def graph(self):
        """The :class:`~fdi_monitor.runtime.dds.graph.Graph` of this participant."""
        self.participant  # noqa: B018 - creates the graph with the participant
        return self._graph

    def _create_participant(self):
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import Domain, DomainParticipant

        from fdi_monitor.runtime.dds.graph import Graph

        config = discovery_config_xml()
        user_uri = os.environ.get("CYCLONEDDS_URI", "").strip()
        # Our fragment goes last so that a user CYCLONEDDS_URI cannot widen the discovery
        # range beyond what ROS_AUTOMATIC_DISCOVERY_RANGE asks for.
        self._domain = Domain(self.domain_id, (user_uri + "," if user_uri else "") + config)
        self._participant = DomainParticipant(
            self.domain_id, qos=Qos(Policy.Userdata(data=b"enclave=/;")))
        # the graph's readers exist from the start, so that the first query after start
        # already holds what discovery delivered meanwhile
        self._graph = Graph(self._participant)

    def topic(self, dds_name: str, msg_type):
        """The participant's Topic ``dds_name`` (one per name; the type must agree)."""
        from cyclonedds.topic import Topic

        with self._lock:
            existing = self._topics.get(dds_name)
            if existing is not None:
                if existing.data_type is not msg_type:
                    raise TypeError(f"topic {dds_name!r} already used with type "
                                    f"{existing.data_type.__ros_type__}, not {msg_type.__ros_type__}")
                return existing
            topic = Topic(self.participant, dds_name, msg_type)
            self._topics[dds_name] = topic
            return topic

    # -- nodes
    def add_node(self, node) -> None:
        with self._lock:
            self._nodes.append(node)

    def remove_node(self, node) -> None:
        with self._lock:
            if node in self._nodes:
                self._nodes.remove(node)
                self.publish_graph()

    def publish_graph(self) -> None:
        """Announce this process's nodes and their endpoints on ``ros_discovery_info``."""
        with self._lock:
            if self._graph is not None and not self._shutdown:
                self._graph.publish(self._nodes)

    # -- wake-ups and signals
    def register_guard(self, guard) -> None:
        self._guards.add(guard)

    def wake_all(self) -> None:
        for guard in list(self._guards):
            try:
                guard.set(True)
            except Exception:  # noqa: BLE001 - a deleted guard during shutdown is harmless
                pass

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM request a shutdown (the main thread only)."""
        if threading.current_thread() is not threading.main_thread():
            return

        def handler(signum, _frame):
            self.signal_received = signum
            self.request_shutdown()

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._prev_handlers[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):
                pass

    def restore_signal_handlers(self) -> None:
        for sig, prev in self._prev_handlers.items():
            try:
                signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
            except (ValueError, OSError, TypeError):
                pass
        self._prev_handlers.clear()

    def request_shutdown(self) -> None:
        """Ask spinning executors to return (signal handler and callback safe)."""
        self._shutdown_requested = True
        self.wake_all()

    @property
    def shutdown_requested(self) -> bool:
        return self._shutdown_requested or self._shutdown

    def shutdown(self) -> None:
        """Destroy every node, the graph and the participant (idempotent)."""
        with self._lock:
            if self._shutdown:
                return
            for node in list(self._nodes):
                node.destroy_node()
            self._shutdown = True
            self.wake_all()
            if self._graph is not None:
                self._graph.close()
            for topic in self._topics.values():
                topic.__del__()
            self._topics.clear()
            if self._participant is not None:
                self._participant.__del__()
            if self._domain is not None:
                self._domain.__del__()
            self._participant = self._domain = self._graph = None
            self.restore_signal_handlers()
