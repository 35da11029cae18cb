"""The ROS 2 layer: the node, recording, bag reading and replay."""

__all__ = ['bag_reader', 'node', 'recording', 'replay']
