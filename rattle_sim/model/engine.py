"""Engine torque (Eq. 29), coast effective torque (Eqs. 30-31) and drag torques.

A :class:`TorqueProfile` is a mean torque plus harmonics of the firing
frequency.  Harmonics are handled as complex phasors ``T_pi exp(j phi_pi)``, so
that differences (coast, Eq. 31) and blends (throttle) are exact.
"""

from dataclasses import dataclass
import math
from typing import Mapping, Sequence

import numpy as np

from rattle_sim.errors import ParameterError


def firing_frequency(speed_rpm: float, *, cylinders: int = 4, strokes: int = 4) -> float:
    """Return the firing angular frequency Omega_p [rad/s].

    A 4-cylinder 4-stroke engine fires twice per revolution: 60 Hz at 1800 rpm.

    :param speed_rpm: engine speed [rev/min]
    :param cylinders: number of cylinders
    :param strokes: strokes per cycle (4 or 2)
    """
    firings_per_rev = cylinders * 2.0 / strokes
    return 2.0 * math.pi * firings_per_rev * speed_rpm / 60.0


@dataclass(frozen=True)
class TorqueProfile:
    """Mean torque plus harmonics of the firing frequency (Eq. 29).

    :param mean: mean torque T_M [N·m]
    :param amplitudes: harmonic amplitudes T_p1..T_pn [N·m]
    :param phases: harmonic phases phi_p1..phi_pn [rad]
    """

    mean: float
    amplitudes: tuple
    phases: tuple

    def __post_init__(self) -> None:
        """Validate: finite values, non-negative amplitudes, equal lengths."""
        object.__setattr__(self, 'amplitudes', tuple(float(a) for a in self.amplitudes))
        object.__setattr__(self, 'phases', tuple(float(p) for p in self.phases))
        if not math.isfinite(self.mean):
            raise ParameterError('mean', self.mean, 'must be finite')
        if len(self.amplitudes) != len(self.phases):
            raise ParameterError('phases', self.phases,
                                 f'needs one phase per amplitude ({len(self.amplitudes)})')
        for i, (a, p) in enumerate(zip(self.amplitudes, self.phases)):
            if not math.isfinite(a) or a < 0.0:
                raise ParameterError(f'amplitudes[{i}]', a, 'must be finite and >= 0')
            if not math.isfinite(p):
                raise ParameterError(f'phases[{i}]', p, 'must be finite')

    @classmethod
    def from_phasors(cls, mean: float, phasors: Sequence[complex]) -> 'TorqueProfile':
        """Build a profile from complex harmonic phasors T_pi exp(j phi_pi)."""
        phasors = np.asarray(phasors, dtype=complex)
        return cls(float(mean), tuple(np.abs(phasors)), tuple(np.angle(phasors)))

    @property
    def phasors(self) -> np.ndarray:
        """Return the complex harmonic phasors, shape (n,)."""
        return np.asarray(self.amplitudes) * np.exp(1j * np.asarray(self.phases))

    @property
    def n_harmonics(self) -> int:
        """Return the number of harmonics n."""
        return len(self.amplitudes)

    def padded(self, n: int) -> 'TorqueProfile':
        """Return the profile with zero harmonics appended up to ``n``."""
        extra = max(0, n - self.n_harmonics)
        return TorqueProfile(self.mean, self.amplitudes + (0.0,) * extra,
                             self.phases + (0.0,) * extra)

    def torque(self, t, omega: float):
        """Return T_E(t) = T_M + sum T_pi cos(i Omega t + phi_pi) [N·m].

        :param t: time [s], scalar or array
        :param omega: firing angular frequency Omega_p [rad/s]
        """
        t = np.asarray(t, dtype=float)
        total = np.full_like(t, self.mean)
        for i, (a, p) in enumerate(zip(self.amplitudes, self.phases), start=1):
            total = total + a * np.cos(i * omega * t + p)
        return total

    def excitation(self, omega: float) -> np.ndarray:
        """Return the packed excitation array used by the kernels."""
        z = self.phasors
        return np.concatenate(([self.mean, omega, len(z)], z.real, z.imag))


