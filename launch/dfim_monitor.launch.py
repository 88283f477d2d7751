"""ROS 2 launch file: dfim simulator, observer and (optionally) recorder.

    ros2 launch fdi_monitor dfim_monitor.launch.py [record:=true] [bag:=/tmp/dfim_bag]
        [params_file:=/path/to/dfim_nodes.yaml] [duration:=60.0]

Every node reads the shipped parameters file `config/dfim_nodes.yaml` (see docs/nodes.md);
`fdi-monitor launch dfim` starts the same nodes, with the same file, on the DDS backend.
The description itself is :func:`fdi_monitor.launch_helper.plant_launch_description`.
"""
from fdi_monitor.launch_helper import plant_launch_description

PLANT = "dfim"


def generate_launch_description():
    return plant_launch_description(PLANT)
