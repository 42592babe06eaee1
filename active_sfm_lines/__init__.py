"""Active structure-from-motion for 3D straight lines (Mateus, Tahri, Miraldo, IROS 2018).

The core modules (geometry, dynamics, observer, control, base, simulation, metrics) import no
rclpy; the ROS 2 nodes are thin wrappers around them.
"""

__version__ = '0.1.0'
