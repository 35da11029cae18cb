"""The ROS-free live simulation behind the node.

Inputs that change while it runs, and real-time pacing.
"""

__all__ = ['simulation']
