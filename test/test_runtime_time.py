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
