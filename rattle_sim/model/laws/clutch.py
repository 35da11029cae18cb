"""The multi-staged clutch damper (paper §3.2, Eqs. 5-21); the DMF spring is one too.

``T_C = T_S(d) + ½ H(d) tanh(sigma_c rate) + T_SPr(d) + c rate`` with
``d = delta - phi_Pr`` (Eq. 21):

* ``T_S`` the multi-staged stiffness torque of Eq. 12, stage ``i`` ending at
  ``phi_pi`` / ``-phi_ni`` (Table 1 gives stage ends, MODEL_NOTES §4); the last
  stage continues unless a stopper stage follows it;
* ``H(d)`` the local hysteresis loop width, stepping from H_1 to H_i across
  the transitions (MODEL_NOTES §3), so the loop is H_i wide in stage i;
* ``T_SPr`` the preload of Eq. 20: T_Pr1 above phi_Pr, T_Pr2 below;
* ``c`` the viscous damping of the coupling (MODEL_NOTES §7).
"""

from dataclasses import dataclass
from typing import ClassVar, Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.jit import jitable
from rattle_sim.model.laws.base import check_finite, check_nonnegative, check_positive
from rattle_sim.model.laws.base import PiecewiseLinear
from rattle_sim.model.laws.smoothing import saturating_tanh, smooth_step

__all__ = ['ClutchDamper', 'DEFAULT_SIGMA_CLUTCH', 'force_kernel', 'KIND', 'stage_parts']

#: Kernel kind of the clutch damper in a packed model.
KIND = 1

#: Default clutch smoothing factor sigma_c [1/rad and s/rad] (paper §3.2).
DEFAULT_SIGMA_CLUTCH = 1.0e3

#: Fixed part of the packed parameters:
#: [c, k1, H1, T_pr_pos, T_pr_neg, phi_pr, n_pos, n_neg, sigma], then (phi, dk, dH) per
#: transition, positive side first (phi as magnitudes).
HEADER = 9


@jitable(inline=True)
def stage_parts(d, p, i):
    """Return ``(T_S(d), H(d), T_SPr(d))`` of the packed clutch at ``p[i:]``.

    :param d: twist after the preload shift, delta - phi_Pr [rad]
    :param p: array holding the packed parameters (see :data:`HEADER`)
    :param i: index of the parameters' first entry (the damping) in ``p``
    :return: stiffness torque [N·m], loop width [N·m], preload torque [N·m]
    """
    sigma = p[i + 8]
    n_pos = int(p[i + 6])
    n_neg = int(p[i + 7])
    stiff = p[i + 1] * d
    width = p[i + 2]
    j = i + HEADER
    for _ in range(n_pos):
        x = d - p[j]
        up = smooth_step(sigma * x)
        stiff += p[j + 1] * x * up
        width += p[j + 2] * up
        j += 3
    for _ in range(n_neg):
        x = d + p[j]
        down = smooth_step(-sigma * x)
        stiff += p[j + 1] * x * down
        width += p[j + 2] * down
        j += 3
    preload = 0.0
    pos = p[i + 3]
    neg = p[i + 4]
    if pos != 0.0 or neg != 0.0:
        up = smooth_step(sigma * d)
        preload = pos * up + neg * (1.0 - up)
    return stiff, width, preload


@jitable(inline=True)
def force_kernel(delta, rate, p, i):
    """Return the clutch damper torque T_C (Eq. 21) plus its viscous damping [N·m].

    :param delta: clutch twist delta_1 [rad]
    :param rate: twist rate [rad/s]
    :param p: array holding the packed parameters
    :param i: index of the parameters' first entry (the damping) in ``p``
    """
    stiff, width, preload = stage_parts(delta - p[i + 5], p, i)
    return stiff + 0.5 * width * saturating_tanh(p[i + 8] * rate) + preload + p[i] * rate


def _parts(delta, packed):
    return stage_parts(delta - packed[5], packed, 0)


