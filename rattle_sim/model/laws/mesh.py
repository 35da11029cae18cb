"""The gear mesh with backlash, along the line of action (paper §3.3, Eq. 22).

``f = k_g [(delta - b/2) s(delta - b/2) + (delta + b/2) s(-delta - b/2)]
+ c rate [s(delta - b/2) + s(-delta - b/2)]`` with the smoothed step
``s(x) = ½(1 + tanh sigma_g x)``: the piecewise law ``k_g (delta - b/2)`` on
the drive flank, 0 inside the backlash b and ``k_g (delta + b/2)`` on the coast
flank, with the mesh damping acting only while the teeth are in contact.
"""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rattle_sim.jit import jitable
from rattle_sim.model.laws.base import check_nonnegative, check_positive, PiecewiseLinear
from rattle_sim.model.laws.smoothing import smooth_step

__all__ = ['DEFAULT_SIGMA_MESH', 'force_kernel', 'GearMesh', 'KIND']

#: Kernel kind of the gear mesh in a packed model.
KIND = 2

#: Default gear-mesh smoothing factor sigma_g [1/m] (paper §3.3).
DEFAULT_SIGMA_MESH = 1.0e10


@jitable(inline=True)
def force_kernel(delta, rate, p, i):
    """Return the mesh force with backlash and contact-gated damping [N].

    :param delta: relative mesh displacement along the line of action [m]
    :param rate: its rate [m/s]
    :param p: array holding the packed parameters [c, k_g, b/2, sigma_g]
    :param i: index of the parameters' first entry in ``p``
    """
    stiffness = p[i + 1]
    half_backlash = p[i + 2]
    sigma = p[i + 3]
    drive = smooth_step(sigma * (delta - half_backlash))
    coast = smooth_step(-sigma * (delta + half_backlash))
    elastic = stiffness * ((delta - half_backlash) * drive + (delta + half_backlash) * coast)
    return elastic + p[i] * rate * (drive + coast)


_vector_force = np.vectorize(force_kernel, excluded={2, 3}, otypes=[float])


@dataclass(frozen=True)
class GearMesh:
    """Gear mesh with backlash, along the line of action.

    :param stiffness: mesh stiffness k_g [N/m]
    :param backlash: total backlash b [m]
    :param sigma: smoothing factor sigma_g [1/m]
    """

    KIND: ClassVar[int] = KIND
    #: Translational coupling: displacement in m, force in N.
    translational: ClassVar[bool] = True

    stiffness: float
    backlash: float
    sigma: float = DEFAULT_SIGMA_MESH

    def __post_init__(self) -> None:
        """Validate the fields."""
        object.__setattr__(self, 'stiffness', check_positive('stiffness', self.stiffness))
        object.__setattr__(self, 'backlash', check_nonnegative('backlash', self.backlash))
        object.__setattr__(self, 'sigma', check_positive('sigma', self.sigma))

    @property
    def half_backlash(self) -> float:
        """Return b/2 [m]."""
        return 0.5 * self.backlash

    def parameters(self, damping: float = 0.0) -> np.ndarray:
        """Return the packed parameters [c, k_g, b/2, sigma_g] read by :func:`force_kernel`.

        :param damping: mesh damping c_g [N·s/m]
        """
        return np.array([damping, self.stiffness, self.half_backlash, self.sigma])

    def force(self, delta, rate, damping: float = 0.0):
        """Return the smoothed mesh force [N]; damping acts only in contact.

        :param delta: relative mesh displacement [m]
        :param rate: its rate [m/s]
        :param damping: mesh damping c_g [N·s/m]
        """
        return _vector_force(delta, rate, self.parameters(damping), 0)

    def elastic(self, delta):
        """Return the force at zero rate [N]."""
        return self.force(delta, 0.0)

    def pieces(self) -> PiecewiseLinear:
        """Return the law's non-smooth limit: coast contact, the gap, drive contact."""
        k, h = self.stiffness, self.half_backlash
        if h == 0.0:
            return PiecewiseLinear((), (k,), (0.0,), (0.0,), (True,))
        return PiecewiseLinear((-h, h), (k, 0.0, k), (k * h, 0.0, -k * h), (0.0, 0.0, 0.0),
                               (True, False, True))

    def stage_stiffness(self, delta: float) -> float:
        """Return k_g in contact and 0 inside the backlash [N/m]."""
        pieces = self.pieces()
        return pieces.stiffness[pieces.piece(delta)]

    def describe(self) -> dict:
        """Return the law's SI data (JSON-ready)."""
        return {'type': type(self).__name__, 'stiffness_n_per_m': self.stiffness,
                'backlash_m': self.backlash, 'smoothing_per_m': self.sigma}
