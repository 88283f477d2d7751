"""The DFIM drive as a plant of fdi_monitor: simulator adapter, observer preset, files.

Registered through the ``fdi_monitor.plants`` entry point (setup.py), so that
``dfim_simulator``, ``dfim_observer``, ``fdi-monitor demo dfim`` and the report find it
by name (:func:`fdi_monitor.plants.get_plant`).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from fdi_monitor.plants import MessageLayout, PlantSpec, register_plant

__all__ = ["observer_main", "simulator_main", "DfimAdapter", "PLANT", "fault_spec"]

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
_VEC = "geometry_msgs/msg/Vector3Stamped"
CHANNELS = ("speed", "i_rd", "i_rq")


class DfimAdapter:
    """Block adapter over :class:`dfim_fdi.plant.DfimSimulator` → topic-unit arrays.

    Parameters
    ----------
    seed : int
        Seed of the plant's random streams.
    scenario : str
        Operating scenario (:data:`dfim_fdi.plant.SCENARIOS`).
    faults : mapping, optional
        Channel → :mod:`fdi_monitor.faults` spec, in plant units (rpm for the speed sensor).
    noise_std : sequence of float, optional
        Sensor noise σ per output in plant units (None: the plant default).

    Raises
    ------
    ValueError
        ``faults`` is not a mapping.
    """

    channels = CHANNELS

    def __init__(self, seed: int = 0, scenario: str = "monitoring", faults: Any = None,
                 noise_std: Sequence[float] | None = None):
        from dfim_fdi.plant import DfimSimulator

        if isinstance(faults, str):
            raise ValueError(f"parameter `faults` = {faults!r}: the DFIM takes a mapping channel → spec")
        self.sim = DfimSimulator(faults=faults or None, seed=int(seed), scenario=scenario, noise_std=noise_std)
        self.sample_time = float(self.sim.sample_time)
        # rpm → rad/s on the speed column (REP 103); currents stay in A
        self._to_si = np.array([1.0 / RPM_PER_RAD_S, 1.0, 1.0])

    @classmethod
    def from_parameters(cls, params: dict) -> "DfimAdapter":
        """From the simulator node's parameters (``seed``, ``scenario``, ``faults``, ``noise_std``)."""
        return cls(params["seed"], params["scenario"], params["faults"], params["noise_std"])

    def next_block(self, n: int) -> dict[str, np.ndarray]:
        """The next ``n`` samples: ``t`` (n,), ``y``, ``y_true``, ``faults`` (n, 3) SI, ``u`` (n, 1) Hz."""
        run = self.sim.advance(n)
        return {"t": run.t, "y": run.y * self._to_si, "u": run.u.reshape(-1, 1),
                "y_true": run.y_true * self._to_si, "faults": run.faults * self._to_si}


def fault_spec(duration: float) -> str:
    """The demo's faults: a speed-sensor bias of 10 rpm, then i_rd 3 A, then i_rq 1 A, each
    over a sixth of the run, one after the other (so isolation is unambiguous)."""
    D = float(duration)
    w = [(D * a, D * b) for a, b in ((0.25, 0.4167), (0.5, 0.6667), (0.75, 0.9167))]
    return ("{" + f"speed: {{type: step, amplitude: 10.0, start: {w[0][0]:.6g}, end: {w[0][1]:.6g}}}, "
            f"i_rd: {{type: step, amplitude: 3.0, start: {w[1][0]:.6g}, end: {w[1][1]:.6g}}}, "
            f"i_rq: {{type: step, amplitude: 1.0, start: {w[2][0]:.6g}, end: {w[2][1]:.6g}}}" + "}")


PLANT = register_plant(PlantSpec(
    name="dfim",
    make_simulator=DfimAdapter.from_parameters,
    measurement=MessageLayout(_VEC, ("vector.x", "vector.y", "vector.z")),
    input=MessageLayout(_VEC, ("vector.x",)),
    channels=CHANNELS,
    fault_units=("rad/s", "A", "A"),
    output_units=("rad/s", "A", "A"),
    observer_parameters={
        "monitor_file": "dfim_monitor.yaml",
        "plant": "dfim",
        "measurement_topic": "/dfim/measurement",
        "measurement_units": ["rad/s", "A", "A"],
        "model_output_units": ["rpm", "A", "A"],
        "input_topic": "/dfim/input",
        "input_units": ["Hz"],
        "model_input_units": ["Hz"],
        "fault_units": ["rad/s", "A", "A"],
        "model_fault_units": ["rpm", "A", "A"],
        "estimate_topic": "/dfim/observer/output_estimate",
        "residual_topic": "/dfim/observer/residual",
        "fault_topic": "/dfim/observer/fault_estimate",
        "evaluation_topic": "/dfim/observer/evaluation",
    },
    simulator_parameters={
        "plant": "dfim",
        "seed": 0,
        "faults": ("{speed: {type: step, amplitude: 10.0, start: 15.0, end: 25.0}, "
                   "i_rd: {type: step, amplitude: 3.0, start: 30.0, end: 40.0}, "
                   "i_rq: {type: step, amplitude: 1.0, start: 45.0, end: 55.0}}"),
        "measurement_topic": "/dfim/measurement",
        "input_topic": "/dfim/input",
        "truth_output_topic": "/dfim/truth/output",
        "truth_fault_topic": "/dfim/truth/fault",
        "frame_id": "dfim",
    },
    config_files={"monitor": "dfim_monitor.yaml", "nodes": "dfim_nodes.yaml"},
    demo={"duration": 60.0, "realtime_factor": 1.0, "fault_spec": fault_spec},
))


def observer_main(argv=None) -> int:
    """Console entry ``dfim_observer``: the observer with this plant's preset."""
    from fdi_monitor.nodes.entry import plant_observer

    return plant_observer("dfim", argv)


def simulator_main(argv=None) -> int:
    """Console entry ``dfim_simulator``."""
    from fdi_monitor.nodes.entry import plant_simulator

    return plant_simulator("dfim", argv)
