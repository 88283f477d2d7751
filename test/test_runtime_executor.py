"""The DDS backend's executor drains ready readers fairly and keeps timers on time.

Determinism: the publishers are in this process and ``wait_for_acknowledgments`` returns
only once the reliable readers hold every sample, so both readers are full when spinning
starts.
"""
import os

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime.dds.endpoints import TAKE_MAX

pytestmark = pytest.mark.usefixtures("dds_backend")


def _longest_run(order):
    longest = run = 0
    previous = None
    for item in order:
        run = run + 1 if item == previous else 1
        previous = item
        longest = max(longest, run)
    return longest


def test_two_backlogged_topics_arrive_interleaved():
    runtime.init(["test_runtime_executor"])
    node = runtime.create_node("fair")
    V = runtime.messages().geometry_msgs.Vector3Stamped
    order = []
    pubs = []
    n = 2000
    for name in ("a", "b"):
        topic = f"fair/{name}_{os.getpid()}"
        node.create_subscription(V, topic, lambda _m, name=name: order.append(name),
                                 runtime.qos.RELIABLE_KEEP_ALL)
        pubs.append(node.create_publisher(V, topic, runtime.qos.RELIABLE_KEEP_ALL))
    assert runtime.spin_until(lambda: all(p.get_subscription_count() == 1 for p in pubs),
                              node, 10.0)
    for pub in pubs:
        for _ in range(n):
            pub.publish(V())
    assert all(pub.wait_for_acknowledgments(20.0) for pub in pubs)
    ticks = []
    node.create_timer(0.001, lambda: ticks.append(len(order)))
    assert runtime.spin_until(lambda: len(order) == 2 * n, node, 30.0)
    # one pass takes at most TAKE_MAX from each ready reader, in turn
    assert _longest_run(order) <= TAKE_MAX, _longest_run(order)
    assert order.count("a") == order.count("b") == n
    # the timer ran while the backlog was being delivered, not only after it
    assert any(0 < t < 2 * n for t in ticks), ticks[:5]