_vector_parts = np.vectorize(_parts, excluded={1}, otypes=[float, float, float])
_vector_force = np.vectorize(force_kernel, excluded={2, 3}, otypes=[float])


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

    KIND: ClassVar[int] = KIND
    #: Angular coupling: displacement in rad, torque in N·m.
    translational: ClassVar[bool] = False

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
            object.__setattr__(self, name, tuple(check_finite(f'{name}[{i}]', v)
                                                 for i, v in enumerate(getattr(self, name))))
        n = len(self.stiffness)
        if n < 1:
            raise ParameterError('stiffness', self.stiffness, 'needs at least one stage')
        for name in ('hysteresis', 'positive_angles', 'negative_angles'):
            if len(getattr(self, name)) != n:
                raise ParameterError(name, getattr(self, name),
                                     f'needs one value per stage ({n})')
        for i, k in enumerate(self.stiffness):
            check_nonnegative(f'stiffness[{i}]', k)
        for i, h in enumerate(self.hysteresis):
            check_nonnegative(f'hysteresis[{i}]', h)
        for side in ('positive_angles', 'negative_angles'):
            angles = getattr(self, side)
            for i, a in enumerate(angles):
                check_nonnegative(f'{side}[{i}]', a)
                if i and a < angles[i - 1]:
                    raise ParameterError(f'{side}[{i}]', a,
                                         f'transition angles must not decrease: stage {i + 1} '
                                         f'ends before stage {i}')
        for name in ('preload_positive', 'preload_negative', 'preload_angle'):
            object.__setattr__(self, name, check_finite(name, getattr(self, name)))
        object.__setattr__(self, 'sigma', check_positive('sigma', self.sigma))
        stops = (self.stopper_positive, self.stopper_negative)
        if self.stopper_stiffness is None:
            if any(s is not None for s in stops):
                raise ParameterError('stopper_stiffness', None,
                                     'required when a stopper angle is given')
            return
        object.__setattr__(self, 'stopper_stiffness',
                           check_nonnegative('stopper_stiffness', self.stopper_stiffness))
        for name, angles in (('stopper_positive', self.positive_angles),
                             ('stopper_negative', self.negative_angles)):
            value = getattr(self, name)
            if value is None:
                continue
            value = check_nonnegative(name, value)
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

        :param side: ``'positive'`` or ``'negative'``; phi is a magnitude
        """
        angles = self.positive_angles if side == 'positive' else self.negative_angles
        k, h = self.stiffness, self.hysteresis
        result = [(angles[i], k[i + 1] - k[i], h[i + 1] - h[i]) for i in range(self.n_stages - 1)]
        stop = self.stopper_positive if side == 'positive' else self.stopper_negative
        if stop is not None:
            result.append((stop, self.stopper_stiffness - k[-1], 0.0))
        return result

    def parameters(self, damping: float = 0.0) -> np.ndarray:
        """Return the packed parameters read by :func:`force_kernel`.

        :param damping: viscous damping c [N·m·s/rad]
        """
        pos = self.transitions('positive')
        neg = self.transitions('negative')
        header = [damping, self.stiffness[0], self.hysteresis[0], self.preload_positive,
                  self.preload_negative, self.preload_angle, len(pos), len(neg), self.sigma]
        body = [v for t in pos for v in t] + [v for t in neg for v in t]
        return np.array(header + body, dtype=float)

    def force(self, delta, rate, damping: float = 0.0):
        """Return the smoothed torque T_C(delta, rate) + c rate of Eq. 21 [N·m].

        :param delta: twist delta_1 [rad] (scalar or array)
        :param rate: twist rate [rad/s] (scalar or array)
        :param damping: viscous damping c [N·m·s/rad]
        """
        return _vector_force(delta, rate, self.parameters(damping), 0)

    def torque(self, delta, rate):
        """Return the clutch torque T_C(delta, rate) of Eq. 21 without viscous damping [N·m]."""
        return self.force(delta, rate)

    def stiffness_torque(self, delta):
        """Return T_S(delta - phi_Pr) of Eq. 12 alone [N·m]."""
        return _vector_parts(delta, self.parameters())[0]

    def hysteresis_width(self, delta):
        """Return the local loop width H(delta - phi_Pr) [N·m] (MODEL_NOTES §3)."""
        return _vector_parts(delta, self.parameters())[1]

    def preload_torque(self, delta):
        """Return T_SPr(delta - phi_Pr) of Eq. 20 [N·m]."""
        return _vector_parts(delta, self.parameters())[2]

    def elastic(self, delta):
        """Return the rate-independent part T_S + T_SPr [N·m] (the loop's centre line)."""
        stiff, _, preload = _vector_parts(delta, self.parameters())
        return stiff + preload

    def pieces(self) -> PiecewiseLinear:
        """Return the law's non-smooth limit (sigma_c -> inf): stages, preload step, ½H."""
        events = []
        for phi, dk, dh in self.transitions('positive'):
            events.append((phi, dk, 0.0, 0.5 * dh))
        for phi, dk, dh in self.transitions('negative'):
            events.append((-phi, -dk, 0.0, -0.5 * dh))
        if self.preload_positive != self.preload_negative:
            events.append((0.0, 0.0, self.preload_positive - self.preload_negative, 0.0))
        centred = PiecewiseLinear.from_slopes(self.stiffness[0], events,
                                              origin_offset=self.preload_negative,
                                              origin_friction=0.5 * self.hysteresis[0])
        return centred.shifted(self.preload_angle)

    def stage_stiffness(self, delta: float) -> float:
        """Return the stiffness of the stage (or stopper) that ``delta`` lies in [N·m/rad].

        The exact piecewise slope, used to linearise at an operating point and to
        resolve the damping (MODEL_NOTES §7).

        :param delta: twist delta_1 [rad]
        """
        pieces = self.pieces()
        return pieces.stiffness[pieces.piece(delta)]

    def describe(self) -> dict:
        """Return the law's SI data (JSON-ready)."""
        return {
            'type': type(self).__name__,
            'stiffness_n_m_per_rad': list(self.stiffness),
            'hysteresis_n_m': list(self.hysteresis),
            'positive_angles_rad': list(self.positive_angles),
            'negative_angles_rad': list(self.negative_angles),
            'preload_positive_n_m': self.preload_positive,
            'preload_negative_n_m': self.preload_negative,
            'preload_angle_rad': self.preload_angle,
            'stopper_stiffness_n_m_per_rad': self.stopper_stiffness,
            'stopper_positive_rad': self.stopper_positive,
            'stopper_negative_rad': self.stopper_negative,
            'smoothing': self.sigma}