def difference(later: TorqueProfile, earlier: TorqueProfile) -> TorqueProfile:
    """Return the effective profile, later minus earlier, phasor by phasor (Eq. 31).

    :param later: the profile after the change, e.g. idle at 700 rpm
    :param earlier: the profile before it, e.g. WOT at 3000 rpm
    """
    n = max(later.n_harmonics, earlier.n_harmonics)
    a, b = later.padded(n), earlier.padded(n)
    return TorqueProfile.from_phasors(a.mean - b.mean, a.phasors - b.phasors)


def blend(first: TorqueProfile, second: TorqueProfile, weight: float) -> TorqueProfile:
    """Return ``weight * first + (1 - weight) * second``, phasor by phasor.

    :param first: profile at weight 1
    :param second: profile at weight 0
    :param weight: blend weight in [0, 1]
    """
    n = max(first.n_harmonics, second.n_harmonics)
    a, b = first.padded(n), second.padded(n)
    return TorqueProfile.from_phasors(weight * a.mean + (1.0 - weight) * b.mean,
                                      weight * a.phasors + (1.0 - weight) * b.phasors)


def _interpolate(table: Mapping[float, object], speed_rpm: float, combine):
    speeds = sorted(table)
    if speed_rpm <= speeds[0]:
        return table[speeds[0]]
    if speed_rpm >= speeds[-1]:
        return table[speeds[-1]]
    hi = next(i for i, s in enumerate(speeds) if s >= speed_rpm)
    lo_speed, hi_speed = speeds[hi - 1], speeds[hi]
    w = (speed_rpm - lo_speed) / (hi_speed - lo_speed)
    return combine(table[hi_speed], table[lo_speed], w)


@dataclass(frozen=True)
class EngineMap:
    """Engine torque tables by speed: WOT (Table 2) and the idle profile for coast.

    :param wot: WOT profiles by engine speed [rpm] (Table 2)
    :param idle: the idle profile that follows a tip-out (700 rpm, Table 5)
    :param coast_reference: profiles by speed used on the "before" side of Eq. 31
        (Table 5: Table 2 plus a sixth harmonic)
    :param cylinders: number of cylinders
    :param strokes: strokes per cycle
    """

    wot: Mapping[float, TorqueProfile]
    idle: TorqueProfile
    coast_reference: Mapping[float, TorqueProfile]
    cylinders: int = 4
    strokes: int = 4

    @property
    def speed_range(self) -> tuple:
        """Return the (min, max) engine speed covered by the WOT table [rpm]."""
        return min(self.wot), max(self.wot)

    def omega(self, speed_rpm: float) -> float:
        """Return the firing angular frequency at ``speed_rpm`` [rad/s]."""
        return firing_frequency(speed_rpm, cylinders=self.cylinders, strokes=self.strokes)

    def wot_profile(self, speed_rpm: float) -> TorqueProfile:
        """Return the WOT profile at ``speed_rpm``, interpolated between table speeds."""
        return _interpolate(self.wot, speed_rpm, blend)

    def coast_profile(self, speed_rpm: float) -> TorqueProfile:
        """Return the coast effective profile T_Ec = T_E(idle) - T_E(speed) (Eqs. 30-31)."""
        reference = _interpolate(self.coast_reference, speed_rpm, blend)
        return difference(self.idle, reference)

    def profile(self, speed_rpm: float, throttle: float) -> TorqueProfile:
        """Return the profile at a throttle between coast (0) and WOT (1).

        Intermediate throttles blend the WOT and coast phasors linearly.
        """
        if throttle >= 1.0:
            return self.wot_profile(speed_rpm)
        if throttle <= 0.0:
            return self.coast_profile(speed_rpm)
        return blend(self.wot_profile(speed_rpm), self.coast_profile(speed_rpm), throttle)


@dataclass(frozen=True)
class DragTable:
    """Drag torque magnitudes by engine speed (Table 3), one entry per inertia.

    :param by_speed: ``{rpm: {inertia name: magnitude [N·m]}}``
    """

    by_speed: Mapping[float, Mapping[str, float]]

    def at(self, speed_rpm: float) -> dict:
        """Return the drag magnitudes at ``speed_rpm`` [N·m], interpolated and clamped."""
        def combine(hi, lo, w):
            return {name: w * hi[name] + (1.0 - w) * lo[name] for name in hi}
        return dict(_interpolate(self.by_speed, speed_rpm, combine))

    @property
    def speed_range(self) -> tuple:
        """Return the (min, max) engine speed covered by the table [rpm]."""
        return min(self.by_speed), max(self.by_speed)
