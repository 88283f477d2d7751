"""Plant simulator nodes: stream a plant at its sample rate over ROS topics.

``dfim_simulator`` (``dfim_fdi.plant.DfimSimulator``, 1 kHz) publishes

* ``/dfim/measurement`` — ``geometry_msgs/Vector3Stamped``: Ω [rad/s], i_rd [A], i_rq [A]
  as measured (noise and sensor faults included, SPEC B.11);
* ``/dfim/input`` — ``geometry_msgs/Vector3Stamped``: ``x`` = f_r [Hz] (the model input);
* ``/dfim/truth/output`` — fault- and noise-free outputs (same layout and units);
* ``/dfim/truth/fault`` — the true additive sensor faults in sensor units (rad/s, A, A).

``satellite_simulator`` (``satellite_fdi``) publishes ``/satellite/imu``
(``sensor_msgs/Imu``: ``angular_velocity`` [rad/s]), ``/satellite/torque_command``
(``geometry_msgs/WrenchStamped``: ``wrench.torque`` [N·m], the commanded wheel torque
``u``), ``/satellite/truth/angular_velocity`` (noise-free ω) and ``/satellite/truth/fault``
(true actuator faults f_a [N·m]).

Stamps are simulation time ``k·T_s`` (integer nanoseconds, exact) from ``t = 0``, so the
fault scenario's times and the stamps agree; the node paces publication to the wall clock
× ``realtime_factor`` (a satellite run of 120 s can go at 4× real time: the observer uses
stamps, never the wall clock).  Faults come from the ``faults`` parameter: a YAML/JSON
mapping channel → :mod:`fdi_monitor.faults` spec, in the *plant's* units (rpm for the DFIM
speed sensor, as SPEC B.10/B.11; N·m for the satellite actuators).
"""
from __future__ import annotations

import sys
import time
from typing import Any, Sequence

import numpy as np
import yaml

from fdi_monitor.nodes.fastcdr import encode_vector3_stamped
from fdi_monitor.nodes.io_mapping import RPM_PER_RAD_S

__all__ = ["PARAMETERS", "PRESETS", "DfimPlant", "SatellitePlant", "make_plant", "SimulatorNode",
           "main", "preset_parameters"]

# name → (default, description); presets override defaults.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "plant": ("dfim", "Plant: 'dfim' or 'satellite'."),
    "seed": (0, "Seed of the plant's random streams (excitation, load, sensor noise)."),
    "scenario": ("monitoring", "DFIM operating scenario (dfim_fdi.plant.SCENARIOS); unused by the satellite."),
    "faults": ("{}", "Fault scenario: YAML mapping channel → fdi_monitor.faults spec, in plant units."),
    "noise_std": ([-1.0], "Sensor noise σ per output in plant units; [-1.0] keeps the plant default."),
    "duration_s": (0.0, "Simulated time to publish, s (0: until stopped)."),
    "realtime_factor": (1.0, "Simulated seconds per wall-clock second (> 0)."),
    "start_delay_s": (1.0, "Wall time to wait before the first sample (discovery and matching)."),
    "wait_for_subscribers": (0, "Wait (up to wait_timeout_s) until this many subscriptions match the measurement and the input topic."),
    "wait_for_truth_subscribers": (0, "Wait (up to wait_timeout_s) until this many subscriptions match each truth topic (a recorder)."),
    "wait_timeout_s": (10.0, "Longest wait for wait_for_subscribers, s."),
    "linger_s": (0.5, "Wall time to keep the node alive after the last sample (reliable delivery)."),
    "measurement_topic": ("/dfim/measurement", "Measured outputs y (SI units)."),
    "input_topic": ("/dfim/input", "Plant input u (SI units)."),
    "truth_output_topic": ("/dfim/truth/output", "Fault- and noise-free outputs (SI)."),
    "truth_fault_topic": ("/dfim/truth/fault", "True faults per channel (SI)."),
    "frame_id": ("dfim", "header.frame_id of every message."),
    "qos_depth": (0, "Publisher history: 0 = reliable keep-all (a slow subscriber slows the simulator down instead of losing samples), N = reliable keep-last N."),
}

PRESETS: dict[str, dict[str, Any]] = {
    "dfim": {
        "faults": ("{speed: {type: step, amplitude: 10.0, start: 15.0, end: 25.0}, "
                   "i_rd: {type: step, amplitude: 3.0, start: 30.0, end: 40.0}, "
                   "i_rq: {type: step, amplitude: 1.0, start: 45.0, end: 55.0}}"),
    },
    "satellite": {
        "plant": "satellite",
        "measurement_topic": "/satellite/imu",
        "input_topic": "/satellite/torque_command",
        "truth_output_topic": "/satellite/truth/angular_velocity",
        "truth_fault_topic": "/satellite/truth/fault",
        "frame_id": "satellite",
        "faults": "seed001",
        "seed": 1,
        # the satellite monitor's thresholds were calibrated with this gyro noise (docs/seed001.md)
        "noise_std": [1e-4],
    },
}


