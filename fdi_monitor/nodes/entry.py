"""Console entry points of the nodes (setup.py ``NODE_SCRIPTS``; ``ros2 run fdi_monitor <name>``).

Each function takes ``argv`` (default ``sys.argv``, so ``--ros-args -p ...`` and
``--params-file`` work as under ROS 2) and returns the process exit code.  Imports are
local so that one node's dependencies (plant, monitor, bag) do not load for another.
``observer`` and ``simulator`` are the generic nodes (everything from parameters); the
``<plant>_…`` ones start them with a registered plant's preset.
"""
from __future__ import annotations

import sys

from fdi_monitor.nodes.help import NODE_HELP, help_or_none as _help_or_none, node_help

__all__ = ["observer", "simulator", "plant_observer", "plant_simulator", "recorder", "bag_player",
           "smoke_talker", "smoke_listener", "NODE_HELP", "node_help"]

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
    from fdi_monitor.nodes.smoke import talker_main

    return _run("smoke_talker", talker_main, argv)


def smoke_listener(argv=None) -> int:
    """The ``smoke_listener`` executable."""
    if (code := _help_or_none(argv, "smoke_listener", "smoke_listener")) is not None:
        return code
    from fdi_monitor.nodes.smoke import listener_main

    return _run("smoke_listener", listener_main, argv)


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
