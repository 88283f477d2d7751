"""Console entry points of the nodes (setup.py ``NODE_SCRIPTS``; ``ros2 run fdi_monitor <name>``).

Each function takes ``argv`` (default ``sys.argv``, so ``--ros-args -p ...`` and
``--params-file`` work as under ROS 2) and returns the process exit code.  Imports are
local so that one node's dependencies (plant, monitor, bag) do not load for another.
``observer`` and ``simulator`` are the generic nodes (everything from parameters); the
``<plant>_…`` ones start them with a registered plant's preset.
"""
from __future__ import annotations

import importlib
import sys

from fdi_monitor.nodes.help import format_help, help_requested

__all__ = ["observer", "simulator", "plant_observer", "plant_simulator", "recorder", "bag_player",
           "smoke_talker", "smoke_listener", "NODE_HELP", "node_help"]

#: What ``--help`` says of each kind of node: the module and attribute of its parameter
#: table, a summary, and the topics (parameter names or sentences).  The tables live with
#: the nodes; importing them loads neither the middleware nor a plant or monitor.
NODE_HELP = {
    "observer": {
        "table": ("fdi_monitor.pipeline.config", "PARAMETERS"),
        "summary": "The observer node: runs the monitor of `monitor_file` on every sample of the "
                   "measurement and input topics (paired by stamp) and publishes the output "
                   "estimate, the residual, the fault estimate, the evaluated residual and "
                   "diagnostics (OK/WARN/ERROR/STALE per fault channel). Parameters that are not "
                   "declared are rejected (exit 2).",
        "subscribes": ["measurement_topic", "input_topic"],
        "publishes": ["estimate_topic", "residual_topic", "fault_topic", "evaluation_topic",
                      "diagnostics_topic"],
    },
    "simulator": {
        "table": ("fdi_monitor.pipeline.simulation", "PARAMETERS"),
        "summary": "The simulator node: streams a registered plant at its sample rate (stamps are "
                   "simulated time from t = 0, paced to the wall clock by realtime_factor), with "
                   "the fault scenario of `faults`. Parameters that are not declared are "
                   "rejected (exit 2).",
        "publishes": ["measurement_topic", "input_topic", "truth_output_topic", "truth_fault_topic"],
    },
    "recorder": {
        "table": ("fdi_monitor.nodes.recorder", "RecorderNode.PARAMETERS"),
        "summary": "The recorder node: records topics into a rosbag2-compatible MCAP bag "
                   "(and, optionally, fault-triggered snapshot bags). Stops on SIGINT/SIGTERM "
                   "or after max_duration.",
        "subscribes": ["the topics selected by `topics` / `topic_regex` / `exclude_regex` "
                       "(every topic when both are empty), as they appear in the graph",
                       "snapshot.diagnostics_topic"],
    },
    "bag_player": {
        "table": ("fdi_monitor.nodes.player", "BagPlayer.PARAMETERS"),
        "summary": "The bag player node: publishes the messages of a recorded bag with their "
                   "recorded timing (scaled by `rate`) and QoS.",
        "positional": "[BAG]",
        "publishes": ["the bag's topics (all, or those selected by `topics` / `topic_regex`)"],
    },
    "smoke_talker": {
        "table": ("fdi_monitor.nodes.smoke", "TALKER_PARAMETERS"),
        "summary": "Smoke test of the middleware: sends `count` stamped vectors with "
                   "deterministic values that smoke_listener checks.",
        "publishes": ["topic"],
    },
    "smoke_listener": {
        "table": ("fdi_monitor.nodes.smoke", "LISTENER_PARAMETERS"),
        "summary": "Smoke test of the middleware: receives smoke_talker's vectors and checks "
                   "that every one arrived, in order, with the values sent (exit 0 when so).",
        "subscribes": ["topic"],
    },
}


def _table(kind: str) -> dict:
    module, attr = NODE_HELP[kind]["table"]
    obj = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def node_help(executable: str, kind: str, plant: str | None = None) -> str:
    """The ``--help`` text of ``executable``, a node of ``kind`` (a key of :data:`NODE_HELP`)
    with the preset of the registered ``plant`` (None: the generic defaults)."""
    info = NODE_HELP[kind]
    defaults = None
    summary = info["summary"]
    if plant is not None:
        from fdi_monitor.plants import get_plant

        spec = get_plant(plant)
        defaults = spec.observer_parameters if kind == "observer" else spec.simulator_parameters
        summary = f"{kind.capitalize()} of the registered plant `{plant}` (its preset gives the defaults below). {summary}"
    return format_help(executable, summary, _table(kind), defaults=defaults,
                       publishes=info.get("publishes", ()), subscribes=info.get("subscribes", ()),
                       positional=info.get("positional", ""))


