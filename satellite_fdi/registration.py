"""The satellite attitude-rate plant as a plant of fdi_monitor: simulator adapter, observer
preset, files.

Registered through the ``fdi_monitor.plants`` entry point (setup.py), so that
``satellite_simulator``, ``satellite_observer``, ``fdi-monitor demo satellite`` and the
report find it by name (:func:`fdi_monitor.plants.get_plant`).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from fdi_monitor.plants import MessageLayout, PlantSpec, register_plant

__all__ = ["observer_main", "simulator_main", "SatelliteAdapter", "PLANT", "fault_spec"]

CHANNELS = ("x", "y", "z")


class SatelliteAdapter:
    """Block adapter over :class:`satellite_fdi.plant.SatellitePlant` → topic-unit arrays.

    Parameters
    ----------
    seed : int
        Seed of the plant's random streams.
    faults : str or mapping
        ``"seed001"`` (or ``"paper"``): the eq. (31) actuator faults of paper [SAT]
        (:func:`satellite_fdi.faults.eq31_scenario`); a mapping: a :mod:`fdi_monitor.faults`
        scenario over ``x, y, z`` (N·m).
    noise_std : sequence of one float, optional
        Gyro noise σ (rad/s).

    Raises
    ------
    ValueError
        ``faults`` or ``noise_std`` is not of that form.
    """

    channels = CHANNELS

    def __init__(self, seed: int = 1, faults: Any = "seed001", noise_std: Sequence[float] | None = None):
        from fdi_monitor.faults import scenario_from_spec
        from satellite_fdi.faults import eq31_scenario
        from satellite_fdi.params import SatelliteParameters
        from satellite_fdi.plant import SatellitePlant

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
        self.sim = SatellitePlant(SatelliteParameters(**kwargs), scenario)
        self.sample_time = float(self.sim.sample_time)

    @classmethod
    def from_parameters(cls, params: dict) -> "SatelliteAdapter":
        """From the simulator node's parameters (``seed``, ``faults``, ``noise_std``)."""
        return cls(params["seed"], params["faults"], params["noise_std"])

    def next_block(self, n: int) -> dict[str, np.ndarray]:
        """The next ``n`` samples: ``t`` (n,), ``y``, ``y_true`` (rad/s), ``u``, ``faults`` (N·m)."""
        r = self.sim.run(n * self.sample_time)
        return {"t": r.t, "y": r.y, "u": r.u, "y_true": r.omega, "faults": r.fault}


def fault_spec(duration: float) -> str:
    """The demo's faults: the eq. (31) actuator faults over 120 s; a shorter run uses bias,
    ramp and sinusoid faults of the same size at the same fractions of the run."""
    D = float(duration)
    if abs(D - 120.0) < 1e-9:
        return "seed001"
    return ("{" + f"x: {{type: step, amplitude: 0.6, start: {0.5 * D:.6g}}}, "
            f"y: {{type: ramp, slope: {0.6 / (0.4 * D):.6g}, start: {0.25 * D:.6g}, end: {0.6667 * D:.6g}}}, "
            f"z: {{type: sinusoid, amplitude: 0.2, angular_frequency: 0.523, start: {0.3333 * D:.6g}}}" + "}")


_TORQUE = ("N·m", "N·m", "N·m")
PLANT = register_plant(PlantSpec(
    name="satellite",
    make_simulator=SatelliteAdapter.from_parameters,
    # REP 145: orientation unknown → covariance[0] = −1; no accelerometer either
    measurement=MessageLayout("sensor_msgs/msg/Imu",
                              ("angular_velocity.x", "angular_velocity.y", "angular_velocity.z"),
                              {"orientation_covariance[0]": -1.0, "linear_acceleration_covariance[0]": -1.0}),
    input=MessageLayout("geometry_msgs/msg/WrenchStamped",
                        ("wrench.torque.x", "wrench.torque.y", "wrench.torque.z")),
    channels=CHANNELS,
    fault_units=_TORQUE,
    output_units=("rad/s", "rad/s", "rad/s"),
    observer_parameters={
        "monitor_file": "satellite_monitor.yaml",
        "plant": "satellite",
        "measurement_topic": "/satellite/imu",
        "measurement_type": "sensor_msgs/msg/Imu",
        "measurement_fields": ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z"],
        "measurement_units": ["rad/s", "rad/s", "rad/s"],
        "model_output_units": ["rad/s", "rad/s", "rad/s"],
        "input_topic": "/satellite/torque_command",
        "input_type": "geometry_msgs/msg/WrenchStamped",
        "input_fields": ["wrench.torque.x", "wrench.torque.y", "wrench.torque.z"],
        "input_units": list(_TORQUE),
        "model_input_units": list(_TORQUE),
        "fault_units": list(_TORQUE),
        "model_fault_units": list(_TORQUE),
        "estimate_topic": "/satellite/observer/output_estimate",
        "residual_topic": "/satellite/observer/residual",
        "fault_topic": "/satellite/observer/fault_estimate",
        "evaluation_topic": "/satellite/observer/evaluation",
    },
    simulator_parameters={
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
    config_files={"monitor": "satellite_monitor.yaml", "nodes": "satellite_nodes.yaml"},
    demo={"duration": 120.0, "realtime_factor": 2.0, "fault_spec": fault_spec},
))


def observer_main(argv=None) -> int:
    """Console entry ``satellite_observer``: the observer with this plant's preset."""
    from fdi_monitor.nodes.entry import plant_observer

    return plant_observer("satellite", argv)


def simulator_main(argv=None) -> int:
    """Console entry ``satellite_simulator``."""
    from fdi_monitor.nodes.entry import plant_simulator

    return plant_simulator("satellite", argv)
