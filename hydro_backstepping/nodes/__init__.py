"""The ROS 2 nodes: topics, parameters and timers wired to the core and simulation objects."""