def _help_or_none(argv, executable: str, kind: str, plant: str | None = None) -> int | None:
    """Print the help and return 0 when ``-h/--help`` is among the node's own arguments."""
    argv = list(sys.argv if argv is None else argv)
    if not help_requested(argv):
        return None
    sys.stdout.write(node_help(executable, kind, plant))
    sys.stdout.flush()
    return 0


def _exit(code) -> int:
    return int(code or 0)


def _run(executable: str, main, *args) -> int:
    """``main(*args)`` as an exit code; a user's mistake that escapes the node (a malformed
    ``--ros-args``, a bad parameters or monitor file) becomes one line on stderr and exit 2
    (``FDI_MONITOR_DEBUG=1`` shows the traceback)."""
    try:
        return _exit(main(*args))
    except Exception as exc:  # noqa: BLE001 - the process boundary of the node
        from fdi_monitor.cli import debug_enabled, user_error_message

        message = user_error_message(exc)
        if message is None or debug_enabled([]):
            raise
        print(f"{executable}: error: {message}", file=sys.stderr)
        return 2


def observer(argv=None) -> int:
    """The generic observer: a monitor from parameters only (``monitor_file``, topics, fields, units)."""
    if (code := _help_or_none(argv, "observer", "observer")) is not None:
        return code
    from fdi_monitor.nodes.observer_node import main

    return _run("observer", main, argv)


def simulator(argv=None) -> int:
    """The generic simulator: parameter ``plant`` names a registered plant."""
    if (code := _help_or_none(argv, "simulator", "simulator")) is not None:
        return code
    from fdi_monitor.nodes.simulator import main

    return _run("simulator", main, argv)


def plant_observer(plant: str, argv=None) -> int:
    """The observer with the registered ``plant``'s preset (``<plant>_observer``)."""
    if (code := _help_or_none(argv, f"{plant}_observer", "observer", plant)) is not None:
        return code
    from fdi_monitor.nodes.observer_node import main

    return _run(f"{plant}_observer", main, argv, plant)


def plant_simulator(plant: str, argv=None) -> int:
    """The simulator of the registered ``plant`` (``<plant>_simulator``)."""
    if (code := _help_or_none(argv, f"{plant}_simulator", "simulator", plant)) is not None:
        return code
    from fdi_monitor.nodes.simulator import main

    return _run(f"{plant}_simulator", main, argv, plant)


def recorder(argv=None) -> int:
    """The ``recorder`` executable."""
    if (code := _help_or_none(argv, "recorder", "recorder")) is not None:
        return code
    from fdi_monitor.nodes.recorder import main

    return _run("recorder", main, argv)


def bag_player(argv=None) -> int:
    """The ``bag_player`` executable."""
    if (code := _help_or_none(argv, "bag_player", "bag_player")) is not None:
        return code
    from fdi_monitor.nodes.player import main

    return _run("bag_player", main, argv)


def smoke_talker(argv=None) -> int:
    """The ``smoke_talker`` executable."""
    if (code := _help_or_none(argv, "smoke_talker", "smoke_talker")) is not None:
        return code
    from fdi_monitor.nodes.smoke import _talker_main

    return _run("smoke_talker", _talker_main, argv)


def smoke_listener(argv=None) -> int:
    """The ``smoke_listener`` executable."""
    if (code := _help_or_none(argv, "smoke_listener", "smoke_listener")) is not None:
        return code
    from fdi_monitor.nodes.smoke import _listener_main

    return _run("smoke_listener", _listener_main, argv)


def _by_name(name: str):
    """The entry function of an executable name: one of :data:`__all__`, or
    ``<plant>_observer`` / ``<plant>_simulator`` for a registered plant."""
    if name in ("observer", "simulator", "recorder", "bag_player", "smoke_talker", "smoke_listener"):
        return globals()[name]
    for suffix, fn in (("_observer", plant_observer), ("_simulator", plant_simulator)):
        if name.endswith(suffix) and len(name) > len(suffix):
            from fdi_monitor.plants import plant_names

            plant = name[:-len(suffix)]
            if plant in plant_names():
                return lambda argv=None: fn(plant, argv)
    return None


if __name__ == "__main__":  # python -m fdi_monitor.nodes.entry <name> [args]
    name = sys.argv[1] if len(sys.argv) > 1 else ""
    fn = _by_name(name)
    if fn is None:
        sys.exit(f"usage: python -m fdi_monitor.nodes.entry "
                 f"{{observer|simulator|recorder|bag_player|<plant>_observer|<plant>_simulator}} [--ros-args ...]")
    sys.exit(fn([sys.argv[0]] + sys.argv[2:]))
