"""The ROS 2 layer: the node, recording, bag reading and replay."""