def preset_parameters(preset: str) -> dict[str, Any]:
    if preset not in PRESETS:
        raise ValueError(f"simulator preset {preset!r}: expected one of {sorted(PRESETS)}")
    params = {k: v[0] for k, v in PARAMETERS.items()}
    params.update(PRESETS[preset])
    return params


def parse_faults(text: Any) -> Any:
    """The ``faults`` parameter: YAML text (or an already parsed mapping)."""
    if isinstance(text, dict):
        return text
    if not isinstance(text, str):
        raise ValueError(f"parameter `faults` = {text!r}: expected YAML text mapping channel → spec")
    if text.strip() in ("seed001", "paper"):
        return text.strip()
    try:
        data = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as exc:
        raise ValueError(f"parameter `faults`: not valid YAML ({exc})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"parameter `faults`: expected a mapping channel → spec, got {type(data).__name__}")
    return data


class DfimPlant:
    """Block adapter over :class:`dfim_fdi.plant.DfimSimulator` → topic-unit arrays."""

    channels = ("speed", "i_rd", "i_rq")

    def __init__(self, seed: int = 0, scenario: str = "monitoring", faults: Any = None,
                 noise_std: Sequence[float] | None = None):
        from dfim_fdi.plant import DfimSimulator

        if isinstance(faults, str):
            raise ValueError(f"parameter `faults` = {faults!r}: the DFIM takes a mapping channel → spec")
        self.sim = DfimSimulator(faults=faults or None, seed=int(seed), scenario=scenario,
                                 noise_std=noise_std)
        self.sample_time = float(self.sim.sample_time)
        # rpm → rad/s on the speed column (REP 103); currents stay in A
        self._to_si = np.array([1.0 / RPM_PER_RAD_S, 1.0, 1.0])

    def next_block(self, n: int) -> dict[str, np.ndarray]:
        run = self.sim.advance(n)
        return {"t": run.t, "y": run.y * self._to_si, "u": run.u.reshape(-1, 1),
                "y_true": run.y_true * self._to_si, "faults": run.faults * self._to_si}


class SatellitePlant:
    """Block adapter over :class:`satellite_fdi.plant.SatellitePlant` (SPEC C.1, C.8, C.9).

    ``faults = "seed001"`` is the eq. (31) preset (:func:`satellite_fdi.faults.eq31_scenario`);
    a mapping is a :mod:`fdi_monitor.faults` scenario over ``x, y, z`` (N·m).  ``noise_std``
    (one value, rad/s) sets the gyro noise.
    """

    channels = ("x", "y", "z")

    def __init__(self, seed: int = 1, faults: Any = "seed001", noise_std: Sequence[float] | None = None):
        from fdi_monitor.faults import scenario_from_spec
        from satellite_fdi.faults import eq31_scenario
        from satellite_fdi.params import SatelliteParameters
        from satellite_fdi.plant import SatellitePlant as _Plant

        kwargs: dict[str, Any] = {"seed": int(seed)}
        if noise_std is not None:
            if len(noise_std) != 1:
                raise ValueError(f"parameter `noise_std` = {list(noise_std)}: the satellite takes one "
                                 "gyro noise σ (rad/s)")
            kwargs["gyro_noise_std"] = float(noise_std[0])
        if isinstance(faults, str):
            if faults not in ("seed001", "paper"):
                raise ValueError(f"parameter `faults` = {faults!r}: 'seed001' or a mapping")
            scenario = eq31_scenario()
        else:
            scenario = scenario_from_spec(faults or {}, self.channels)
        self.sim = _Plant(SatelliteParameters(**kwargs), scenario)
        self.sample_time = float(self.sim.sample_time)

    def next_block(self, n: int) -> dict[str, np.ndarray]:
        r = self.sim.run(n * self.sample_time)
        return {"t": r.t, "y": r.y, "u": r.u, "y_true": r.omega, "faults": r.fault}


def make_plant(params: dict[str, Any]):
    """Build the plant adapter from the node parameters."""
    plant = params["plant"]
    noise = [float(v) for v in params["noise_std"]]
    noise_std = None if (len(noise) == 1 and noise[0] < 0) else noise
    faults = parse_faults(params["faults"])
    if plant == "dfim":
        return DfimPlant(params["seed"], params["scenario"], faults, noise_std)
    if plant == "satellite":
        return SatellitePlant(params["seed"], faults, noise_std)
    raise ValueError(f"parameter `plant` = {plant!r}: expected 'dfim' or 'satellite'")


def _stamp(m: Any, t_ns: int, frame: str) -> None:
    m.header.stamp.sec = t_ns // 1_000_000_000
    m.header.stamp.nanosec = t_ns % 1_000_000_000
    m.header.frame_id = frame


class SimulatorNode:
    """Publishes the plant stream; :meth:`run` paces it and returns when done."""

    BLOCK = 100  # samples computed per plant call (0.1 s at 1 kHz)

    def __init__(self, preset: str = "dfim", node_name: str | None = None):
        from fdi_monitor import runtime

        self.runtime = runtime
        self.msgs = msgs = runtime.messages()
        name = node_name or f"{preset}_simulator"
        self.node = node = runtime.create_node(name)
        defaults = preset_parameters(preset)
        p = {key: node.declare_parameter(key, defaults[key], description=desc).value
             for key, (_, desc) in PARAMETERS.items()}
        if not float(p["realtime_factor"]) > 0:
            raise ValueError(f"parameter `realtime_factor` = {p['realtime_factor']!r}: must be > 0")
        if float(p["duration_s"]) < 0:
            raise ValueError(f"parameter `duration_s` = {p['duration_s']!r}: must be ≥ 0")
        self.p = p
        self.plant = make_plant(p)
        self.ts_ns = int(round(self.plant.sample_time * 1e9))
        depth = runtime.qos.RELIABLE_KEEP_ALL if int(p["qos_depth"]) == 0 else int(p["qos_depth"])
        g = msgs.geometry_msgs
        if p["plant"] == "dfim":
            self.meas_cls, self.in_cls = g.Vector3Stamped, g.Vector3Stamped
        else:
            self.meas_cls, self.in_cls = msgs.sensor_msgs.Imu, g.WrenchStamped
        self.pub_meas = node.create_publisher(self.meas_cls, p["measurement_topic"], depth)
        self.pub_in = node.create_publisher(self.in_cls, p["input_topic"], depth)
        self.pub_true = node.create_publisher(g.Vector3Stamped, p["truth_output_topic"], depth)
        self.pub_fault = node.create_publisher(g.Vector3Stamped, p["truth_fault_topic"], depth)
        self.log = node.get_logger()
        self.published = 0

    # message builders -------------------------------------------------------------
    def _vec(self, t_ns: int, v) -> bytes:
        # CDR bytes directly (fastcdr, byte-identical to the generic serialiser, 15× faster)
        return encode_vector3_stamped(t_ns // 1_000_000_000, t_ns % 1_000_000_000, self.p["frame_id"],
                                      float(v[0]), float(v[1]), float(v[2]))

    def _measurement(self, t_ns: int, y) -> Any:
        if self.p["plant"] == "dfim":
            return self._vec(t_ns, y)
        m = self.meas_cls()
        _stamp(m, t_ns, self.p["frame_id"])
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(y[0]), float(y[1]),
                                                                            float(y[2]))
        # REP 145: orientation unknown → covariance[0] = −1; no accelerometer either
        m.orientation_covariance[0] = -1.0
        m.linear_acceleration_covariance[0] = -1.0
        return m

    def _input(self, t_ns: int, u) -> Any:
        if self.p["plant"] == "dfim":
            return self._vec(t_ns, [u[0], 0.0, 0.0])
        m = self.in_cls()
        _stamp(m, t_ns, self.p["frame_id"])
        m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = float(u[0]), float(u[1]), float(u[2])
        return m

    def publish_block(self, k0: int, block: dict[str, np.ndarray]) -> None:
        for i in range(block["t"].shape[0]):
            t_ns = (k0 + i) * self.ts_ns
            # input first: the observer pairs by stamp and emits when the second one arrives
            self.pub_in.publish(self._input(t_ns, block["u"][i]))
            self.pub_meas.publish(self._measurement(t_ns, block["y"][i]))
            self.pub_true.publish(self._vec(t_ns, block["y_true"][i]))
            self.pub_fault.publish(self._vec(t_ns, block["faults"][i]))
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
        # reliable keep-all: make sure every subscriber has every sample before exiting
        for pub in (self.pub_meas, self.pub_in, self.pub_true, self.pub_fault):
            wait = getattr(pub, "wait_for_acknowledgments", None)
            if wait is not None:
                wait(float(p["wait_timeout_s"]))
        time.sleep(float(p["linger_s"]))
        self.log.info(f"published {self.published} samples")
        return 0


def main(argv: Sequence[str] | None = None, preset: str = "dfim") -> int:
    """Console entry: ``dfim_simulator`` / ``satellite_simulator``."""
    from fdi_monitor import runtime

    runtime.init(args=list(sys.argv if argv is None else argv))
    try:
        node = SimulatorNode(preset)
        return node.run(should_stop=lambda: not runtime.ok())
    except KeyboardInterrupt:
        return 0
    except (runtime.RosArgsError, runtime.ParameterError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        runtime.shutdown()
