"""The smoke pipeline: a talker of stamped vectors and a listener that checks them.

Both are written once against :mod:`fdi_monitor.runtime` (rclpy or Cyclone DDS).  Message
``i`` (0-based) carries deterministic values (:func:`expected_values`), so the listener can
check that every message arrived, in order, with the values sent.

Executables (setup.py): ``smoke_talker``, ``smoke_listener``; also
``python -m fdi_monitor.nodes.smoke talker|listener [--ros-args ...]``.

Talker parameters
-----------------
topic : str, default ``"smoke/vector"``
count : int, default 20 — messages to send (0: forever)
rate : float, default 50.0 — messages per second
qos : str, default ``"reliable_keep_all"`` — QoS profile name (runtime.qos.PROFILES)
wait_for_subscribers : int, default 1 — start only when this many readers matched
start_timeout : float, default 20.0 — seconds to wait for them (then exit 1)
exit_when_done : bool, default true — end the process after the last message (set false
    when the talker shares a process with other nodes)

Listener parameters
-------------------
topic, qos : as the talker
expected : int, default 20 — stop after this many messages (0: run until Ctrl-C)
timeout : float, default 30.0 — give up after this many seconds without completing
"""
from __future__ import annotations

import sys
import time

from fdi_monitor import runtime
from fdi_monitor.nodes.help import help_or_none


def expected_values(i: int) -> tuple:
    """Values of message ``i``: (x, y, z, frame_id).

    The frame id grows in length (``"smoke"`` + ``i % 7`` letters) so that the CDR padding
    after the string changes from message to message.
    """
    return float(i), 0.5 * i - 3.25, -1.0e-3 * i * i, "smoke" + "abcdefg"[: i % 7]


#: name → (default, description) of the talker's and the listener's parameters.
TALKER_PARAMETERS = {
    "topic": ("smoke/vector", "topic to publish on"),
    "count": (20, "messages to send (0: forever)"),
    "rate": (50.0, "messages per second"),
    "qos": ("reliable_keep_all", "QoS profile name (runtime.qos.PROFILES)"),
    "wait_for_subscribers": (1, "start when this many readers matched"),
    "start_timeout": (20.0, "seconds to wait for readers (then exit 1)"),
    "exit_when_done": (True, "end the process after the last message (false when the talker "
                             "shares a process with other nodes)"),
}
LISTENER_PARAMETERS = {
    "topic": ("smoke/vector", "topic to read"),
    "qos": ("reliable_keep_all", "QoS profile name (runtime.qos.PROFILES)"),
    "expected": (20, "stop after this many messages (0: run until Ctrl-C)"),
    "timeout": (30.0, "seconds before giving up"),
}


class Talker:
    """Publishes ``count`` Vector3Stamped messages at ``rate`` once readers have matched."""

    def __init__(self, name: str = "smoke_talker"):
        self.node = node = runtime.create_node(name)
        p = {key: node.declare_parameter(key, default, description=desc).value
             for key, (default, desc) in TALKER_PARAMETERS.items()}
        self.topic, self.count, rate, qos_name = p["topic"], p["count"], p["rate"], p["qos"]
        self.wait_for, self.start_timeout = p["wait_for_subscribers"], p["start_timeout"]
        self.exit_when_done = p["exit_when_done"]
        if self.count < 0:
            raise runtime.ParameterError(f"parameter 'count' = {self.count}: must be >= 0")
        if not rate > 0:
            raise runtime.ParameterError(f"parameter 'rate' = {rate}: must be > 0")
        msgs = runtime.messages()
        self.Vector3Stamped = msgs.geometry_msgs.Vector3Stamped
        self.pub = node.create_publisher(self.Vector3Stamped, self.topic, runtime.qos.profile(qos_name))
        self.sent = 0
        self.started = None
        self.created = time.monotonic()
        self.exit_code = 0
        self.timer = node.create_timer(1.0 / rate, self._tick)

    def _tick(self):
        if self.started is None:
            if self.pub.get_subscription_count() < self.wait_for:
                if time.monotonic() - self.created > self.start_timeout:
                    self.node.get_logger().error(
                        f"no {self.wait_for} subscriber(s) on {self.topic} after "
                        f"{self.start_timeout} s")
                    self.exit_code = 1
                    runtime.request_shutdown()
                return
            self.started = time.monotonic()
            self.node.get_logger().info(f"{self.pub.get_subscription_count()} reader(s) matched, "
                                        f"publishing {self.count or 'unlimited'} messages")
        x, y, z, frame = expected_values(self.sent)
        msg = self.Vector3Stamped()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = frame
        msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
        self.pub.publish(msg)
        self.sent += 1
        if self.count and self.sent >= self.count:
            self.timer.cancel()
            # Reliable delivery before exiting: wait until readers acknowledged everything.
            if runtime.backend() == "rclpy":
                from rclpy.duration import Duration

                self.pub.wait_for_all_acked(Duration(seconds=5))
            else:
                self.pub.wait_for_acknowledgments(5.0)
            self.node.get_logger().info(f"sent {self.sent} messages")
            if self.exit_when_done:
                runtime.request_shutdown()


