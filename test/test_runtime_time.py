"""ROS time types and logger of the DDS backend (rclpy.time semantics for the calls used)."""
import time

import pytest

from fdi_monitor import runtime
from fdi_monitor.runtime.time import Clock, Duration, Time


def test_time_arithmetic_and_messages():
    t = Time(seconds=3, nanoseconds=250)
    assert t.nanoseconds == 3_000_000_250
    assert t.seconds_nanoseconds() == (3, 250)
    msg = t.to_msg()
    assert (msg.sec, msg.nanosec) == (3, 250)
    assert Time.from_msg(msg) == t
    assert runtime.time_from_msg(msg) == t.nanoseconds
    d = Time(seconds=5) - t
    assert isinstance(d, Duration) and d.nanoseconds == 1_999_999_750
    assert t + d == Time(seconds=5)
    assert Time(seconds=1.5).nanoseconds == 1_500_000_000
    assert Duration(seconds=-1).to_msg().sec == -1
    assert Time(seconds=1) < Time(seconds=2)
    with pytest.raises(ValueError, match="negative"):
        Time(seconds=-1)


def test_clock_now_is_system_time():
    before = time.time_ns()
    now = Clock().now().nanoseconds
    assert before <= now <= time.time_ns()


def test_logger_format_and_level(capsys):
    from fdi_monitor.runtime.dds import Logger

    log = Logger("ns.node")
    log.debug("hidden")
    log.info("shown")
    log.warning("careful")
    for _ in range(3):
        log.info("only once", once=True)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3
    assert err[0].startswith("[INFO] [") and err[0].endswith("] [ns.node]: shown")
    assert err[1].startswith("[WARN]") and err[2].endswith("only once")
    log.set_level("debug")
    log.debug("now visible")
    assert "now visible" in capsys.readouterr().err


def test_node_clock_follows_clock_topic_with_use_sim_time(dds_backend):
    """``use_sim_time:=true``: the node clock is 0 until /clock arrives, then the last
    /clock sample (rosgraph_msgs/Clock), as in ROS 2; without it, system time."""
    runtime.init(["sim", "--ros-args", "-p", "sim_node:use_sim_time:=true"])
    sim = runtime.create_node("sim_node")
    wall = runtime.create_node("wall_node")
    assert sim.get_parameter("use_sim_time").value is True
    assert sim.get_clock().now().nanoseconds == 0
    before = time.time_ns()
    assert before <= wall.get_clock().now().nanoseconds <= time.time_ns()
    Clock_ = runtime.messages().rosgraph_msgs.Clock
    pub = wall.create_publisher(Clock_, "/clock", runtime.qos.DEFAULT)
    assert runtime.spin_until(lambda: pub.get_subscription_count() == 1, [sim, wall], 10.0)
    for sec, nanosec in ((41, 7), (42, 5)):
        msg = Clock_()
        msg.clock.sec, msg.clock.nanosec = sec, nanosec
        pub.publish(msg)
    assert runtime.spin_until(lambda: sim.get_clock().now().nanoseconds == 42_000_000_005,
                              [sim, wall], 10.0), sim.get_clock().now()
    assert wall.get_clock().now().nanoseconds > 1_000_000_000_000_000_000   # still wall time
