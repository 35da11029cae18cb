"""Coupling laws: multi-staged clutch damper, gear mesh with backlash, linear shaft.

Each law is a frozen dataclass in SI units, validated once on construction.
The force itself is evaluated by the pure kernels of :mod:`rattle_sim.solve.kernels`
on the packed form returned by :meth:`pack`, so that Python, numpy and the
compiled integrator all share one definition.
"""

from dataclasses import dataclass
import math
from typing import Sequence, Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.solve import kernels

#: Default clutch smoothing factor sigma_c [1/rad and s/rad] (paper §3.2).
DEFAULT_SIGMA_CLUTCH = 1.0e3

#: Default gear-mesh smoothing factor sigma_g [1/m] (paper §3.3).
DEFAULT_SIGMA_MESH = 1.0e10


def _check_finite(field: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(field, value, 'must be finite')
    return value


def _check_nonnegative(field: str, value: float) -> float:
    value = _check_finite(field, value)
    if value < 0.0:
        raise ParameterError(field, value, 'must not be negative')
    return value


def _check_positive(field: str, value: float) -> float:
    value = _check_finite(field, value)
    if value <= 0.0:
        raise ParameterError(field, value, 'must be positive')
    return value


def _tuple(values: Sequence[float]) -> tuple:
    return tuple(float(v) for v in values)


_clutch_torque = np.vectorize(kernels.clutch_torque, excluded={2}, otypes=[float])
_clutch_stiffness = np.vectorize(kernels.clutch_stiffness_torque, excluded={1}, otypes=[float])
_clutch_width = np.vectorize(kernels.clutch_hysteresis_width, excluded={1}, otypes=[float])
_clutch_preload = np.vectorize(kernels.clutch_preload_torque, excluded={1}, otypes=[float])
_mesh_force = np.vectorize(kernels.mesh_force, otypes=[float])


@dataclass(frozen=True)
class ClutchDamper:
    """Multi-staged clutch damper with asymmetric transitions (paper §3.2).

    Stage ``i`` (1-based) has stiffness ``stiffness[i-1]`` and hysteresis loop
    width ``hysteresis[i-1]``.  ``positive_angles[i-1]`` and
    ``negative_angles[i-1]`` are where stage ``i`` ends on each side (Table 1
    convention, MODEL_NOTES §4), as magnitudes.  The last stage continues past
    its end unless a stopper is given; equal consecutive angles make a
    zero-width stage.

    :param stiffness: stage stiffnesses k_C1..k_CN [N·m/rad]
    :param hysteresis: stage hysteresis widths H_1..H_N [N·m]
    :param positive_angles: stage ends on the positive side phi_p1..phi_pN [rad]
    :param negative_angles: stage ends on the negative side phi_n1..phi_nN [rad], > 0
    :param preload_positive: preload T_Pr1 for delta > phi_Pr [N·m] (Eq. 20)
    :param preload_negative: preload T_Pr2 for delta < phi_Pr [N·m] (Eq. 20)
    :param preload_angle: preload transition angle phi_Pr [rad]
    :param stopper_stiffness: stiffness of the stopper stage [N·m/rad], or None
    :param stopper_positive: where the positive stopper begins [rad], or None
    :param stopper_negative: where the negative stopper begins (magnitude) [rad], or None
    :param sigma: smoothing factor sigma_c [1/rad, s/rad]
    """

    stiffness: tuple
    hysteresis: tuple
    positive_angles: tuple
    negative_angles: tuple
    preload_positive: float = 0.0
    preload_negative: float = 0.0
    preload_angle: float = 0.0
    stopper_stiffness: Union[float, None] = None
    stopper_positive: Union[float, None] = None
    stopper_negative: Union[float, None] = None
    sigma: float = DEFAULT_SIGMA_CLUTCH

    def __post_init__(self) -> None:
        """Validate every field; raise ParameterError naming the first bad one."""
        for name in ('stiffness', 'hysteresis', 'positive_angles', 'negative_angles'):
            object.__setattr__(self, name, _tuple(getattr(self, name)))
        n = len(self.stiffness)
        if n < 1:
            raise ParameterError('stiffness', self.stiffness, 'needs at least one stage')
        for name in ('hysteresis', 'positive_angles', 'negative_angles'):
            if len(getattr(self, name)) != n:
                raise ParameterError(name, getattr(self, name),
                                     f'needs one value per stage ({n})')
        for i, k in enumerate(self.stiffness):
            _check_nonnegative(f'stiffness[{i}]', k)
        for i, h in enumerate(self.hysteresis):
            _check_nonnegative(f'hysteresis[{i}]', h)
        for side in ('positive_angles', 'negative_angles'):
            angles = getattr(self, side)
            for i, a in enumerate(angles):
                _check_nonnegative(f'{side}[{i}]', a)
                if i and a < angles[i - 1]:
                    raise ParameterError(f'{side}[{i}]', a,
                                         f'transition angles must not decrease: stage {i + 1} '
                                         f'ends before stage {i}')
        for name in ('preload_positive', 'preload_negative', 'preload_angle'):
            object.__setattr__(self, name, _check_finite(name, getattr(self, name)))
        object.__setattr__(self, 'sigma', _check_positive('sigma', self.sigma))
        stops = (self.stopper_positive, self.stopper_negative)
        if self.stopper_stiffness is None:
            if any(s is not None for s in stops):
                raise ParameterError('stopper_stiffness', None,
                                     'required when a stopper angle is given')
            return
        object.__setattr__(self, 'stopper_stiffness',
                           _check_nonnegative('stopper_stiffness', self.stopper_stiffness))
        for name, angles in (('stopper_positive', self.positive_angles),
                             ('stopper_negative', self.negative_angles)):
            value = getattr(self, name)
            if value is None:
                continue
            value = _check_nonnegative(name, value)
            last_transition = angles[-2] if n > 1 else 0.0
            if value < last_transition:
                raise ParameterError(name, value,
                                     f'the stopper must begin after the last transition '
                                     f'({last_transition!r})')
            object.__setattr__(self, name, value)

    @property
    def n_stages(self) -> int:
        """Return the number of stiffness stages N (the stopper not counted)."""
        return len(self.stiffness)

    def transitions(self, side: str) -> list:
        """Return the transitions of one side as ``(phi [rad], dk [N·m/rad], dH [N·m])``.

        :param side: ``'positive'`` or ``'negative'``
        """
        angles = self.positive_angles if side == 'positive' else self.negative_angles
        k, h = self.stiffness, self.hysteresis
        result = [(angles[i], k[i + 1] - k[i], h[i + 1] - h[i]) for i in range(self.n_stages - 1)]
        stop = self.stopper_positive if side == 'positive' else self.stopper_negative
        if stop is not None:
            result.append((stop, self.stopper_stiffness - k[-1], 0.0))
        return result

    def pack(self) -> np.ndarray:
        """Return the packed clutch table used by the kernels."""
        pos = self.transitions('positive')
        neg = self.transitions('negative')
        header = [self.stiffness[0], self.hysteresis[0], self.preload_positive,
                  self.preload_negative, self.preload_angle, len(pos), len(neg), self.sigma]
        body = [v for t in pos for v in t] + [v for t in neg for v in t]
        return np.array(header + body, dtype=float)

    def torque(self, delta, rate):
        """Return the clutch torque T_C(delta, rate) of Eq. 21 [N·m].

        :param delta: twist delta_1 [rad] (scalar or array)
        :param rate: twist rate [rad/s] (scalar or array)
        """
        return _clutch_torque(delta, rate, self.pack())

    def stiffness_torque(self, delta):
        """Return T_S(delta - phi_Pr) of Eq. 12 alone [N·m]."""
        return _clutch_stiffness(np.asarray(delta, dtype=float) - self.preload_angle, self.pack())

    def hysteresis_width(self, delta):
        """Return the local loop width H(delta - phi_Pr) [N·m] (MODEL_NOTES §3)."""
        return _clutch_width(np.asarray(delta, dtype=float) - self.preload_angle, self.pack())

    def preload_torque(self, delta):
        """Return T_SPr(delta - phi_Pr) of Eq. 20 [N·m]."""
        return _clutch_preload(np.asarray(delta, dtype=float) - self.preload_angle, self.pack())

    def elastic_torque(self, delta):
        """Return the rate-independent part T_S + T_SPr [N·m] (the loop's centre line)."""
        return self.stiffness_torque(delta) + self.preload_torque(delta)

    def stage_stiffness(self, delta: float) -> float:
        """Return the stiffness of the stage (or stopper) that ``delta`` lies in [N·m/rad].

        This is the exact piecewise slope, used to linearise at an operating point.

        :param delta: twist delta_1 [rad]
        """
        d = float(delta) - self.preload_angle
        k = self.stiffness[0]
        for phi, dk, _ in self.transitions('positive'):
            if d > phi:
                k += dk
        for phi, dk, _ in self.transitions('negative'):
            if d < -phi:
                k += dk
        return k


@dataclass(frozen=True)
class GearMesh:
    """Gear mesh with backlash, along the line of action.

    :param stiffness: mesh stiffness k_g [N/m]
    :param backlash: total backlash b [m]
    :param sigma: smoothing factor sigma_g [1/m]
    """

    stiffness: float
    backlash: float
    sigma: float = DEFAULT_SIGMA_MESH

    def __post_init__(self) -> None:
        """Validate the fields."""
        object.__setattr__(self, 'stiffness', _check_positive('stiffness', self.stiffness))
        object.__setattr__(self, 'backlash', _check_nonnegative('backlash', self.backlash))
        object.__setattr__(self, 'sigma', _check_positive('sigma', self.sigma))

    def force(self, delta, rate, damping: float = 0.0):
        """Return the mesh force [N]; damping acts only in contact.

        :param delta: relative mesh displacement [m]
        :param rate: its rate [m/s]
        :param damping: mesh damping c_g [N·s/m]
        """
        return _mesh_force(delta, rate, self.stiffness, damping, 0.5 * self.backlash, self.sigma)

    def stage_stiffness(self, delta: float) -> float:
        """Return k_g in contact and 0 inside the backlash [N/m]."""
        return self.stiffness if abs(delta) > 0.5 * self.backlash else 0.0


@dataclass(frozen=True)
class LinearShaft:
    """Linear torsional shaft.

    :param stiffness: torsional stiffness [N·m/rad]
    """

    stiffness: float

    def __post_init__(self) -> None:
        """Validate the stiffness."""
        object.__setattr__(self, 'stiffness', _check_positive('stiffness', self.stiffness))

    def stage_stiffness(self, delta: float) -> float:
        """Return the constant stiffness [N·m/rad]."""
        return self.stiffness


CouplingLaw = Union[ClutchDamper, GearMesh, LinearShaft]
