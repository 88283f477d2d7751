"""The observer node as its own process over DDS (loopback) when its inputs go wrong in
time: one silent stream, a stray far-future stamp, a publisher restart, a flood of
rejected samples.  The node lives, says what happened, keeps /diagnostics going on its own
timer (stamped on the inputs' time base), and keeps producing estimates afterwards."""
import subprocess
import sys
import time

import pytest

from fdi_monitor import runtime
from fdi_monitor.pipeline import status as dg
from fdi_monitor.replay import decode

TS_NS = 2_000_000   # satellite: 500 Hz
STALE_S = 0.5
PERIOD_S = 0.2


@pytest.fixture(scope="module")
def observer_process():
    proc = subprocess.Popen(
        [sys.executable, "-m", "fdi_monitor.nodes.entry", "satellite_observer", "--ros-args",
         "-p", f"stale_timeout_s:={STALE_S}", "-p", f"stale_check_period_s:={PERIOD_S}", "-p", "warn_hold_s:=0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield proc
    proc.send_signal(2)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def test_time_and_silence_over_dds(observer_process):
    runtime.init([])
    try:
        msgs = runtime.messages()
        node = runtime.create_node("reliability_tester")
        q = runtime.qos.RELIABLE_KEEP_ALL
        pub_y = node.create_publisher(msgs.sensor_msgs.Imu, "/satellite/imu", q)
        pub_u = node.create_publisher(msgs.geometry_msgs.WrenchStamped, "/satellite/torque_command", q)
        diags, faults = [], []
        node.create_subscription(msgs.diagnostic_msgs.DiagnosticArray, "/diagnostics",
                                 lambda m: diags.append((time.monotonic(), *dg.from_msg(m))), q)
        node.create_subscription(msgs.geometry_msgs.Vector3Stamped, "/satellite/observer/fault_estimate",
                                 lambda d: faults.append(decode("geometry_msgs/msg/Vector3Stamped", d)), q, raw=True)
        assert runtime.spin_until(lambda: diags and pub_y.get_subscription_count() > 0
                                  and pub_u.get_subscription_count() > 0, [node], timeout_sec=60)

        def stamp(m, t_ns):
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
            return m

        def send(t_ns, y=True, u=True):
            if u:
                pub_u.publish(stamp(msgs.geometry_msgs.WrenchStamped(), t_ns))
            if y:
                m = stamp(msgs.sensor_msgs.Imu(), t_ns)
                m.angular_velocity.x = 0.01
                pub_y.publish(m)

        def stream(t0_ns, seconds, **kw):
            """Send at 500 Hz of wall time (the satellite's rate) for `seconds`; returns the next
            stamp.  Paced by the clock: spin_once returns early when messages wait, so a loop
            paced by it would send as fast as the middleware takes them."""
            t_ns, start = t0_ns, time.monotonic()
            n = 0
            while time.monotonic() < start + seconds:
                while n < int((time.monotonic() - start) / (TS_NS * 1e-9)):
                    send(t_ns, **kw)
                    t_ns += TS_NS
                    n += 1
                runtime.spin_once(node, timeout_sec=0.01)
            return t_ns

        def since(t_wall):
            return [(w, st, rs) for w, st, rs in diags if w >= t_wall]

        # 1. only the measurement stream: STALE for the input topic while measurements flow
        t_wall = time.monotonic()
        t = stream(0, 1.5, u=False)
        stale = [(w, st, rs) for w, st, rs in since(t_wall)
                 if all(r.level == dg.STALE and "/satellite/torque_command" in r.message for r in rs)]
        assert stale, [rs[0].message for _, _, rs in since(t_wall)][-5:]
        assert stale[0][0] - t_wall <= STALE_S + 0.6
        # stamped on the inputs' time base (last stamp + elapsed), not the node's uptime
        assert all(0 <= st <= t + 2_000_000_000 for _, st, _ in stale)
        # 2. both streams, one stray pair stamped 2038-01-19 in the middle
        t = stream(t, 0.5)
        send(2_147_483_647 * 1_000_000_000)
        n_before = len(faults)
        t_wall = time.monotonic()
        t0 = t
        t = stream(t, 1.0)
        runtime.spin_until(lambda: faults[-1].header.stamp.sec * 1_000_000_000 + faults[-1].header.stamp.nanosec
                           == t - TS_NS, [node], timeout_sec=10.0)
        got = {f.header.stamp.sec * 1_000_000_000 + f.header.stamp.nanosec for f in faults[n_before:]}
        lost = sorted(set(range(t0, t, TS_NS)) - got)
        assert len(lost) <= 2, (lost[:5], lost[-5:], len(lost), [rs[0].message for _, _, rs in since(t_wall)][:8])
        # the stray pair is reported: as a time jump, or as unpaired when one of its two
        # messages reached the pairing after the other stream's next one (order of delivery)
        assert any("input problem: time_jump" in r.message or "input problem: unpaired" in r.message
                   for _, _, rs in since(t_wall) for r in rs)
        # 3. the publisher restarts: stamps back to 0; the observer resynchronises
        t_wall = time.monotonic()
        n_before = len(faults)
        t = stream(0, 1.0)

        def last_stamp():
            return faults[-1].header.stamp.sec * 1_000_000_000 + faults[-1].header.stamp.nanosec if faults else None
        runtime.spin_until(lambda: last_stamp() == t - TS_NS, [node], timeout_sec=10.0)
        assert any("input problem: resynchronised" in r.message for _, _, rs in since(t_wall) for r in rs)
        late = [f.header.stamp.sec * 1_000_000_000 + f.header.stamp.nanosec for f in faults[n_before:]]
        assert late and late[-1] == t - TS_NS and len(late) >= t // TS_NS - 8   # a few lost to the restart
        # 4. a flood of rejected samples (the same stamp over and over): /diagnostics never
        # silent longer than the timer period (plus scheduling slack)
        t_wall = time.monotonic()
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            for _ in range(10):
                send(10 * TS_NS)
            runtime.spin_once(node, timeout_sec=0.02)
        walls = [w for w, _, _ in since(t_wall)]
        assert walls and max(b - a for a, b in zip([t_wall] + walls, walls)) <= PERIOD_S + 0.5
        # 5. silence: STALE on every channel within the timeout
        t_wall = time.monotonic()
        runtime.spin_until(lambda: any(all(r.level == dg.STALE and "no input for" in r.message for r in rs)
                                       for _, _, rs in since(t_wall)), [node], timeout_sec=STALE_S + 2.0)
        first = [w for w, _, rs in since(t_wall) if all(r.level == dg.STALE for r in rs)]
        assert first and first[0] - t_wall <= STALE_S + 0.6
    finally:
        runtime.shutdown()
    assert observer_process.poll() is None, "observer died:\n" + observer_process.stdout.read()
