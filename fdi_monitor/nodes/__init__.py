"""ROS nodes of fdi_monitor (simulators, observer node, recorder, player, smoke pair).

Every node is written once against :mod:`fdi_monitor.runtime` and runs under rclpy or on
the Cyclone DDS backend.
"""
