"""Console entry points of the nodes (setup.py ``NODE_SCRIPTS``; ``ros2 run fdi_monitor <name>``).

Each function takes ``argv`` (default ``sys.argv``, so ``--ros-args -p ...`` and
``--params-file`` work as under ROS 2) and returns the process exit code.  Imports are
local so that one node's dependencies (plant, monitor, bag) do not load for another.
``observer`` and ``simulator`` are the generic nodes (everything from parameters); the
``<plant>_…`` ones start them with a registered plant's preset.
"""
from __future__ import annotations

import sys

__all__ = ["observer", "simulator", "plant_observer", "plant_simulator", "recorder", "bag_player"]


def _exit(code) -> int:
    return int(code or 0)


def observer(argv=None) -> int:
    """The generic observer: a monitor from parameters only (``monitor_file``, topics, fields, units)."""
    from fdi_monitor.nodes.observer_node import main

    return _exit(main(argv))


def simulator(argv=None) -> int:
    """The generic simulator: parameter ``plant`` names a registered plant."""
    from fdi_monitor.nodes.simulator import main

    return _exit(main(argv))


def plant_observer(plant: str, argv=None) -> int:
    """The observer with the registered ``plant``'s preset (``<plant>_observer``)."""
    from fdi_monitor.nodes.observer_node import main

    return _exit(main(argv, preset=plant))


def plant_simulator(plant: str, argv=None) -> int:
    """The simulator of the registered ``plant`` (``<plant>_simulator``)."""
    from fdi_monitor.nodes.simulator import main

    return _exit(main(argv, preset=plant))


def recorder(argv=None) -> int:
    from fdi_monitor.nodes.recorder import main

    return _exit(main(argv) if argv is not None else main())


def bag_player(argv=None) -> int:
    from fdi_monitor.nodes.player import main

    return _exit(main(argv) if argv is not None else main())


def _by_name(name: str):
    """The entry function of an executable name: one of :data:`__all__`, or
    ``<plant>_observer`` / ``<plant>_simulator`` for a registered plant."""
    if name in ("observer", "simulator", "recorder", "bag_player"):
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
