"""A private ROS session for the tools that drive ``sim_node`` (demo, node benchmark).

The tools start the node in a subprocess on a ROS domain of their own, with
DDS discovery kept on localhost, and talk to it from an rclpy node in a
private context.
"""

import os
from pathlib import Path
import sys


def ros_environment(domain_id: int) -> dict:
    """Return the environment of a ROS process on ``domain_id``, discovery on localhost."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', RCUTILS_LOGGING_BUFFERED_STREAM='0')


def sim_node_command(params: dict) -> list:
    """Return the command line of the installed ``sim_node`` with ROS parameters."""
    command = [str(Path(sys.executable).parent / 'sim_node'), '--ros-args']
    for name, value in params.items():
        command += ['-p', f'{name}:={value}']
    return command


class Session:
    """An rclpy node with its own context and executor; close it when done.

    :param name: node name
    :param domain_id: ROS domain to join
    """

    def __init__(self, name: str, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_once(self, timeout_sec: float) -> None:
        """Serve pending callbacks, waiting at most ``timeout_sec``."""
        self.executor.spin_once(timeout_sec=timeout_sec)

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
