"""The one description behind every ``launch/<plant>_monitor.launch.py`` (``ros2 launch``).

:func:`launch_nodes` says which nodes a plant's launch starts, with which parameters
(plain data, testable without ROS 2); :func:`plant_launch_description` turns that into a
``launch.LaunchDescription`` (``launch`` and ``launch_ros`` are imported only there: they
exist only in a ROS 2 installation).  ``fdi-monitor launch PLANT`` starts the same nodes
with the same parameters file on the DDS backend.
"""
from __future__ import annotations

from typing import Any

__all__ = ["launch_arguments", "launch_nodes", "plant_launch_description"]


def launch_arguments(plant: str) -> list[tuple[str, str, str]]:
    """``(name, default, description)`` of the launch arguments (``params_file`` is a file
    name here; the launch file resolves it in the package's share directory)."""
    from fdi_monitor.plants import get_plant

    spec = get_plant(plant)
    return [("params_file", spec.config_files.get("nodes", f"{plant}_nodes.yaml"),
             "ROS 2 parameters file for all nodes"),
            ("duration", "0.0", "simulated seconds (0: until stopped)"),
            ("record", "false", "also start the recorder"),
            ("bag", f"{plant}_bag", "bag directory written by the recorder")]


def launch_nodes(plant: str) -> list[dict[str, Any]]:
    """The nodes of a plant's launch: ``executable``, ``name``, the parameter overrides
    given beside the parameters file (``$duration``/``$bag``: launch arguments), and
    ``condition`` (a launch argument or None)."""
    from fdi_monitor.commands.launch import plant_topics

    return [
        {"executable": f"{plant}_observer", "name": f"{plant}_observer", "parameters": {}, "condition": None},
        {"executable": f"{plant}_simulator", "name": f"{plant}_simulator",
         "parameters": {"duration_s": "$duration"}, "condition": None},
        {"executable": "recorder", "name": f"{plant}_recorder",
         "parameters": {"output": "$bag", "topics": plant_topics(plant)}, "condition": "record"},
    ]


def plant_launch_description(plant: str) -> Any:
    """The ``LaunchDescription`` of a registered plant (needs a ROS 2 installation)."""
    import os

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    share = get_package_share_directory("fdi_monitor")
    actions = []
    for name, default, description in launch_arguments(plant):
        if name == "params_file":
            default = os.path.join(share, "config", default)
        actions.append(DeclareLaunchArgument(name, default_value=default, description=description))
    params_file = LaunchConfiguration("params_file")

    def value(v):
        return LaunchConfiguration(v[1:]) if isinstance(v, str) and v.startswith("$") else v

    for node in launch_nodes(plant):
        overrides = {k: value(v) for k, v in node["parameters"].items()}
        cond = node["condition"]
        actions.append(Node(package="fdi_monitor", executable=node["executable"], name=node["name"],
                            parameters=[params_file] + ([overrides] if overrides else []), output="screen",
                            condition=IfCondition(LaunchConfiguration(cond)) if cond else None))
    return LaunchDescription(actions)
