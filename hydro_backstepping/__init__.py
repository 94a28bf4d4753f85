"""Integrator backstepping control of a proportional valve and hydraulic cylinder.

Core modules (parameters, physics, control law, references, estimation, simulation) are plain
Python and numpy and never import rclpy; the node and tool modules wire them to ROS 2.
"""
