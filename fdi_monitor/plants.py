"""Plants behind a registry: what a plant package tells the generic nodes and commands.

A plant package registers one :class:`PlantSpec` (``register_plant``) from its
``registration`` module; :func:`get_plant` finds it by name, importing the modules declared
in the ``fdi_monitor.plants`` entry-point group on first use (setup.py), so the generic
code never names a plant.  A plant defined elsewhere (a test, another package) registers
itself the same way, or is imported by its module name (``module`` argument of
:func:`get_plant`, the simulator's ``plant_module`` parameter).

Example::

    register_plant(PlantSpec(name="tank", make_simulator=TankAdapter.from_parameters,
                             channels=("level",), ...))
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable, Mapping

__all__ = ["PlantSpec", "MessageLayout", "register_plant", "get_plant", "plant_names"]

ENTRY_POINT_GROUP = "fdi_monitor.plants"


@dataclass(frozen=True)
class MessageLayout:
    """How a simulator writes one vector into a message.

    ``type`` is the ROS type (``sensor_msgs/msg/Imu``); ``fields`` the field path of each
    vector entry; ``constants`` fixed values written into every message (e.g. REP 145's
    ``orientation_covariance[0] = -1`` for an IMU without orientation)."""

    type: str
    fields: tuple[str, ...]
    constants: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class PlantSpec:
    """What a plant package contributes.

    Attributes
    ----------
    name : str
        Registry key and executable prefix (``<name>_simulator``, ``<name>_observer``).
    make_simulator : callable
        ``make_simulator(params) -> adapter`` from the simulator node's parameters; the
        adapter has ``sample_time`` (s) and ``next_block(n) -> {"t", "y", "u", "y_true",
        "faults"}`` (arrays in topic units, ``n`` rows each).
    measurement, input : MessageLayout
        How the simulator publishes ``y`` and ``u`` (the observer preset reads the same).
    channels : tuple of str
        Fault channel names (report fallback).
    fault_units, output_units : tuple of str
        Topic units of the fault channels and of the measured outputs (report labels).
    observer_parameters, simulator_parameters : mapping
        The observer's and the simulator's preset: overrides of their generic defaults.
    config_files : mapping
        Shipped files by role: ``monitor`` (the monitor file), ``nodes`` (the ROS 2
        parameters file of the launch file and of ``fdi-monitor launch``).
    demo : mapping
        Defaults of ``fdi-monitor demo`` (``duration``, ``realtime_factor``) and
        ``fault_spec(duration) -> str``, the demo's ``faults`` parameter.
    """

    name: str
    make_simulator: Callable[[dict], Any]
    measurement: MessageLayout
    input: MessageLayout
    channels: tuple[str, ...]
    fault_units: tuple[str, ...]
    output_units: tuple[str, ...]
    observer_parameters: Mapping[str, Any] = field(default_factory=dict)
    simulator_parameters: Mapping[str, Any] = field(default_factory=dict)
    config_files: Mapping[str, str] = field(default_factory=dict)
    demo: Mapping[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, PlantSpec] = {}
_DISCOVERED = False


def register_plant(spec: PlantSpec) -> PlantSpec:
    """Register ``spec`` under ``spec.name`` (a later registration of the name replaces it).

    Raises
    ------
    TypeError
        ``spec`` is not a :class:`PlantSpec`.
    """
    if not isinstance(spec, PlantSpec):
        raise TypeError(f"register_plant: expected a PlantSpec, got {type(spec).__name__}")
    _REGISTRY[spec.name] = spec
    return spec


def _discover() -> None:
    global _DISCOVERED
    if _DISCOVERED:
        return
    _DISCOVERED = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        importlib.import_module(ep.value.split(":")[0])


def plant_names() -> list[str]:
    """Names of every registered (or declared) plant."""
    _discover()
    return sorted(_REGISTRY)


def get_plant(name: str, module: str | None = None) -> PlantSpec:
    """The registered plant ``name``.

    Parameters
    ----------
    name : str
    module : str, optional
        A module to import first (it registers the plant), for plants not declared as
        entry points.

    Raises
    ------
    KeyError
        No such plant (the message lists the known ones).
    """
    if module:
        importlib.import_module(module)
    if name not in _REGISTRY:
        _discover()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"plant {name!r}: not registered; known plants: {sorted(_REGISTRY)}") from None
