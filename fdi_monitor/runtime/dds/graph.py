"""The ROS graph as the DDS backend sees it: nodes, their endpoints, topics, types and QoS.

ROS 2 builds its graph from two sources, and so does this module:

* DDS discovery (the ``DCPSParticipant``, ``DCPSPublication`` and ``DCPSSubscription``
  builtin topics) gives every participant and every reader and writer with its topic, type,
  QoS and USER_DATA (where ROS 2 puts ``typehash=RIHS01_…;``);
* ``ros_discovery_info`` (``rmw_dds_common/msg/ParticipantEntitiesInfo``) gives, per
  participant, the nodes it holds and the GIDs of their readers and writers.  Every
  participant writes one sample whenever its nodes change (keep-last 1, transient local).
  The topic is keyless, so the reader keeps all samples and :class:`Graph` keeps the latest
  one *per participant GID*, dropping participants that discovery no longer reports alive,
  as rmw_dds_common's graph cache does.

ROS names are the DDS names demangled: topic ``rt/x`` is ``/x``; type
``pkg::msg::dds_::Name_`` is ``pkg/msg/Name``.
"""
from __future__ import annotations

import enum
import threading

from fdi_monitor.runtime import dds_msgs, qos as qos_mod

__all__ = ["Graph", "TopicEndpointInfo", "TopicEndpointTypeEnum", "NODE_NAME_UNKNOWN",
           "NODE_NAMESPACE_UNKNOWN", "qos_profile_from_dds", "demangle_topic", "demangle_type",
           "names_and_types"]

_INFINITE_NS = 2**63 - 1
_READ_ALL = 100_000

#: rmw_dds_common's names for an endpoint no node has announced (a plain DDS entity).
NODE_NAME_UNKNOWN = "_NODE_NAME_UNKNOWN_"
NODE_NAMESPACE_UNKNOWN = "_NODE_NAMESPACE_UNKNOWN_"


def gid_of(entity) -> list:
    """The 16-byte DDS GUID of a cyclonedds entity as a list of ints (a ROS 2 Jazzy GID)."""
    return list(entity.get_guid().bytes)


class TopicEndpointTypeEnum(enum.IntEnum):
    """rclpy.topic_endpoint_info.TopicEndpointTypeEnum (rmw_endpoint_type_t values)."""

    INVALID = 0
    PUBLISHER = 1
    SUBSCRIPTION = 2


class TopicEndpointInfo:
    """One publisher or subscription of a topic, shaped like rclpy's ``TopicEndpointInfo``.

    Attributes
    ----------
    node_name, node_namespace : str
        The node that announced the endpoint on ``ros_discovery_info``;
        ``_NODE_NAME_UNKNOWN_`` / ``_NODE_NAMESPACE_UNKNOWN_`` for a DDS entity no node
        announced (rmw_dds_common's convention).
    topic_type : str
        ROS type name (``geometry_msgs/msg/Vector3Stamped``); the DDS type name if it is
        not a ROS type.
    topic_type_hash : str
        ``RIHS01_<hex>`` from the endpoint's USER_DATA, ``""`` if it carries none (rclpy
        gives a ``TypeHash`` object; here the REP 2011 string form).
    endpoint_type : TopicEndpointTypeEnum
    endpoint_gid : list of int
        The 16-byte DDS GUID (Jazzy's GID size), as rclpy gives it.
    qos_profile : fdi_monitor.runtime.qos.QoSProfile
        What the endpoint offers (writer) or requests (reader) in discovery, see
        :func:`qos_profile_from_dds`.
    """

    __slots__ = ("node_name", "node_namespace", "topic_type", "topic_type_hash",
                 "endpoint_type", "endpoint_gid", "qos_profile")

    def __init__(self, node_name, node_namespace, topic_type, topic_type_hash, endpoint_type,
                 endpoint_gid, qos_profile):
        self.node_name = node_name
        self.node_namespace = node_namespace
        self.topic_type = topic_type
        self.topic_type_hash = topic_type_hash
        self.endpoint_type = endpoint_type
        self.endpoint_gid = endpoint_gid
        self.qos_profile = qos_profile

    def __repr__(self):
        return (f"TopicEndpointInfo(node_name={self.node_name!r}, node_namespace="
                f"{self.node_namespace!r}, topic_type={self.topic_type!r}, endpoint_type="
                f"{self.endpoint_type.name}, qos_profile={self.qos_profile!r})")


