"""Simulated time the ROS way: the simulator publishes /clock (rosgraph_msgs/Clock) with the
stamps of its samples, so nodes run with use_sim_time follow the plant's time base."""
import subprocess
import sys
import time

from fdi_monitor import runtime


def test_simulator_publishes_its_sample_time_on_clock():
    runtime.init([])
    proc = None
    try:
        node = runtime.create_node("clock_listener")
        msgs = runtime.messages()
        got = []
        node.create_subscription(msgs.get("rosgraph_msgs/msg/Clock"), "/clock",
                                 lambda m: got.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
                                 runtime.qos.QoSProfile(reliability="best_effort", depth=1))
        proc = subprocess.Popen(
            [sys.executable, "-m", "fdi_monitor.nodes.entry", "dfim_simulator", "--ros-args",
             "-p", "duration_s:=3.0", "-p", "realtime_factor:=1.0", "-p", "start_delay_s:=1.5",
             "-p", "clock_period_s:=0.01", "-p", "linger_s:=0.2"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            runtime.spin_once(node, timeout_sec=0.05)
        out = proc.communicate(timeout=30)[0]
        assert proc.returncode == 0, out
        assert out.splitlines()[0].startswith("dfim_simulator: backend: "), out   # its first line
        assert len(got) > 50, f"{len(got)} /clock messages"
        assert all(b > a for a, b in zip(got, got[1:]))
        # the plant's sample grid (1 kHz), every 10 ms of simulated time
        assert all(t % 10_000_000 == 0 for t in got) and got[-1] <= 3_000_000_000
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        runtime.shutdown()
