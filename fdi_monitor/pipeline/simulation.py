"""The simulator's parameters: the table, the plant presets over it, and the plant adapter
they select (backend-free: the simulator node, the report and the launcher read them)."""
from __future__ import annotations

from typing import Any

from fdi_monitor.yamlsafe import ConfigFileError, safe_load_yaml_text

__all__ = ["PARAMETERS", "preset_parameters", "parse_faults", "make_plant"]

# name → (default, description); presets override defaults.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "plant": ("", "Registered plant to simulate (fdi_monitor.plants)."),
    "plant_module": ("", "Python module to import before looking the plant up (a plant not declared as an entry point)."),
    "seed": (0, "Seed of the plant's random streams (excitation, load, sensor noise)."),
    "scenario": ("monitoring", "Operating scenario passed to the plant's adapter (plant-specific; ignored by plants without scenarios)."),
    "faults": ("{}", "Fault scenario: YAML mapping channel → fdi_monitor.faults spec, in plant units."),
    "noise_std": ([-1.0], "Sensor noise σ per output in plant units; [-1.0] keeps the plant default."),
    "duration_s": (0.0, "Simulated time to publish, s (0: until stopped)."),
    "realtime_factor": (1.0, "Simulated seconds per wall-clock second (> 0)."),
    "start_delay_s": (1.0, "Wall time to wait before the first sample (discovery and matching)."),
    "wait_for_subscribers": (0, "Wait (up to wait_timeout_s) until this many subscriptions match the measurement and the input topic."),
    "wait_for_truth_subscribers": (0, "Wait (up to wait_timeout_s) until this many subscriptions match each truth topic (a recorder)."),
    "wait_timeout_s": (10.0, "Longest wait for wait_for_subscribers, s."),
    "linger_s": (0.5, "Wall time to keep the node alive after the last sample (reliable delivery)."),
    "measurement_topic": ("/measurement", "Measured outputs y (SI units)."),
    "input_topic": ("/input", "Plant input u (SI units)."),
    "truth_output_topic": ("/truth/output", "Fault- and noise-free outputs (SI)."),
    "truth_fault_topic": ("/truth/fault", "True faults per channel (SI)."),
    "frame_id": ("", "header.frame_id of every message."),
    "qos_depth": (0, "Publisher history: 0 = reliable keep-all (a slow subscriber slows the simulator down instead of losing samples), N = reliable keep-last N."),
    "clock_period_s": (0.01, "Publish the simulated time on /clock (rosgraph_msgs/Clock, best effort, keep-last 1) every this much simulated time, s, for nodes run with use_sim_time (0: no /clock)."),
}


def preset_parameters(plant: str | None = None, module: str | None = None) -> dict[str, Any]:
    """Generic defaults overridden by the registered plant's simulator preset."""
    params = {k: v[0] for k, v in PARAMETERS.items()}
    if plant:
        from fdi_monitor.plants import get_plant

        params.update(get_plant(plant, module).simulator_parameters)
    return params


def parse_faults(text: Any) -> Any:
    """The ``faults`` parameter: YAML text of a mapping channel → spec (or an already parsed
    mapping), or a bare name of a scenario the plant's adapter knows (returned as a str).

    Raises
    ------
    ValueError
        Not valid YAML, or neither a mapping nor a name.
    """
    if isinstance(text, dict):
        return text
    if not isinstance(text, str):
        raise ValueError(f"parameter `faults` = {text!r}: expected YAML text mapping channel → spec")
    if text.strip().isidentifier():
        return text.strip()
    try:
        data = safe_load_yaml_text(text, "parameter `faults`") if text.strip() else {}
    except ConfigFileError as exc:
        raise ValueError(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"parameter `faults`: expected a mapping channel → spec, got {type(data).__name__}")
    return data


def make_plant(params: dict[str, Any]):
    """The registered plant's adapter from the node parameters (``faults`` parsed,
    ``noise_std`` ``[-1.0]`` → None)."""
    from fdi_monitor.plants import get_plant

    spec = get_plant(params["plant"], params.get("plant_module") or None)
    noise = [float(v) for v in params["noise_std"]]
    p = dict(params, faults=parse_faults(params["faults"]),
             noise_std=None if (len(noise) == 1 and noise[0] < 0) else noise)
    return spec, spec.make_simulator(p)