def qos_profile_from_dds(q) -> "qos_mod.QoSProfile":
    """The :class:`~fdi_monitor.runtime.qos.QoSProfile` a discovered endpoint announced.

    Parameters
    ----------
    q : cyclonedds.core.Qos
        The QoS of a ``DCPSPublication`` / ``DCPSSubscription`` sample.

    Returns
    -------
    QoSProfile
        Reliability, durability, deadline, lifespan and liveliness lease as announced (a
        policy that is absent takes its DDS default: reliable for a writer, volatile,
        infinite durations, which are ``None``).  History is not part of standard DDS
        discovery: Cyclone announces it, other vendors (Fast DDS, hence rclpy's default
        RMW) do not; then ``history="unknown"`` and ``depth=0``, what rmw reports
        (``RMW_QOS_POLICY_HISTORY_UNKNOWN``), never a guessed keep-last 1.
    """
    from cyclonedds.core import Policy

    def get(policy_cls):
        try:
            return q[policy_cls]
        except (KeyError, TypeError, IndexError):
            return None

    def seconds(policy, attr):
        value = getattr(policy, attr, None) if policy is not None else None
        return None if value is None or value >= _INFINITE_NS else value / 1e9

    def kind(policy, default):
        # cyclonedds policy classes are named e.g. "Reliability.BestEffort", "KeepAll"
        return type(policy).__name__.split(".")[-1] if policy is not None else default

    hist = get(Policy.History)
    if hist is None:
        history, depth = "unknown", 0
    elif kind(hist, "") == "KeepAll":
        history, depth = "keep_all", 0
    else:
        history, depth = "keep_last", max(1, int(getattr(hist, "depth", 1) or 1))
    return qos_mod.QoSProfile(
        reliability="best_effort" if kind(get(Policy.Reliability), "Reliable") == "BestEffort"
        else "reliable",
        durability="transient_local" if kind(get(Policy.Durability), "Volatile") == "TransientLocal"
        else "volatile",
        history=history, depth=depth,
        deadline=seconds(get(Policy.Deadline), "deadline"),
        lifespan=seconds(get(Policy.Lifespan), "lifespan"),
        liveliness_lease=seconds(get(Policy.Liveliness), "lease_duration"))


def type_hash_of(q) -> str:
    """``RIHS01_<hex>`` from a discovered endpoint's USER_DATA (``""`` if it carries none)."""
    from cyclonedds.core import Policy

    try:
        data = q[Policy.Userdata].data
    except (KeyError, TypeError, IndexError, AttributeError):
        return ""
    for item in bytes(data or b"").decode("ascii", "replace").split(";"):
        if item.startswith("typehash="):
            return item[len("typehash="):]
    return ""


def demangle_topic(dds_topic: str) -> str | None:
    """``rt/x`` → ``/x``; None for a topic that is not a ROS topic."""
    return dds_topic[2:] if dds_topic.startswith("rt/") else None


def demangle_type(dds_type: str) -> str | None:
    """``pkg::msg::dds_::Name_`` → ``pkg/msg/Name``; None for a type that is not a ROS type."""
    parts = dds_type.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return None


def names_and_types(endpoints, no_demangle: bool = False) -> list:
    """``[(topic, [types])]`` of endpoints ``[(dds topic, dds type, ...)]``, sorted.

    Non-ROS topics and types are left out unless ``no_demangle`` (then the DDS names are
    given as they are).
    """
    table: dict = {}
    for topic, type_name, *_ in endpoints:
        if no_demangle:
            table.setdefault(topic, set()).add(type_name)
            continue
        name, type_ = demangle_topic(topic), demangle_type(type_name)
        if name is None or type_ is None:
            continue
        table.setdefault(name, set()).add(type_)
    return sorted((name, sorted(types)) for name, types in table.items())


