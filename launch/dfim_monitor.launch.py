"""ROS 2 launch file: dfim simulator, observer and (optionally) recorder.

    ros2 launch fdi_monitor dfim_monitor.launch.py [record:=true] [bag:=/tmp/dfim_bag]
        [params_file:=/path/to/dfim_nodes.yaml] [duration:=60.0]

Every node reads the shipped parameters file `config/dfim_nodes.yaml` (see docs/nodes.md);
`fdi-monitor launch dfim` starts the same nodes, with the same file, on the DDS backend.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PLANT = "dfim"


def generate_launch_description():
    share = get_package_share_directory("fdi_monitor")
    default_params = os.path.join(share, "config", f"{PLANT}_nodes.yaml")
    params_file = LaunchConfiguration("params_file")
    duration = LaunchConfiguration("duration")
    record = LaunchConfiguration("record")
    bag = LaunchConfiguration("bag")
    topics = [
        f"/{PLANT}/" + t for t in (
            ("measurement", "input", "truth/output", "truth/fault") if PLANT == "dfim" else
            ("imu", "torque_command", "truth/angular_velocity", "truth/fault"))
    ] + [f"/{PLANT}/observer/" + t for t in ("output_estimate", "residual", "fault_estimate",
                                              "evaluation")] + ["/diagnostics"]
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 parameters file for all nodes"),
        DeclareLaunchArgument("duration", default_value="0.0",
                              description="simulated seconds (0: until stopped)"),
        DeclareLaunchArgument("record", default_value="false",
                              description="also start the recorder"),
        DeclareLaunchArgument("bag", default_value=f"{PLANT}_bag",
                              description="bag directory written by the recorder"),
        Node(package="fdi_monitor", executable=f"{PLANT}_observer", name=f"{PLANT}_observer",
             parameters=[params_file], output="screen"),
        Node(package="fdi_monitor", executable=f"{PLANT}_simulator", name=f"{PLANT}_simulator",
             parameters=[params_file, {"duration_s": duration}], output="screen"),
        Node(package="fdi_monitor", executable="recorder", name=f"{PLANT}_recorder",
             parameters=[params_file, {"output": bag, "topics": topics}], output="screen",
             condition=IfCondition(record)),
    ])
