"""Publishers the observer cannot read are reported in /diagnostics, once each, with the reason.

The satellite observer node runs in this process on the backend under test
(``FDI_MONITOR_BACKEND``).  Real publishers appear on its input topics:

* both backends: a best-effort publisher of the right type on the measurement topic, which
  the observer's reliable subscription cannot match (incompatible QoS: reliability);
* DDS backend also: a foreign DDS participant (plain cyclonedds, as another vendor's
  application would be) writing a type of the same name and another structure on the
  measurement topic, and the right type in XCDR2 only on the input topic.

Each is reported once as an input problem (WARN, the reason in ``last_input_problem``) as
soon as the inputs give the statuses a time base; a compatible publisher pair feeds the
observer, and every sample it sends gets its estimate: the node keeps monitoring.
"""
import re
from dataclasses import dataclass

from fdi_monitor import runtime
from fdi_monitor.nodes.observer_node import ObserverNode
from fdi_monitor.pipeline import status as dg

TS_NS = 2_000_000   # satellite: 500 Hz
MEASUREMENT, INPUT = "/satellite/imu", "/satellite/torque_command"


def _imu(msgs, k):
    m = msgs.sensor_msgs.Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS_NS, 1_000_000_000)
    m.header.frame_id = "satellite"
    return m


def _torque(msgs, k):
    m = msgs.geometry_msgs.WrenchStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * TS_NS, 1_000_000_000)
    return m


def _foreign_writers(domain_id: int):
    """A plain cyclonedds participant with a same-name Imu of another structure on the
    measurement topic and an XCDR2-only WrenchStamped on the input topic."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.annotations import final
    from cyclonedds.idl.types import float64
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    @final
    @dataclass
    class ShortImu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
        x: float64 = 0.0

    wrench = runtime.messages().geometry_msgs.WrenchStamped
    foreign = DomainParticipant(domain_id)
    writers = [
        DataWriter(foreign, Topic(foreign, "rt" + MEASUREMENT, ShortImu),
                   Qos(Policy.Reliability.Reliable(0),
                       Policy.DataRepresentation(use_cdrv0_representation=True))),
        DataWriter(foreign, Topic(foreign, "rt" + INPUT, wrench),
                   Qos(Policy.Reliability.Reliable(0),
                       Policy.DataRepresentation(use_xcdrv2_representation=True))),
    ]
    return foreign, writers


def test_incompatible_publishers_reach_diagnostics_and_monitoring_goes_on():
    runtime.init(["test_incompatible_publishers"])
    foreign = writers = None
    try:
        obs = ObserverNode("satellite", node_name="incompatible_observer")
        tester = runtime.create_node("incompatible_tester")
        msgs = runtime.messages()
        q = runtime.qos.RELIABLE_KEEP_ALL
        statuses, estimates = [], []
        tester.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics",
                                   lambda m: statuses.extend(dg.from_msg(m)[1]), q)
        tester.create_subscription(msgs.geometry_msgs.Vector3Stamped, "/satellite/observer/fault_estimate",
                                   lambda m: estimates.append(m), q)
        pub_y = tester.create_publisher(msgs.sensor_msgs.Imu, MEASUREMENT, q)
        pub_u = tester.create_publisher(msgs.geometry_msgs.WrenchStamped, INPUT, q)
        # best effort towards the observer's reliable subscription: never matched
        best_effort = tester.create_publisher(msgs.sensor_msgs.Imu, MEASUREMENT, runtime.qos.SENSOR_DATA)
        expected = {"incompatible_qos": [MEASUREMENT, r"best.effort"]}
        if runtime.backend() == "dds":
            foreign, writers = _foreign_writers(tester.context.domain_id)
            expected["incompatible_type"] = [MEASUREMENT, "another structure"]
            expected["incompatible_qos:xcdr2"] = [INPUT, "XCDR2"]
        nodes = [obs.node, tester]

        def problems():
            """Every distinct ``last_input_problem`` shown with a WARN-or-worse status."""
            return {r.value("last_input_problem") for r in statuses
                    if r.level >= dg.WARN and r.value("last_input_problem")}

        def reported(key):
            kind, (topic, reason) = key.split(":")[0], expected[key]
            return [p for p in problems() if p.startswith(f"{kind}: {topic}: ")
                    and re.search(reason, p, re.IGNORECASE)]

        assert runtime.spin_until(lambda: pub_y.get_subscription_count() >= 1
                                  and pub_u.get_subscription_count() >= 1, nodes, 20.0)
        # the node keeps monitoring: every pair from the compatible publishers gets its estimate
        n = 400
        for k in range(n):
            pub_u.publish(_torque(msgs, k))
            pub_y.publish(_imu(msgs, k))
        assert runtime.spin_until(lambda: len(estimates) >= n and all(reported(k) for k in expected),
                                  nodes, 30.0), (len(estimates), problems(), expected)
        runtime.spin_until(lambda: False, nodes, 2.5)    # more graph checks: nothing repeated
        counts = obs.app.core.guard.counts
        assert counts["incompatible_qos"] == sum(k.startswith("incompatible_qos") for k in expected)
        assert counts.get("incompatible_type", 0) == ("incompatible_type" in expected)
        assert counts["accepted"] == n and len(estimates) == n
        stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in estimates]
        assert stamps == [k * TS_NS for k in range(n)]
        assert best_effort.get_subscription_count() == 0
    finally:
        for writer in writers or []:
            writer.__del__()
        if foreign is not None:
            foreign.__del__()
        runtime.shutdown()
