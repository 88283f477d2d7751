"""fdi_monitor: one ament_python package that also installs with plain ``pip install .``.

Under ROS 2 (colcon) the scripts go to ``lib/fdi_monitor`` (setup.cfg) so ``ros2 run`` finds
them; under pip the same ``console_scripts`` land on the PATH of the environment.
"""
from glob import glob

from setuptools import find_packages, setup

package_name = "fdi_monitor"

# Executables: ``ros2 run fdi_monitor <name>`` and console scripts of the same name.
NODE_SCRIPTS = {
    "observer": "fdi_monitor.nodes.entry:observer",
    "simulator": "fdi_monitor.nodes.entry:simulator",
    "dfim_simulator": "dfim_fdi.registration:simulator_main",
    "dfim_observer": "dfim_fdi.registration:observer_main",
    "satellite_simulator": "satellite_fdi.registration:simulator_main",
    "satellite_observer": "satellite_fdi.registration:observer_main",
    "recorder": "fdi_monitor.nodes.entry:recorder",
    "bag_player": "fdi_monitor.nodes.entry:bag_player",
    "smoke_talker": "fdi_monitor.nodes.smoke:talker_main",
    "smoke_listener": "fdi_monitor.nodes.smoke:listener_main",
}

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["fdi_monitor", "fdi_monitor.*", "dfim_fdi", "dfim_fdi.*",
                                    "satellite_fdi", "satellite_fdi.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml"))),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "cvxpy>=1.4",       # LMI synthesis (Clarabel/SCS come with it)
        "numba>=0.58",      # compiled inner loops: plant RK4 and observer kernels
        "PyYAML>=6",
        "mcap>=1.1",        # bag writing/reading
        "rosbags>=0.10",    # parses the message definitions stored in bags; codec of sequences
        "matplotlib>=3.6",  # figures written by reproduce/report
        "tqdm>=4.60",       # progress bars
        "cyclonedds>=0.10.5",  # the DDS backend used where rclpy is absent
    ],
    extras_require={
        # The DDS runtime is already a default dependency; the extra exists so that
        # ``pip install .[dds]`` in the documentation keeps working if that changes.
        "dds": ["cyclonedds>=0.10.5"],
        "test": ["pytest>=7", "rosbags>=0.10", "pytest-timeout>=2"],
        # Real ROS 2 Jazzy from PyPI (manylinux x86_64 wheels, CPython 3.10-3.13): rclpy on
        # Fast DDS (Jazzy's default RMW) and the message packages the nodes use. With these
        # installed the runtime selects rclpy; ``make test`` runs the suite once with them.
        "ros": [
            "ros-jazzy-rclpy",
            "ros-jazzy-rmw-fastrtps-cpp",
            "ros-jazzy-rmw-dds-common",
            "ros-jazzy-builtin-interfaces",
            "ros-jazzy-std-msgs",
            "ros-jazzy-geometry-msgs",
            "ros-jazzy-sensor-msgs",
            "ros-jazzy-diagnostic-msgs",
            "ros-jazzy-rosgraph-msgs",
            "ros-jazzy-rcl-interfaces",
            "ros-jazzy-ament-index-python",
        ],
        # Building the package the ROS 2 way (``colcon build``) in the ROS test environment.
        "colcon": ["colcon-common-extensions", "colcon-ros", "ros-jazzy-ament-package"],
    },
    zip_safe=True,
    maintainer="fdi_monitor developers",
    maintainer_email="fdi-monitor@example.org",
    description="Observer-based online fault detection and isolation for ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["fdi-monitor = fdi_monitor.cli:main"]
        + [f"{name} = {target}" for name, target in NODE_SCRIPTS.items()],
        # plant packages: each module registers its plant (fdi_monitor.plants)
        "fdi_monitor.plants": ["dfim = dfim_fdi.registration", "satellite = satellite_fdi.registration"],
    },
)
