"""The plants of paper [DFIM] as plants of fdi_monitor: simulator adapters, presets, files.

* ``dfim``: the DFIM drive (simulator adapter, observer preset, shipped monitor and
  parameters files);
* ``im``: the squirrel-cage induction-motor bench of section 6 (:mod:`dfim_fdi.induction_motor`),
  a simulator only: its monitor is built from recorded bags by the own-plant workflow
  (docs/own_plant.md) and run by the generic ``observer`` node.

Registered through the ``fdi_monitor.plants`` entry point (setup.py), so that
``dfim_simulator``, ``dfim_observer``, ``simulator -p plant:=im``, ``fdi-monitor demo dfim``
and the report find them by name (:func:`fdi_monitor.plants.get_plant`).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from fdi_monitor.plants import MessageLayout, PlantSpec, register_plant

__all__ = ["observer_main", "simulator_main", "DfimAdapter", "PLANT", "fault_spec", "ImAdapter", "IM_PLANT",
           "im_simulator_main", "IM_TOPICS", "im_fault_spec"]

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


# --- the induction-motor bench of paper [DFIM] section 6 ------------------------------------

#: Topics of the ``im`` simulator (``geometry_msgs/msg/Vector3Stamped``, SI units).
IM_TOPICS = {"measurement": "/im/measurement", "input": "/im/input",
             "truth_output": "/im/truth/output", "truth_fault": "/im/truth/fault"}


class ImAdapter:
    """Block adapter over :class:`dfim_fdi.induction_motor.ImSimulator` → topic arrays.

    Publishes ``y`` = (Ω rad/s from the encoder, |i_s| A from the Hall sensors) on
    ``vector.x``/``vector.y`` of the measurement topic and ``u`` = (f Hz, the applied
    inverter frequency; V_s V, the applied voltage amplitude) on ``vector.x``/``vector.y``
    of the input topic: what the bench's drive and sensors give.

    Parameters
    ----------
    seed : int
        Realisation of frequency dither, load steps, series resistor, encoder angle and Hall
        noise.
    scenario : str or mapping
        ``"bench"`` or a YAML mapping of ``frequency``/``load``/``r_ext`` signal specs
        (:meth:`dfim_fdi.induction_motor.ImScenario.from_parameter`): the load profile and the
        stator-resistance variation.
    faults : mapping, optional
        Channel (``speed`` rad/s, ``i_s`` A) → :mod:`fdi_monitor.faults` spec.
    noise_std : sequence of float, optional
        ``[0, σ_i]``: the speed has no noise parameter (its error is the encoder's
        quantisation), σ_i is the Hall noise per phase (A); None keeps the default.

    Raises
    ------
    ValueError
        A scenario name other than ``bench``, ``faults`` not a mapping, or ``noise_std`` not
        of the form ``[0, σ_i]``.
    """

    def __init__(self, seed: int = 0, scenario: Any = "bench", faults: Any = None,
                 noise_std: Sequence[float] | None = None):
        from dataclasses import replace

        from dfim_fdi.induction_motor import CHANNELS as IM_CHANNELS, ImParameters, ImScenario, ImSimulator

        if isinstance(faults, str):
            raise ValueError(f"parameter `faults` = {faults!r}: the induction motor takes a mapping "
                             f"channel ({', '.join(IM_CHANNELS)}) → spec")
        params = ImParameters()
        if noise_std is not None:
            noise = [float(v) for v in noise_std]
            if len(noise) != 2 or noise[0] != 0.0 or noise[1] < 0:
                raise ValueError(f"parameter `noise_std` = {noise}: the induction motor takes [0, σ_i] "
                                 "(the speed's error is the encoder's quantisation; σ_i ≥ 0 A per phase)")
            params = replace(params, current_noise=noise[1])
        self.channels = IM_CHANNELS
        self.sim = ImSimulator(params, ImScenario.from_parameter(scenario), faults or None, int(seed))
        self.sample_time = float(params.sample_time)

    @classmethod
    def from_parameters(cls, params: dict) -> "ImAdapter":
        """From the simulator node's parameters (``seed``, ``scenario``, ``faults``, ``noise_std``)."""
        return cls(params["seed"], params["scenario"], params["faults"], params["noise_std"])

    def next_block(self, n: int) -> dict[str, np.ndarray]:
        """The next ``n`` samples: ``t`` (n,), ``y``, ``y_true``, ``faults`` (n, 2), ``u`` (n, 2)."""
        run = self.sim.advance(n)
        return {"t": run.t, "y": run.y, "u": np.column_stack([run.u[:, 0], run.voltage]),
                "y_true": run.y_true, "faults": run.faults}


def im_fault_spec(duration: float) -> str:
    """The section 6 faults scaled to a run of ``duration`` s (exactly the paper's windows at
    150 s): current-sensor step +0.55 A over [14, 21]·D/150 s, speed-sensor step +6.28 rad/s
    (60 rpm) over [109, 130]·D/150 s."""
    k = float(duration) / 150.0
    return ("{" + f"i_s: {{type: step, amplitude: 0.55, start: {14 * k:.6g}, end: {21 * k:.6g}}}, "
            f"speed: {{type: step, amplitude: 6.28, start: {109 * k:.6g}, end: {130 * k:.6g}}}" + "}")


IM_PLANT = register_plant(PlantSpec(
    name="im",
    make_simulator=ImAdapter.from_parameters,
    measurement=MessageLayout(_VEC, ("vector.x", "vector.y")),
    input=MessageLayout(_VEC, ("vector.x", "vector.y")),
    channels=("speed", "i_s"),
    fault_units=("rad/s", "A"),
    output_units=("rad/s", "A"),
    # topics and units only: no monitor ships for this plant (the workflow builds it from bags)
    observer_parameters={
        "plant": "im",
        "measurement_topic": IM_TOPICS["measurement"],
        "measurement_fields": ["vector.x", "vector.y"],
        "measurement_units": ["rad/s", "A"],
        "model_output_units": ["rad/s", "A"],
        "input_topic": IM_TOPICS["input"],
        "input_fields": ["vector.x"],
        "input_units": ["Hz"],
        "model_input_units": ["Hz"],
        "fault_units": ["rad/s", "A"],
        "model_fault_units": ["rad/s", "A"],
        "estimate_topic": "/im/observer/output_estimate",
        "residual_topic": "/im/observer/residual",
        "fault_topic": "/im/observer/fault_estimate",
        "evaluation_topic": "/im/observer/evaluation",
    },
    simulator_parameters={
        "plant": "im",
        "seed": 0,
        "scenario": "bench",
        "faults": "{}",
        "measurement_topic": IM_TOPICS["measurement"],
        "input_topic": IM_TOPICS["input"],
        "truth_output_topic": IM_TOPICS["truth_output"],
        "truth_fault_topic": IM_TOPICS["truth_fault"],
        "frame_id": "im",
    },
    # `fdi-monitor demo im --monitor MONITOR.yaml`: the monitor comes from the workflow
    demo={"duration": 150.0, "realtime_factor": 1.0, "fault_spec": im_fault_spec},
))


def im_simulator_main(argv=None) -> int:
    """Console entry ``im_simulator``: the section 6 bench streamed by the simulator node."""
    from fdi_monitor.nodes.entry import plant_simulator

    return plant_simulator("im", argv)
