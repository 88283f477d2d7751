"""fdi_monitor: plant-agnostic core of observer-based fault detection and isolation.

Layer 1 (algorithms, no ROS/DDS/file formats beyond YAML for model objects):
``faults``, ``multimodel``, ``identification``, ``synthesis``, ``observers``,
``evaluation``, ``metrics``, ``ts_model``.
Layer 3 (plumbing): ``runtime`` (rclpy or Cyclone DDS), ``bag``, ``nodes``.
See ARCHITECTURE.md.
"""
__version__ = "0.1.0"
