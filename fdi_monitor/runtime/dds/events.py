"""What a subscription cannot read: unmatched publishers and data DDS dropped, with reasons.

A DDS reader silently ignores a writer it cannot match; ROS 2 exposes that through QoS
events (rclpy's ``incompatible_qos`` and ``incompatible_type``).  Here the same facts are
collected per subscription and reported once each with the reason
(:class:`~fdi_monitor.runtime.dds.endpoints.ReadProblems`):

* ``incompatible_qos``: a publisher of the topic whose announced QoS the reader cannot
  accept (best effort towards a reliable reader, volatile towards transient local, a
  longer deadline) or whose data representation is XCDR2 only (ROS 2 readers use XCDR1);
  Cyclone's requested-incompatible-QoS status triggers the check at once;
* ``wrong_type``: a publisher of the topic with another type name;
* ``incompatible_type``: a publisher of the topic with the same type name but another ROS
  type hash, or (neither announced differently) another XTypes type: a type of the same
  name and another structure, which DDS does not match;
* ``lost``: samples Cyclone's sample-lost status counts, samples a best-effort reader
  rejected (a reliable reader's rejection is flow control: the writer sends them again),
  and payloads that do not deserialise (counted by the subscription).

The publishers of the reader's topic in discovery are compared with the reader's matched
publications about once a second by the executor (:func:`check_readability`).
"""
from __future__ import annotations

import weakref

__all__ = ["reader_listener", "check_readability", "unmatched_reason"]

#: A publisher not matched after this many checks (about one second each) although nothing
#: in its announcement explains it: reported as a type mismatch (XTypes assignability).
_UNEXPLAINED_CHECKS = 3


def reader_listener(sub):
    """A cyclonedds ``Listener`` that records ``sub``'s lost, rejected and incompatible-QoS
    statuses (it runs on a DDS thread: it only counts and wakes the executor)."""
    from cyclonedds.core import Listener

    ref = weakref.ref(sub)

    def on_lost(_reader, status):
        s = ref()
        if s is not None:
            s.problems.lost += int(status.total_count_change)
            s.problems.add("lost", "samples lost inside DDS (sample-lost status)")
            s._context.wake_all()

    def on_rejected(_reader, status):
        # a reliable reader's rejection (its bounded history is full) is flow control: the
        # writer keeps the sample and sends it again; only a best-effort reader loses it
        s = ref()
        if s is not None and s.qos_profile.reliability == "best_effort":
            s.problems.lost += int(status.total_count_change)
            s.problems.add("lost", "samples rejected by the reader (its history is full)")
            s._context.wake_all()

    def on_incompatible(_reader, _status):
        s = ref()
        if s is not None:
            s.problems.recheck = True
            s._context.wake_all()

    return Listener(on_sample_lost=on_lost, on_sample_rejected=on_rejected,
                    on_requested_incompatible_qos=on_incompatible)


def _policy(q, cls):
    try:
        return q[cls]
    except (KeyError, TypeError, IndexError):
        return None


def unmatched_reason(sub, type_name: str, offered_qos, type_hash: str, type_ids=(None, None)
                     ) -> tuple | None:
    """``(kind, detail)`` explaining why a publisher's announcement cannot match ``sub``,
    or None if nothing in it does (it may be matching right now).

    ``type_ids`` are the XTypes type identifiers of the publisher and of ``sub``'s reader
    as discovery gives them (None where unknown)."""
    from cyclonedds.core import Policy

    from fdi_monitor.runtime.dds.graph import demangle_type, qos_profile_from_dds

    ours = sub.msg_type
    if type_name != ours.__idl_typename__.replace(".", "::"):
        shown = demangle_type(type_name) or type_name
        return "wrong_type", f"type {shown}, expected {ours.__ros_type__}"
    if type_hash and type_hash != ours.__type_hash__:
        return "incompatible_type", (f"type hash {type_hash} differs from {ours.__type_hash__} "
                                     f"({ours.__ros_type__} of another structure)")
    if None not in type_ids and type_ids[0] != type_ids[1]:
        return "incompatible_type", (f"type {ours.__ros_type__} of another structure (its "
                                     "XTypes type identifier differs)")
    rep = _policy(offered_qos, Policy.DataRepresentation)
    if rep is not None and not rep.use_cdrv0_representation:
        return "incompatible_qos", "data representation XCDR2 only (a ROS 2 reader reads XCDR1)"
    offered = qos_profile_from_dds(offered_qos)
    requested = sub.qos_profile
    if offered.reliability == "best_effort" and requested.reliability == "reliable":
        return "incompatible_qos", "reliability best_effort, the subscription requests reliable"
    if offered.durability == "volatile" and requested.durability == "transient_local":
        return "incompatible_qos", "durability volatile, the subscription requests transient_local"
    if requested.deadline is not None and (offered.deadline is None
                                           or offered.deadline > requested.deadline):
        return "incompatible_qos", (f"deadline {offered.deadline} s, the subscription requests "
                                    f"{requested.deadline} s")
    return None


def check_readability(sub, graph) -> None:
    """Compare the publishers of ``sub``'s topic in discovery with its matched ones and
    record every unmatched publisher once, with its reason."""
    from fdi_monitor.runtime.dds.graph import type_hash_of

    problems = sub.problems
    reader = sub._reader
    pubs = [(t, ty, q, key) for t, ty, q, key in graph.endpoints("pub") if t == sub._dds_topic]
    if not pubs:
        return
    matched = set()
    for handle in reader.get_matched_publications():
        data = reader.get_matched_publication_data(handle)
        if data is not None:
            matched.add(bytes(data.key.bytes))
    problems.recheck = False
    own_gid = bytes(sub.gid)
    own_type_id = next((getattr(ep, "type_id", None) for ep in graph.endpoint_samples("sub")
                        if bytes(ep.key.bytes) == own_gid), None)
    type_ids = {bytes(ep.key.bytes): getattr(ep, "type_id", None) for ep in graph.endpoint_samples("pub")
                if ep.topic_name == sub._dds_topic}
    for _topic, type_name, q, key in pubs:
        gid = bytes(key.bytes)
        if gid in matched or gid in problems.reported_gids:
            continue
        reason = unmatched_reason(sub, type_name, q, type_hash_of(q),
                                  (type_ids.get(gid), own_type_id))
        if reason is None:
            seen = problems.unexplained[gid] = problems.unexplained.get(gid, 0) + 1
            if seen < _UNEXPLAINED_CHECKS:
                continue
            reason = ("incompatible_type", f"type {sub.msg_type.__ros_type__} of another "
                      "structure (DDS type information not assignable)")
        problems.reported_gids.add(gid)
        problems.unexplained.pop(gid, None)
        kind, detail = reason
        problems.add(kind, f"publisher {gid.hex()}: {detail}")
