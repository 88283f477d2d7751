"""What a subscription cannot read is reported, once per publisher, with the reason.

A second DomainParticipant in this process (plain cyclonedds, as a foreign DDS
application would be) writes on the subscriptions' topics with an XCDR2-only data
representation, with a type of the same name and another structure, and best effort
towards a reliable reader.  Each is reported through ``on_incompatible(kind, detail)``
and ``incompatible_events``; a compatible publisher on a fourth topic is not.
"""
import os
from dataclasses import dataclass

import pytest
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import float64
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

from fdi_monitor import runtime

pytestmark = pytest.mark.usefixtures("dds_backend")


@final
@dataclass
class ShortVector3Stamped(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3Stamped_"):
    x: float64 = 0.0


def test_incompatible_publishers_reported_once_with_reason():
    runtime.init(["test_runtime_events"])
    node = runtime.create_node("reader_of_many")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    base = f"events_{os.getpid()}"
    events, subs = [], {}
    for case in ("xcdr2", "short", "best_effort", "good"):
        sub = node.create_subscription(V, f"{base}/{case}", lambda _m: None,
                                       runtime.qos.RELIABLE_KEEP_ALL)
        sub.on_incompatible = lambda kind, detail, case=case: events.append((case, kind, detail))
        subs[case] = sub
    foreign = DomainParticipant(node.context.domain_id)
    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    writers = [
        DataWriter(foreign, Topic(foreign, f"rt/{base}/xcdr2", V), Qos(
            Policy.Reliability.Reliable(0), Policy.DataRepresentation(use_xcdrv2_representation=True))),
        DataWriter(foreign, Topic(foreign, f"rt/{base}/short", ShortVector3Stamped),
                   Qos(Policy.Reliability.Reliable(0), xcdr1)),
        DataWriter(foreign, Topic(foreign, f"rt/{base}/best_effort", V),
                   Qos(Policy.Reliability.BestEffort, xcdr1)),
        DataWriter(foreign, Topic(foreign, f"rt/{base}/good", V),
                   Qos(Policy.Reliability.Reliable(0), xcdr1)),
    ]
    try:
        assert runtime.spin_until(lambda: len(events) >= 3 and subs["good"].get_publisher_count() == 1,
                                  node, 20.0), events
        runtime.spin_until(lambda: False, node, 2.5)      # two more checks: nothing repeated
        by_case = {case: (kind, detail) for case, kind, detail in events}
        assert len(events) == 3 and set(by_case) == {"xcdr2", "short", "best_effort"}, events
        assert by_case["xcdr2"][0] == "incompatible_qos" and "XCDR2" in by_case["xcdr2"][1]
        assert by_case["short"][0] == "incompatible_type" and "structure" in by_case["short"][1]
        assert by_case["best_effort"][0] == "incompatible_qos" \
            and "best_effort" in by_case["best_effort"][1]
        for case, sub in subs.items():
            assert sub.incompatible_events == ([by_case[case]] if case in by_case else [])
            assert sub.lost_count == 0
        # the detail names the publisher by its GID
        gid = bytes(writers[0].get_guid().bytes).hex()
        assert gid in by_case["xcdr2"][1]
    finally:
        for writer in writers:
            writer.__del__()
        foreign.__del__()
