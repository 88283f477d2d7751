"""ROS 2 launch file: satellite simulator, observer and (optionally) recorder.

    ros2 launch fdi_monitor satellite_monitor.launch.py [record:=true] [bag:=/tmp/satellite_bag]
        [params_file:=/path/to/satellite_nodes.yaml] [duration:=60.0]

Every node reads the shipped parameters file `config/satellite_nodes.yaml` (see docs/nodes.md);
`fdi-monitor launch satellite` starts the same nodes, with the same file, on the DDS backend.
The description itself is :func:`fdi_monitor.launch_helper.plant_launch_description`.
"""
from fdi_monitor.launch_helper import plant_launch_description

PLANT = "satellite"


def generate_launch_description():
    return plant_launch_description(PLANT)
