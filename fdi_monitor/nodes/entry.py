"""Console entry points of the nodes (setup.py ``NODE_SCRIPTS``; ``ros2 run fdi_monitor <name>``).

Each function takes ``argv`` (default ``sys.argv``, so ``--ros-args -p ...`` and
``--params-file`` work as under ROS 2) and returns the process exit code.  Imports are
local so that one node's dependencies (plant, monitor, bag) do not load for another.
"""
from __future__ import annotations

import sys

__all__ = ["dfim_simulator", "dfim_observer", "satellite_simulator", "satellite_observer",
           "recorder", "bag_player"]


def _exit(code) -> int:
    return int(code or 0)


def dfim_simulator(argv=None) -> int:
    from fdi_monitor.nodes.simulator import main

    return _exit(main(argv, preset="dfim"))


def satellite_simulator(argv=None) -> int:
    from fdi_monitor.nodes.simulator import main

    return _exit(main(argv, preset="satellite"))


def dfim_observer(argv=None) -> int:
    from fdi_monitor.nodes.observer_node import main

    return _exit(main(argv, preset="dfim"))


def satellite_observer(argv=None) -> int:
    from fdi_monitor.nodes.observer_node import main

    return _exit(main(argv, preset="satellite"))


def recorder(argv=None) -> int:
    from fdi_monitor.nodes.recorder import main

    return _exit(main(argv) if argv is not None else main())


def bag_player(argv=None) -> int:
    from fdi_monitor.nodes.player import main

    return _exit(main(argv) if argv is not None else main())


if __name__ == "__main__":  # python -m fdi_monitor.nodes.entry <name> [args]
    name = sys.argv[1] if len(sys.argv) > 1 else ""
    fn = globals().get(name)
    if name not in __all__ or fn is None:
        sys.exit(f"usage: python -m fdi_monitor.nodes.entry {{{'|'.join(__all__)}}} [--ros-args ...]")
    sys.exit(fn([sys.argv[0]] + sys.argv[2:]))
