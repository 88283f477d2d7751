"""Messages the middleware drops before the node sees them: a running total per subscription
(:func:`fdi_monitor.runtime.lost_count`), reported once through ``on_incompatible``; the
observer shows the total in every status (docs/reliability.md, "Types, QoS and payloads")."""
import os

import pytest

from fdi_monitor import runtime
from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline.status import MIDDLEWARE_DROPPED_KEY


@pytest.mark.usefixtures("dds_backend")
def test_dropped_payloads_are_a_running_total_reported_once():
    """A real Cyclone DDS publisher writes payloads the subscription's message class cannot
    decode (a frame_id that is not UTF-8) between good ones: each is counted, the report
    (and with it the node's log line) comes once."""
    runtime.init(["test_middleware_drops"])
    node = runtime.create_node("drops_reader")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    topic = f"/drops_{os.getpid()}"
    got, reports = [], []
    sub = node.create_subscription(V, topic, got.append, runtime.qos.RELIABLE_KEEP_ALL,
                                   on_incompatible=lambda kind, detail: reports.append((kind, detail)))
    pub = node.create_publisher(V, topic, runtime.qos.RELIABLE_KEEP_ALL)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, node, 20.0)
    m = V()
    m.header.frame_id = "dfim"
    good = runtime.serialize_message(m)
    bad = good.replace(b"dfim\x00", b"\xff\xfeim\x00")
    for k in range(30):
        pub.publish(bad if k % 3 == 0 else good)
    assert runtime.spin_until(lambda: len(got) == 20 and runtime.lost_count(sub) == 10, node, 20.0), \
        (len(got), runtime.lost_count(sub))
    for _ in range(5):
        pub.publish(bad)
    assert runtime.spin_until(lambda: runtime.lost_count(sub) == 15, node, 20.0), runtime.lost_count(sub)
    runtime.spin_until(lambda: False, node, 0.3)
    assert [k for k, _ in reports] == ["lost"], reports


def test_every_status_of_a_live_core_carries_the_running_total():
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")))
    core = app.core
    assert all(dict(r.values).get(MIDDLEWARE_DROPPED_KEY) is None for r in core.compose(0))  # replay: none
    core.middleware_dropped = 0
    assert [dict(r.values)[MIDDLEWARE_DROPPED_KEY] for r in core.compose(0)] == ["0"] * len(app.channels)
    core.middleware_dropped = 7
    assert [dict(r.values)[MIDDLEWARE_DROPPED_KEY] for r in core.compose(0)] == ["7"] * len(app.channels)
