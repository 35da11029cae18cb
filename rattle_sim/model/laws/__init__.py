"""Coupling laws, and the registry that dispatches the compiled force kernels.

Each law lives in its own module with its data, its compiled force kernel,
its stiffness, its description and its piecewise-linear structure.  Adding a
law means adding its module and one entry in :data:`LAWS` and in
:func:`coupling_force` here.
"""

from typing import Union

from rattle_sim.jit import jitable
from rattle_sim.model.laws import clutch, mesh, shaft
from rattle_sim.model.laws.base import PiecewiseLinear
from rattle_sim.model.laws.clutch import ClutchDamper
from rattle_sim.model.laws.mesh import GearMesh
from rattle_sim.model.laws.shaft import LinearShaft

__all__ = ['ClutchDamper', 'coupling_force', 'CouplingLaw', 'GearMesh', 'LAWS', 'LinearShaft',
           'PiecewiseLinear']

#: Every coupling law, by its kernel kind.
LAWS = {law.KIND: law for law in (LinearShaft, ClutchDamper, GearMesh)}

CouplingLaw = Union[ClutchDamper, GearMesh, LinearShaft]


@jitable(inline=True)
def coupling_force(kind, delta, rate, p, i):
    """Return the force of a coupling of kernel ``kind`` [N·m or N].

    :param kind: the law's kernel kind (``KIND`` of its module)
    :param delta: relative displacement [rad or m]
    :param rate: its rate [rad/s or m/s]
    :param p: array holding the law's packed parameters (the damping first)
    :param i: index of the parameters' first entry in ``p``
    """
    if kind == clutch.KIND:
        return clutch.force_kernel(delta, rate, p, i)
    if kind == mesh.KIND:
        return mesh.force_kernel(delta, rate, p, i)
    return shaft.force_kernel(delta, rate, p, i)