class Graph:
    """Discovery readers and the ``ros_discovery_info`` writer of one participant.

    Parameters
    ----------
    participant : cyclonedds.domain.DomainParticipant
        Every reader and the writer are created here, at once.
    """

    def __init__(self, participant):
        from cyclonedds.builtin import (BuiltinDataReader, BuiltinTopicDcpsParticipant,
                                        BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription)
        from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self._lock = threading.RLock()
        self._gid = gid_of(participant)
        info_type = dds_msgs.ParticipantEntitiesInfo
        self._info_topic = Topic(participant, "ros_discovery_info", info_type)
        writer_history = Policy.History.KeepLast(1)
        self._info_writer = DataWriter(participant, self._info_topic, Qos(
            writer_history, Policy.Reliability.Reliable(max_blocking_time=_INFINITE_NS),
            Policy.Durability.TransientLocal,
            Policy.DurabilityService(cleanup_delay=0, history=writer_history, max_samples=-1,
                                     max_instances=-1, max_samples_per_instance=-1),
            Policy.WriterDataLifecycle(autodispose=False),
            Policy.Userdata(data=f"typehash={info_type.__type_hash__};".encode()),
            Policy.DataRepresentation(use_cdrv0_representation=True)))
        # keyless topic: a keep-last-1 reader would hold one participant's sample in all;
        # keep all and reduce to the latest sample per participant GID on each query
        self._info_reader = DataReader(participant, self._info_topic, Qos(
            Policy.History.KeepAll, Policy.Reliability.Reliable(max_blocking_time=_INFINITE_NS),
            Policy.Durability.TransientLocal,
            Policy.DataRepresentation(use_cdrv0_representation=True)))
        self._infos: dict = {}     # participant GID bytes -> latest ParticipantEntitiesInfo
        self._participants = BuiltinDataReader(participant, BuiltinTopicDcpsParticipant)
        self._pubs = BuiltinDataReader(participant, BuiltinTopicDcpsPublication)
        self._subs = BuiltinDataReader(participant, BuiltinTopicDcpsSubscription)
        # per builtin reader: its alive instances, and a condition that triggers on anything
        # not yet read (a new, changed or disappeared entity)
        alive = SampleState.Any | ViewState.Any | InstanceState.Alive
        fresh = SampleState.NotRead | ViewState.Any | InstanceState.Any
        self._conds = {name: (ReadCondition(reader, alive), ReadCondition(reader, fresh))
                       for name, reader in (("participant", self._participants),
                                            ("pub", self._pubs), ("sub", self._subs))}
        self._cache: dict = {"participant": None, "pub": None, "sub": None}

    def close(self) -> None:
        """Delete every entity (the participant's deletion would do it too, later)."""
        with self._lock:
            for alive, fresh in self._conds.values():
                alive.__del__()
                fresh.__del__()
            for entity in (self._participants, self._pubs, self._subs, self._info_reader,
                           self._info_writer, self._info_topic):
                entity.__del__()
            self._conds = {}

    # -- this process's announcement
    def publish(self, nodes) -> None:
        """Write this participant's nodes and their reader and writer GIDs."""
        infos = [dds_msgs.NodeEntitiesInfo(
            node_namespace=node.get_namespace(), node_name=node.get_name(),
            reader_gid_seq=[dds_msgs.Gid(data=g) for g in node.reader_gids()],
            writer_gid_seq=[dds_msgs.Gid(data=g) for g in node.writer_gids()]) for node in nodes]
        with self._lock:
            self._info_writer.write(dds_msgs.ParticipantEntitiesInfo(
                gid=dds_msgs.Gid(data=self._gid), node_entities_info_seq=infos))

    # -- discovery
    def _read(self, name: str, reader) -> list:
        # Deserialising every endpoint's QoS costs milliseconds and nodes poll the graph
        # every second, so a reader's list is re-read only when discovery changed something.
        alive, fresh = self._conds[name]
        if self._cache[name] is None or fresh.triggered:
            reader.read(N=_READ_ALL, condition=fresh)   # marks every change as seen
            self._cache[name] = reader.read(N=_READ_ALL, condition=alive)
        return self._cache[name]

    def endpoints(self, kind: str = "both") -> list:
        """Alive DDS endpoints seen by discovery: ``[(dds topic, dds type, qos, key)]``.

        ``kind`` is ``"pub"``, ``"sub"`` or ``"both"``; ``key`` is the endpoint's DDS GUID as
        a ``uuid.UUID``.
        """
        if kind not in ("pub", "sub", "both"):
            raise ValueError(f"endpoints: kind={kind!r}, expected 'pub', 'sub' or 'both'")
        out = []
        with self._lock:
            for name, reader in (("pub", self._pubs), ("sub", self._subs)):
                if kind in (name, "both"):
                    out.extend((ep.topic_name, ep.type_name, ep.qos, ep.key)
                               for ep in self._read(name, reader))
        return out

    def endpoint_samples(self, kind: str) -> list:
        """The alive ``DCPSPublication`` (``"pub"``) or ``DCPSSubscription`` (``"sub"``)
        samples (cyclonedds ``DcpsEndpoint``: key, topic and type names, QoS, type id)."""
        with self._lock:
            return list(self._read(kind, self._pubs if kind == "pub" else self._subs))

    def participant_infos(self) -> list:
        """The latest ``ParticipantEntitiesInfo`` of every alive participant (this one too)."""
        with self._lock:
            for sample in self._info_reader.take(N=_READ_ALL):
                gid = getattr(getattr(sample, "gid", None), "data", None)
                if gid is not None:          # an InvalidSample (no data) has no gid
                    self._infos[bytes(gid)] = sample
            alive = {bytes(p.key.bytes) for p in self._read("participant", self._participants)}
            alive.add(bytes(self._gid))
            for gid in [g for g in self._infos if g not in alive]:
                del self._infos[gid]
            return list(self._infos.values())

    def endpoint_nodes(self, kind: str) -> dict:
        """``{16-byte endpoint GID: (node name, node namespace)}`` from ``ros_discovery_info``.

        ``kind`` ``"pub"``: writer GIDs; ``"sub"``: reader GIDs.
        """
        out = {}
        for info in self.participant_infos():
            for node in info.node_entities_info_seq:
                for gid in (node.writer_gid_seq if kind == "pub" else node.reader_gid_seq):
                    out[bytes(gid.data)] = (node.node_name, node.node_namespace)
        return out

    def node_names_and_namespaces(self) -> list:
        """``[(name, namespace)]`` of every node announced on ``ros_discovery_info``, sorted."""
        return sorted({(node.node_name, node.node_namespace)
                       for info in self.participant_infos()
                       for node in info.node_entities_info_seq})

    def endpoints_info(self, kind: str, dds_topic: str, no_mangle: bool) -> list:
        """:class:`TopicEndpointInfo` of the ``kind`` endpoints of ``dds_topic``, by GID."""
        owners = self.endpoint_nodes(kind)
        endpoint_type = (TopicEndpointTypeEnum.PUBLISHER if kind == "pub"
                         else TopicEndpointTypeEnum.SUBSCRIPTION)
        out = []
        for topic, type_name, dds_qos, key in self.endpoints(kind):
            if topic != dds_topic:
                continue
            gid = bytes(key.bytes)
            name, namespace = owners.get(gid, (NODE_NAME_UNKNOWN, NODE_NAMESPACE_UNKNOWN))
            out.append(TopicEndpointInfo(
                name, namespace, type_name if no_mangle else demangle_type(type_name) or type_name,
                type_hash_of(dds_qos), endpoint_type, list(gid), qos_profile_from_dds(dds_qos)))
        out.sort(key=lambda i: i.endpoint_gid)
        return out
