"""Thin ROS 2 nodes: parameters, message conversion, calls into the ROS-free core."""
