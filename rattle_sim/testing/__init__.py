"""Testing other packages against the simulated driveline: a pytest plugin and its handle.

``pip install`` (or a colcon install) of rattle_sim registers the plugin
(:mod:`rattle_sim.testing.plugin`, entry point ``pytest11``), so any package's tests
can ask for the ``rattle_sim`` fixture: ``sim_node`` in a private ROS domain, in
lock-step by default, stopped as a terminal would at the end of the test.  See
:class:`~rattle_sim.ros.handle.SimHandle` (re-exported here) for what a test can do with it.
"""

from rattle_sim.ros.handle import find_sim_node, SimHandle, SimNodeError

__all__ = ['find_sim_node', 'SimHandle', 'SimNodeError']
