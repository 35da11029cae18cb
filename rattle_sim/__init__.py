"""rattle_sim: driveline gear-rattle simulator after Yoon & Kim (2015).

The numerical core (couplings, driveline assembly, integration, analysis and
bag I/O) imports without rclpy; the ROS 2 node is a thin layer over it.
"""

__all__ = ['__version__']

__version__ = '0.1.0'
