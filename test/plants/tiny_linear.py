"""A tiny first-order plant, defined only here, to show that a plant needs no change to
fdi_monitor: ``x(k+1) = a x(k) + b u(k)``, ``y = x + f + noise``, one sensor-fault channel.

Importing this module registers the plant ``tiny_linear`` (:func:`fdi_monitor.plants.register_plant`);
:func:`write_monitor` writes its monitor file (PI observer on the model, low-pass evaluation).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from fdi_monitor.faults import scenario_from_spec
from fdi_monitor.plants import MessageLayout, PlantSpec, register_plant

A, B, TS = 0.98, 0.02, 1e-3
NOISE = 0.002
CHANNELS = ("level",)
VEC = "geometry_msgs/msg/Vector3Stamped"


class TinyAdapter:
    """Simulator adapter: a square-wave input, the first-order response, noise and faults."""

    channels = CHANNELS
    sample_time = TS

    def __init__(self, seed: int, faults):
        if isinstance(faults, str):
            raise ValueError(f"parameter `faults` = {faults!r}: a mapping channel → spec")
        self.rng = np.random.default_rng(int(seed))
        self.scenario = scenario_from_spec(faults or {}, CHANNELS)
        self.k = 0
        self.x = B * 1.0 / (1.0 - A)   # at rest for the first input level

    @classmethod
    def from_parameters(cls, params: dict) -> "TinyAdapter":
        return cls(params["seed"], params["faults"])

    def next_block(self, n: int) -> dict:
        k = np.arange(self.k, self.k + n)
        t = k * TS
        u = np.where((k // 500) % 2 == 0, 1.0, 2.0)
        x = np.empty(n)
        for i in range(n):
            x[i] = self.x
            self.x = A * self.x + B * u[i]
        f = np.asarray(self.scenario.evaluate(t)).reshape(n, -1)[:, :1]
        self.k += n
        y = x[:, None] + f + NOISE * self.rng.standard_normal((n, 1))
        return {"t": t, "y": y, "u": u[:, None], "y_true": x[:, None], "faults": f}


PLANT = register_plant(PlantSpec(
    name="tiny_linear",
    make_simulator=TinyAdapter.from_parameters,
    measurement=MessageLayout(VEC, ("vector.x",)),
    input=MessageLayout(VEC, ("vector.x",)),
    channels=CHANNELS,
    fault_units=("1",),
    output_units=("1",),
    observer_parameters={
        "plant": "tiny_linear",
        "measurement_topic": "/tiny/measurement", "measurement_fields": ["vector.x"],
        "measurement_units": ["1"], "model_output_units": ["1"],
        "input_topic": "/tiny/input", "input_fields": ["vector.x"], "input_units": ["1"], "model_input_units": ["1"],
        "fault_units": ["1"], "model_fault_units": ["1"],
        "estimate_topic": "/tiny/observer/output_estimate", "residual_topic": "/tiny/observer/residual",
        "fault_topic": "/tiny/observer/fault_estimate", "evaluation_topic": "/tiny/observer/evaluation",
    },
    simulator_parameters={
        "plant": "tiny_linear", "plant_module": "tiny_linear", "seed": 3,
        "measurement_topic": "/tiny/measurement", "input_topic": "/tiny/input",
        "truth_output_topic": "/tiny/truth/output", "truth_fault_topic": "/tiny/truth/fault", "frame_id": "tiny",
    },
))


def write_monitor(directory: Path, threshold: float = 0.05) -> Path:
    """The plant's monitor file: a PI observer on the exact model (one local model), the
    fault signal low-passed and compared with ``threshold``."""
    from fdi_monitor.multimodel import DecoupledMultiModel, GaussianValidity, LocalModel
    from fdi_monitor.observers.pi_multiobserver import PIGains

    model = DecoupledMultiModel([LocalModel(np.array([[A]]), np.array([[B]]), np.eye(1), np.zeros(1),
                                            np.zeros((1, 0)))],
                                M=np.eye(1), sample_time=TS,
                                validity=GaussianValidity(centres=np.array([[0.5]]), radius=1.0, z_min=np.array([0.0]),
                                                          z_max=np.array([3.0]), signals=("u0",)),
                                output_names=CHANNELS, output_units=("1",),
                                input_names=("u",))
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model.save(directory / "tiny_model.yaml")
    PIGains.diagonal([[0.3]], [0.05]).save(directory / "tiny_gains.yaml")
    monitor = {"format": "fdi_monitor/monitor", "format_version": 1, "channels": list(CHANNELS),
               "observer": {"kind": "pi_multiobserver", "model": "tiny_model.yaml", "gains": "tiny_gains.yaml",
                            "validity": "membership"},
               "evaluation": {"source": "fault_signal", "signal": "lowpass", "tau": 0.05,
                              "thresholds": [threshold], "persistence": {"k": 3, "n": 5}},
               "isolation": {"signature": "diagonal", "mode": "strong"}}
    path = directory / "tiny_monitor.yaml"
    path.write_text(yaml.safe_dump(monitor))
    return path
