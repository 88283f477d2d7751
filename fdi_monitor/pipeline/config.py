"""The observer's parameters: the table, their checks, and the plant presets over them.

``PARAMETERS`` maps every parameter name to ``(default, description)``; the defaults are
plant-neutral (a generic ``observer`` runs any monitor from parameters alone), and a
registered plant (:mod:`fdi_monitor.plants`) overrides some of them as its preset.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["PARAMETERS", "VECTOR3_STAMPED", "ObserverConfig", "preset_parameters", "resolve_config_file"]

VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
_VEC_FIELDS = ["vector.x", "vector.y", "vector.z"]

# name → (default, description).  Presets override defaults only.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "monitor_file": ("", "Monitor file (docs/nodes.md); a bare name is looked up in the package's config/ directory, a relative path against the working directory."),
    "plant": ("monitor", "Plant name, used as DiagnosticStatus.hardware_id and the outputs' frame_id."),
    "measurement_topic": ("/measurement", "Topic carrying the measured outputs y."),
    "measurement_type": (VECTOR3_STAMPED, "Message type of measurement_topic."),
    "measurement_fields": (list(_VEC_FIELDS), "Field path of each output y_j in the measurement message."),
    "measurement_units": (["1", "1", "1"], "Unit of each measurement field on the topic (SI)."),
    "model_output_units": (["1", "1", "1"], "Unit of each output in the model (conversion topic → model)."),
    "input_topic": ("/input", "Topic carrying the inputs u (equal to measurement_topic: one message carries both)."),
    "input_type": (VECTOR3_STAMPED, "Message type of input_topic."),
    "input_fields": (["vector.x"], "Field path of each input u_i in the input message."),
    "input_units": (["1"], "Unit of each input field on the topic."),
    "model_input_units": (["1"], "Unit of each input in the model."),
    "fault_units": (["1", "1", "1"], "Topic-side unit of each fault channel's residual, evaluation and fault estimate."),
    "model_fault_units": (["1", "1", "1"], "Model-side unit of each fault channel's fault signal."),
    "estimate_topic": ("/observer/output_estimate", "Output estimate ŷ (Vector3Stamped, topic units)."),
    "residual_topic": ("/observer/residual", "Residual y − ŷ (Vector3Stamped, topic units)."),
    "fault_topic": ("/observer/fault_estimate", "Fault estimate (MonitorStep.fault_estimate, Vector3Stamped, topic units)."),
    "evaluation_topic": ("/observer/evaluation", "Evaluated residual compared with the thresholds (Vector3Stamped, topic units)."),
    "diagnostics_topic": ("/diagnostics", "diagnostic_msgs/DiagnosticArray output."),
    "stale_timeout_s": (1.0, "Silence of an input stream (node clock) after which every channel is STALE."),
    "stale_check_period_s": (0.2, "Period of the diagnostics timer (node clock): silence check, and a status publication whenever none was published for this long."),
    "idle_exit_s": (0.0, "Exit after this much input silence following the last message (0: never); for batch-like runs (demo)."),
    "max_gap_samples": (50, "A gap of more missing samples re-initialises observer and evaluation from the next valid sample."),
    "gap_fill": ("interpolate", "Shorter gaps: 'interpolate' steps the monitor through the missing samples, interpolated linearly between the samples around the gap; 'none' steps once across the gap."),
    "time_jump_s": (10.0, "A stamp step forward larger than this is a time jump (a step back always is one); the observer follows a new time base after resync_samples consistent samples."),
    "resync_samples": (3, "Consistent samples on a new time base after which the observer resynchronises (re-initialised)."),
    "state_limit": (1e6, "The monitor re-initialises when a state or statistic is not finite or exceeds this factor times the scale of the measurements (max |y| of the first sample, at least 1)."),
    "settle_s": (0.3, "After a gap or a (re-)initialisation, sensor-fault ERROR is held off (reported as WARN) for this long in stamp time: the monitor's own transient is not a fault."),
    "settle_max_s": (0.5, "After a (re-)initialisation (a warm start mid-run), the hold goes on past settle_s on each channel until its statistic is back at or below its release level (hysteresis x threshold), at most this long after the warm start (stamp time, >= settle_s)."),
    "warn_hold_s": (1.0, "How long (stamp time) a channel stays at least WARN after an input problem."),
    "diagnostics_period_s": (0.1, "Diagnostics publication period in stamp time (also published at once on any change)."),
    "max_batch": (256, "When input queues up (a backlog), up to this many samples go through the monitor's batch path at once (same numbers as step by step); 1 = always one by one."),
    "sync_window_s": (10.0, "Longest wait (stamp time) of a message for its partner on the other input topic (longer than any backlog the executor may deliver one topic at a time)."),
    "sync_queue": (100000, "Most messages of one stream kept waiting for their partner (memory bound under overload; drops are counted as overload)."),
    "max_input_lag_s": (1.0, "Overload guard: when an input message reaches the node more than this long (wall clock) after its publisher wrote it, input is discarded unmonitored (counted as overload_dropped, WARN) until the node is back within a tenth of it; 0 = off."),
    "input_qos_depth": (0, "Input subscription history: 0 = reliable keep-all (loss-free), N = reliable keep-last N."),
    "output_qos_depth": (0, "Output publisher history: 0 = reliable keep-all (loss-free towards a recorder), N = reliable keep-last N."),
}


def preset_parameters(plant: str | None = None) -> dict[str, Any]:
    """The full parameter set: generic defaults, overridden by a registered plant's preset.

    Parameters
    ----------
    plant : str, optional
        A plant name of :func:`fdi_monitor.plants.get_plant`; None gives the generic defaults.

    Raises
    ------
    KeyError
        ``plant`` is not registered (the message lists the known ones).
    """
    params = {k: v[0] for k, v in PARAMETERS.items()}
    if plant is not None:
        from fdi_monitor.plants import get_plant

        params.update(get_plant(plant).observer_parameters)
    return params


def resolve_config_file(name: str) -> Path:
    """A path relative to the working directory; a bare file name that is not there → the
    shipped ``config/`` file (:func:`fdi_monitor.resources.user_file`).

    Raises
    ------
    FileNotFoundError
        Nothing found; the message names the ``monitor_file`` parameter and what was tried.
    """
    if not str(name).strip():
        raise FileNotFoundError("parameter `monitor_file` is empty: name the monitor file to run")
    from fdi_monitor.resources import user_file

    return user_file(name, "parameter `monitor_file` =")


def _int_at_least(full: dict, key: str, low: int) -> None:
    v = full[key]
    if isinstance(v, bool) or int(v) != v or int(v) < low:
        raise ValueError(f"parameter `{key}` = {v!r}: must be an integer ≥ {low}")


@dataclass
class ObserverConfig:
    """Validated parameter set of the observer (attribute access by parameter name)."""

    params: dict[str, Any]

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> "ObserverConfig":
        """Generic defaults updated with ``params``, checked.

        Raises
        ------
        ValueError
            An unknown parameter, or a value out of range (the message names it).
        """
        unknown = set(params) - set(PARAMETERS)
        if unknown:
            raise ValueError(f"observer: unknown parameter(s) {sorted(unknown)}; known: {sorted(PARAMETERS)}")
        full = {k: v[0] for k, v in PARAMETERS.items()}
        full.update(params)
        for key in ("stale_timeout_s", "stale_check_period_s", "time_jump_s", "sync_window_s", "state_limit"):
            if not float(full[key]) > 0:
                raise ValueError(f"parameter `{key}` = {full[key]!r}: must be > 0")
        for key in ("warn_hold_s", "diagnostics_period_s", "idle_exit_s", "settle_s", "max_input_lag_s"):
            if not float(full[key]) >= 0:
                raise ValueError(f"parameter `{key}` = {full[key]!r}: must be ≥ 0")
        if not float(full["settle_max_s"]) >= float(full["settle_s"]):
            raise ValueError(f"parameter `settle_max_s` = {full['settle_max_s']!r}: must be ≥ settle_s "
                             f"({full['settle_s']!r})")
        if full["gap_fill"] not in ("interpolate", "none"):
            raise ValueError(f"parameter `gap_fill` = {full['gap_fill']!r}: expected 'interpolate' or 'none'")
        for key in ("max_batch", "sync_queue", "resync_samples"):
            _int_at_least(full, key, 1)
        for key in ("max_gap_samples", "input_qos_depth", "output_qos_depth"):
            _int_at_least(full, key, 0)
        for a, b in (("measurement_fields", "measurement_units"), ("measurement_fields", "model_output_units"),
                     ("input_fields", "input_units"), ("input_fields", "model_input_units"),
                     ("fault_units", "model_fault_units")):
            if len(full[a]) != len(full[b]):
                raise ValueError(f"parameters `{a}` ({len(full[a])} entries) and `{b}` "
                                 f"({len(full[b])} entries) must have the same length")
        return cls(full)

    def __getattr__(self, name: str) -> Any:
        try:
            return self.params[name]
        except KeyError:
            raise AttributeError(name) from None
