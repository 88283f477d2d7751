"""The simulator node: stream a registered plant at its sample rate over ROS topics.

The plant comes from the registry (:func:`fdi_monitor.plants.get_plant`, parameter
``plant``; ``plant_module`` imports a module that registers it): its adapter computes
blocks of samples in topic units, and its message layouts say how ``y`` and ``u`` are
written (the observer preset of the same plant reads them back).  Four topics:

* ``measurement_topic`` — the measured outputs (noise and sensor faults included);
* ``input_topic`` — the model input;
* ``truth_output_topic`` — fault- and noise-free outputs (``Vector3Stamped``);
* ``truth_fault_topic`` — the true faults per channel (``Vector3Stamped``).

Stamps are simulation time ``k·T_s`` (integer nanoseconds, exact) from ``t = 0``, so the
fault scenario's times and the stamps agree; the node paces publication to the wall clock
× ``realtime_factor`` (the observer uses stamps, never the wall clock).  Faults come from
the ``faults`` parameter: a YAML/JSON mapping channel → :mod:`fdi_monitor.faults` spec, in
the *plant's* units, or a name the plant's adapter knows.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Sequence

import numpy as np

from fdi_monitor.pipeline.mapping import set_path
from fdi_monitor.pipeline.simulation import PARAMETERS, make_plant, parse_faults, preset_parameters

__all__ = ["PARAMETERS", "make_plant", "SimulatorNode", "main", "preset_parameters", "parse_faults"]

class SimulatorNode:
    """Publishes the plant stream; :meth:`run` paces it and returns when done."""

    BLOCK = 100  # samples computed per plant call (0.1 s at 1 kHz)
    HEARTBEAT_S = 5.0  # wall seconds between two progress lines in the log

    def __init__(self, preset: str | None = None, node_name: str | None = None):
        from fdi_monitor import runtime

        self.runtime = runtime
        self.msgs = msgs = runtime.messages()
        name = node_name or (f"{preset}_simulator" if preset else "simulator")
        self.node = node = runtime.create_node(name)
        # the plant (and the module registering it) first: the other defaults are its preset
        first = preset_parameters(preset)
        p = {key: node.declare_parameter(key, first[key], description=PARAMETERS[key][1]).value
             for key in ("plant", "plant_module")}
        if not p["plant"]:
            raise ValueError("parameter `plant` is empty: name a registered plant")
        defaults = preset_parameters(p["plant"], p["plant_module"] or None)
        p.update({key: node.declare_parameter(key, defaults[key], description=desc).value
                  for key, (_, desc) in PARAMETERS.items() if key not in p})
        # the executor checks overrides at the first spin; this node never spins, so check
        # here: a mistyped parameter name must not be ignored
        if hasattr(node, "check_parameter_overrides"):
            node.check_parameter_overrides()
        if not float(p["realtime_factor"]) > 0:
            raise ValueError(f"parameter `realtime_factor` = {p['realtime_factor']!r}: must be > 0")
        if float(p["duration_s"]) < 0:
            raise ValueError(f"parameter `duration_s` = {p['duration_s']!r}: must be ≥ 0")
        self.p = p
        self.spec, self.plant = make_plant(p)
        self.ts_ns = int(round(self.plant.sample_time * 1e9))
        depth = runtime.qos.RELIABLE_KEEP_ALL if int(p["qos_depth"]) == 0 else int(p["qos_depth"])
        vec = msgs.geometry_msgs.Vector3Stamped
        self.layouts = {"y": self.spec.measurement, "u": self.spec.input}
        self.classes = {k: runtime.message_class(lay.type) for k, lay in self.layouts.items()}
        self.pub_meas = node.create_publisher(self.classes["y"], p["measurement_topic"], depth)
        self.pub_in = node.create_publisher(self.classes["u"], p["input_topic"], depth)
        self.pub_true = node.create_publisher(vec, p["truth_output_topic"], depth)
        self.pub_fault = node.create_publisher(vec, p["truth_fault_topic"], depth)
        self._vec_cls = vec
        # simulated time the ROS way: /clock, for nodes with use_sim_time (ROS 2's clock QoS:
        # best effort, keep-last 1, which reliable and best-effort subscribers both match)
        period = float(p["clock_period_s"])
        if period < 0:
            raise ValueError(f"parameter `clock_period_s` = {period!r}: must be ≥ 0")
        self._clock_every = max(1, int(round(period * 1e9 / self.ts_ns))) if period > 0 else 0
        self._clock_cls = runtime.message_class("rosgraph_msgs/msg/Clock") if period > 0 else None
        self.pub_clock = (node.create_publisher(self._clock_cls, "/clock",
                                                runtime.qos.QoSProfile(reliability="best_effort", depth=1))
                          if period > 0 else None)
        self.log = node.get_logger()
        self.published = 0

    # message builders -------------------------------------------------------------
    def _message(self, cls, fields, constants, t_ns: int, values) -> Any:
        m = cls()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        m.header.frame_id = self.p["frame_id"]
        for path, v in constants.items():
            set_path(m, path, float(v))
        for path, v in zip(fields, values):
            set_path(m, path, float(v))
        return m

    def _layout_message(self, key: str, t_ns: int, values) -> Any:
        lay = self.layouts[key]
        return self._message(self.classes[key], lay.fields, lay.constants, t_ns, values)

    def _vec(self, t_ns: int, values) -> Any:
        return self._message(self._vec_cls, ("vector.x", "vector.y", "vector.z"), {}, t_ns, values)

    def publish_block(self, k0: int, block: dict[str, np.ndarray]) -> None:
        for i in range(block["t"].shape[0]):
            t_ns = (k0 + i) * self.ts_ns
            # input first: the observer pairs by stamp and emits when the second one arrives
            self.pub_in.publish(self._layout_message("u", t_ns, block["u"][i]))
            self.pub_meas.publish(self._layout_message("y", t_ns, block["y"][i]))
            self.pub_true.publish(self._vec(t_ns, block["y_true"][i]))
            self.pub_fault.publish(self._vec(t_ns, block["faults"][i]))
            if self._clock_every and (k0 + i) % self._clock_every == 0:
                clock = self._clock_cls()
                clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 1_000_000_000)
                self.pub_clock.publish(clock)
        self.published += block["t"].shape[0]

    def _wait_for_subscribers(self, should_stop) -> None:
        want = {self.pub_meas: int(self.p["wait_for_subscribers"]),
                self.pub_in: int(self.p["wait_for_subscribers"]),
                self.pub_true: int(self.p["wait_for_truth_subscribers"]),
                self.pub_fault: int(self.p["wait_for_truth_subscribers"])}
        if not any(n > 0 for n in want.values()):
            return
        if not all(hasattr(pub, "get_subscription_count") for pub in want):
            self.log.warn("wait_for_subscribers: backend cannot count subscriptions; not waiting")
            return
        deadline = time.monotonic() + float(self.p["wait_timeout_s"])

        def missing():
            return [getattr(pub, "topic_name", "?") for pub, n in want.items() if pub.get_subscription_count() < n]
        while missing() and time.monotonic() < deadline and not should_stop():
            time.sleep(0.02)
        if missing():
            self.log.warn(f"topics {missing()} still lack subscribers after "
                          f"{self.p['wait_timeout_s']} s; starting anyway")

    def run(self, should_stop=lambda: False) -> int:
        """Publish until ``duration_s`` of simulated time (or ``should_stop()``)."""
        p = self.p
        self._wait_for_subscribers(should_stop)
        # matching is per topic; the delay lets the remaining endpoints (the observer's
        # outputs towards a recorder) match too before the first sample
        end = time.monotonic() + float(p["start_delay_s"])
        while time.monotonic() < end and not should_stop():
            time.sleep(0.02)
        rtf = float(p["realtime_factor"])
        total = int(round(float(p["duration_s"]) / self.plant.sample_time)) if p["duration_s"] else None
        self.log.info(f"{p['plant']} simulator: {1.0 / self.plant.sample_time:g} Hz, "
                      f"{'until stopped' if total is None else f'{total} samples'}, ×{rtf:g} real time")
        k = 0
        t0 = time.monotonic()
        next_beat = t0 + self.HEARTBEAT_S
        ts = self.plant.sample_time
        while (total is None or k < total) and not should_stop():
            n = self.BLOCK if total is None else min(self.BLOCK, total - k)
            block = self.plant.next_block(n)
            # publish each sample when its (scaled) time has come; late samples go out at once
            for i in range(n):
                due = t0 + (k + i) * ts / rtf
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.publish_block(k + i, {key: v[i:i + 1] for key, v in block.items()})
            k += n
            if time.monotonic() >= next_beat:   # a heartbeat that `fdi-monitor demo` relays
                wall = time.monotonic() - t0
                self.log.info(f"progress: {k} samples, t = {k * ts:.1f} s simulated, "
                              f"{k / max(wall, 1e-9):.0f} samples/s")
                next_beat += self.HEARTBEAT_S
        # reliable keep-all: make sure every subscriber has every sample before exiting
        from fdi_monitor import runtime

        for pub in (self.pub_meas, self.pub_in, self.pub_true, self.pub_fault):
            runtime.wait_for_acknowledgments(pub, float(p["wait_timeout_s"]))
        time.sleep(float(p["linger_s"]))
        self.log.info(f"published {self.published} samples")
        return 0


def main(argv: Sequence[str] | None = None, preset: str | None = None) -> int:
    """Console entry: ``<plant>_simulator`` (``preset``), or ``simulator`` (parameter ``plant``)."""
    from fdi_monitor import runtime

    runtime.init(args=list(sys.argv if argv is None else argv))
    runtime.announce_backend(preset + "_simulator" if preset else "simulator")
    try:
        node = SimulatorNode(preset)
        return node.run(should_stop=lambda: not runtime.ok())
    except KeyboardInterrupt:
        return 0
    except (runtime.RosArgsError, runtime.ParameterError, ValueError, KeyError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        runtime.shutdown()