class Listener:
    """Receives Vector3Stamped messages and checks order and values."""

    def __init__(self, name: str = "smoke_listener"):
        self.node = node = runtime.create_node(name)
        p = {key: node.declare_parameter(key, default, description=desc).value
             for key, (default, desc) in LISTENER_PARAMETERS.items()}
        topic, qos_name, self.expected, self.timeout = p["topic"], p["qos"], p["expected"], p["timeout"]
        msgs = runtime.messages()
        node.create_subscription(msgs.geometry_msgs.Vector3Stamped, topic, self._on_msg,
                                 runtime.qos.profile(qos_name))
        self.received = 0
        self.errors: list = []
        self.latencies_ns: list = []
        self.t0 = time.monotonic()
        node.create_timer(0.2, self._check_timeout)

    def _on_msg(self, msg):
        now_ns = time.time_ns()
        i = self.received
        x, y, z, frame = expected_values(i)
        got = (msg.vector.x, msg.vector.y, msg.vector.z, msg.header.frame_id)
        ok = got == (x, y, z, frame)
        if not ok:
            self.errors.append(f"message {i}: got {got}, expected {(x, y, z, frame)}")
        self.latencies_ns.append(now_ns - runtime.time_from_msg(msg.header.stamp))
        print(f"recv {i} x={got[0]!r} y={got[1]!r} z={got[2]!r} frame_id={got[3]!r} "
              f"{'ok' if ok else 'MISMATCH'}", flush=True)
        self.received += 1
        if self.expected and self.received >= self.expected:
            runtime.request_shutdown()

    def _check_timeout(self):
        if self.timeout and time.monotonic() - self.t0 > self.timeout:
            self.errors.append(f"timeout after {self.timeout} s")
            runtime.request_shutdown()

    def summary(self) -> tuple:
        """(exit code, one-line summary)."""
        complete = not self.expected or self.received == self.expected
        ok = complete and not self.errors
        lat = sorted(self.latencies_ns)
        p50 = f"{lat[len(lat) // 2] / 1e6:.3f} ms" if lat else "n/a"
        line = (f"SMOKE {'OK' if ok else 'FAIL'}: received {self.received}/{self.expected or '-'} "
                f"in order={'yes' if not self.errors else 'no'}, median latency {p50}")
        if self.errors:
            line += "; " + "; ".join(self.errors[:3])
        return (0 if ok else 1), line


def _run(factory, argv) -> int:
    try:
        runtime.init(argv)
        obj = factory()
        runtime.spin(obj.node)
    except (runtime.RosArgsError, runtime.ParameterError, runtime.RosNameError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        runtime.shutdown()
        return 2
    # shut down first: after a signal the runtime delivers what the reader still holds,
    # and the listener's summary must count those samples too
    runtime.shutdown()
    if isinstance(obj, Listener):
        code, line = obj.summary()
        print(line, flush=True)
    else:
        code = obj.exit_code
    return code


def talker_main(argv=None) -> int:
    """``smoke_talker`` console script."""
    if (code := help_or_none(argv, "smoke_talker", "smoke_talker")) is not None:
        return code
    return _run(Talker, sys.argv if argv is None else argv)


def listener_main(argv=None) -> int:
    """``smoke_listener`` console script."""
    if (code := help_or_none(argv, "smoke_listener", "smoke_listener")) is not None:
        return code
    return _run(Listener, sys.argv if argv is None else argv)


if __name__ == "__main__":
    role = sys.argv[1] if len(sys.argv) > 1 else ""
    rest = [sys.argv[0]] + sys.argv[2:]
    if role == "talker":
        sys.exit(talker_main(rest))
    if role == "listener":
        sys.exit(listener_main(rest))
    print("usage: python -m fdi_monitor.nodes.smoke talker|listener [--ros-args ...]",
          file=sys.stderr)
    sys.exit(2)
