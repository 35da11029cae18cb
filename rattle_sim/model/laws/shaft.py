"""The linear torsional shaft: ``f = k delta + c rate``."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rattle_sim.jit import jitable
from rattle_sim.model.laws.base import check_positive, PiecewiseLinear

__all__ = ['force_kernel', 'KIND', 'LinearShaft']

#: Kernel kind of the linear shaft in a packed model.
KIND = 0


@jitable(inline=True)
def force_kernel(delta, rate, p, i):
    """Return the shaft torque k delta + c rate [N·m].

    :param delta: twist [rad]
    :param rate: twist rate [rad/s]
    :param p: array holding the packed parameters [c, k]
    :param i: index of the parameters' first entry in ``p``
    """
    return p[i + 1] * delta + p[i] * rate


_vector_force = np.vectorize(force_kernel, excluded={2, 3}, otypes=[float])


@dataclass(frozen=True)
class LinearShaft:
    """Linear torsional shaft.

    :param stiffness: torsional stiffness [N·m/rad]
    """

    KIND: ClassVar[int] = KIND
    #: Angular coupling: displacement in rad, torque in N·m.
    translational: ClassVar[bool] = False

    stiffness: float

    def __post_init__(self) -> None:
        """Validate the stiffness."""
        object.__setattr__(self, 'stiffness', check_positive('stiffness', self.stiffness))

    def parameters(self, damping: float = 0.0) -> np.ndarray:
        """Return the packed parameters [c, k] read by :func:`force_kernel`.

        :param damping: viscous damping c [N·m·s/rad]
        """
        return np.array([damping, self.stiffness])

    def force(self, delta, rate, damping: float = 0.0):
        """Return the shaft torque [N·m]."""
        return _vector_force(delta, rate, self.parameters(damping), 0)

    def elastic(self, delta):
        """Return the torque at zero rate k delta [N·m]."""
        return self.force(delta, 0.0)

    def pieces(self) -> PiecewiseLinear:
        """Return the law as one linear piece."""
        return PiecewiseLinear((), (self.stiffness,), (0.0,), (0.0,), (True,))

    def stage_stiffness(self, delta: float) -> float:
        """Return the constant stiffness [N·m/rad]."""
        return self.stiffness

    def describe(self) -> dict:
        """Return the law's SI data (JSON-ready)."""
        return {'type': type(self).__name__, 'stiffness_n_m_per_rad': self.stiffness}
