"""What every coupling law shares: its piecewise-linear structure and checked numbers.

A coupling law is a pure function ``f(delta, rate)`` of its relative
displacement and rate.  Each law owns (in its own module) its SI data, its
compiled force kernel (the smoothed law that the DOPRI5 engine integrates), its
stiffness at a deflection, and its non-smooth limit sigma -> infinity as a
:class:`PiecewiseLinear` structure, which the exact event-driven engine
propagates and the static operating point inverts.
"""

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from rattle_sim.errors import ParameterError

__all__ = ['check_finite', 'check_nonnegative', 'check_positive', 'PiecewiseLinear']


def check_finite(field: str, value: float) -> float:
    """Return ``value`` as a float; raise ParameterError unless it is finite."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(field, value, 'must be a number') from None
    if not math.isfinite(number):
        raise ParameterError(field, value, 'must be finite')
    return number


def check_nonnegative(field: str, value: float) -> float:
    """Return ``value`` as a float; raise ParameterError unless it is finite and >= 0."""
    number = check_finite(field, value)
    if number < 0.0:
        raise ParameterError(field, value, 'must not be negative')
    return number


def check_positive(field: str, value: float) -> float:
    """Return ``value`` as a float; raise ParameterError unless it is finite and > 0."""
    number = check_finite(field, value)
    if number <= 0.0:
        raise ParameterError(field, value, 'must be positive')
    return number


@dataclass(frozen=True)
class PiecewiseLinear:
    """The non-smooth limit of a coupling law: linear pieces between breakpoints.

    On piece ``p`` (``breakpoints[p-1] < delta < breakpoints[p]``; piece 0 is
    below the first breakpoint, piece ``m`` above the last)::

        f = stiffness[p] delta + offset[p] + gated[p] c rate + friction[p] sgn(rate)

    where ``c`` is the coupling's viscous damping and ``friction[p]`` the
    Coulomb friction level (half the hysteresis loop width, ½H): at ``rate = 0``
    the coupling sticks while the friction torque needed stays within it.
    The elastic part may jump at a breakpoint (a preload step).

    :param breakpoints: ascending breakpoints, shape (m,) [rad or m]
    :param stiffness: slope of each piece, shape (m+1,) [N·m/rad or N/m]
    :param offset: force at delta = 0 of each piece's line, shape (m+1,) [N·m or N]
    :param friction: Coulomb friction level ½H of each piece, shape (m+1,) [N·m or N]
    :param gated: whether the viscous damping acts on each piece (a mesh in
        contact), shape (m+1,)
    """

    breakpoints: tuple
    stiffness: tuple
    offset: tuple
    friction: tuple
    gated: tuple

    def __post_init__(self) -> None:
        """Check the shapes and the ordering."""
        m = len(self.breakpoints)
        for name in ('stiffness', 'offset', 'friction', 'gated'):
            if len(getattr(self, name)) != m + 1:
                msg = f'{name} needs {m + 1} entries (one per piece)'
                raise ParameterError(name, len(getattr(self, name)), msg)
        if any(b <= a for a, b in zip(self.breakpoints, self.breakpoints[1:])):
            raise ParameterError('breakpoints', self.breakpoints, 'must increase strictly')

    @classmethod
    def from_slopes(cls, origin_slope: float, events: Sequence[tuple], *,
                    origin_offset: float = 0.0, origin_friction: float = 0.0,
                    gate: Sequence[bool] = ()) -> 'PiecewiseLinear':
        """Build the structure from a slope at delta = 0 and changes at breakpoints.

        :param origin_slope: stiffness of the piece holding delta = 0-, i.e. just below
            zero where zero is a breakpoint [N·m/rad or N/m]
        :param events: ``(at, d_slope, d_jump, d_friction)`` per change: crossing
            ``at`` upwards adds ``d_slope`` to the slope, ``d_jump`` to the force
            (a step) and ``d_friction`` to the friction level; several events at
            one location merge
        :param origin_offset: that piece's force at delta = 0 [N·m or N]
        :param origin_friction: that piece's friction level [N·m or N]
        :param gate: gating per resulting piece (default: all gated)
        """
        merged = {}
        for at, d_slope, d_jump, d_friction in events:
            s, j, f = merged.get(float(at), (0.0, 0.0, 0.0))
            merged[float(at)] = (s + d_slope, j + d_jump, f + d_friction)
        points = sorted(merged)
        # The piece holding delta = 0-: below zero where zero is a breakpoint.
        home = int(np.searchsorted(points, 0.0, side='left'))
        m = len(points)
        slope = [0.0] * (m + 1)
        offset = [0.0] * (m + 1)
        friction = [0.0] * (m + 1)
        slope[home], offset[home], friction[home] = origin_slope, origin_offset, origin_friction
        for p in range(home + 1, m + 1):  # crossing points[p-1] upwards
            d_slope, d_jump, d_friction = merged[points[p - 1]]
            at = points[p - 1]
            slope[p] = slope[p - 1] + d_slope
            # continuity at ``at``, plus the jump: k_p at + o_p = k_(p-1) at + o_(p-1) + j
            offset[p] = offset[p - 1] - d_slope * at + d_jump
            friction[p] = friction[p - 1] + d_friction
        for p in range(home - 1, -1, -1):  # crossing points[p] downwards
            d_slope, d_jump, d_friction = merged[points[p]]
            at = points[p]
            slope[p] = slope[p + 1] - d_slope
            offset[p] = offset[p + 1] + d_slope * at - d_jump
            friction[p] = friction[p + 1] - d_friction
        gated = tuple(bool(g) for g in gate) if gate else (True,) * (m + 1)
        return cls(tuple(points), tuple(slope), tuple(offset), tuple(friction), gated)

    def shifted(self, by: float) -> 'PiecewiseLinear':
        """Return the structure of ``x -> f(x - by)``: the law moved by ``by`` [rad or m]."""
        return PiecewiseLinear(tuple(b + by for b in self.breakpoints), self.stiffness,
                               tuple(o - k * by for k, o in zip(self.stiffness, self.offset)),
                               self.friction, self.gated)

    @property
    def n_pieces(self) -> int:
        """Return the number of pieces (breakpoints + 1)."""
        return len(self.breakpoints) + 1

    def piece(self, delta: float) -> int:
        """Return the piece that ``delta`` lies in (a breakpoint belongs to the piece above)."""
        return int(np.searchsorted(self.breakpoints, float(delta), side='right'))

    def elastic(self, delta):
        """Return the rate-independent force k_p delta + o_p [N·m or N] (scalar or array)."""
        delta = np.asarray(delta, dtype=float)
        p = np.searchsorted(self.breakpoints, delta, side='right')
        return np.asarray(self.stiffness)[p] * delta + np.asarray(self.offset)[p]

    def deflection(self, force: float, *, field: str = 'force') -> float:
        """Return the deflection at which the elastic force equals ``force`` (zero rate).

        This inverts the centre line of the law: the static operating point of a
        coupling.  Where a piece of zero stiffness holds exactly ``force`` (a mesh
        inside its backlash at zero load), the deflection nearest zero within
        it is returned.

        :param force: the static force [N·m or N]
        :param field: the name used in the error message
        :raises ParameterError: if no deflection gives ``force`` (for example a law
            whose stiffness vanishes where the load needs it)
        """
        force = float(force)
        edges = (-math.inf,) + tuple(self.breakpoints) + (math.inf,)
        for p in range(self.n_pieces):
            lo, hi = edges[p], edges[p + 1]
            k, o = self.stiffness[p], self.offset[p]
            if k > 0.0:
                x = (force - o) / k
                if lo <= x <= hi:
                    return x
            elif k == 0.0 and o == force:
                return min(max(0.0, lo), hi)
        # The force may fall into a jump (a preload step): the deflection is the breakpoint.
        for p, at in enumerate(self.breakpoints):
            below = self.stiffness[p] * at + self.offset[p]
            above = self.stiffness[p + 1] * at + self.offset[p + 1]
            if min(below, above) <= force <= max(below, above):
                return at
        raise ParameterError(field, force, 'no deflection of this coupling carries this static '
                                           'load (its stiffness vanishes where the load needs it)')
