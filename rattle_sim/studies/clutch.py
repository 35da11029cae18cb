"""The staged damper of a preset as the design guidelines read it, in the preset's units.

The guidelines and the design check reason about a clutch characteristic in
degrees and kgf·m, as the preset writes it: its stage ends on each side, its
transitions (where the stiffness or hysteresis changes), the preload angle,
the stopper, and whether the two sides mirror each other.  Twist angles here
are the physical twist delta_1 [deg]; the preset's angles are relative to the
preload angle phi_Pr (Eq. 21) and are shifted by it.
"""

from dataclasses import dataclass
import math
from typing import List, Mapping, Optional, Tuple

__all__ = ['ClutchFacts', 'SYMMETRY_TOLERANCE_DEG', 'clutch_facts']

#: Two stage ends closer than this count as mirror images [deg].
SYMMETRY_TOLERANCE_DEG = 0.05


@dataclass(frozen=True)
class ClutchFacts:
    """A staged damper's characteristic, in degrees and kgf·m.

    :param key: where it sits in the preset (``clutch`` or ``dmf_spring``)
    :param stiffness: stage stiffnesses [kgf·m/deg]
    :param hysteresis: stage hysteresis widths [kgf·m]
    :param positive_ends: drive-side stage ends [deg], > 0
    :param negative_ends: coast-side stage ends [deg], < 0
    :param preload_angle: phi_Pr [deg]
    :param preload: ``(T_Pr1, T_Pr2)`` [kgf·m]
    :param stopper_negative: where the coast stopper begins [deg] (< 0), or None
    :param stopper_positive: where a drive-side stopper begins [deg], or None
    """

    key: str
    stiffness: tuple
    hysteresis: tuple
    positive_ends: tuple
    negative_ends: tuple
    preload_angle: float
    preload: tuple
    stopper_negative: Optional[float]
    stopper_positive: Optional[float]

    @property
    def has_preload(self) -> bool:
        """Return True if a preload acts (either preload torque non-zero)."""
        return any(abs(p) > 0.0 for p in self.preload)

    def transitions(self) -> List[Tuple[float, str]]:
        """Return ``(twist [deg], what)`` of every transition (not the stopper), in order.

        A transition is a stage end where the next stage begins (the last stage's end
        is not one: the stage continues), and the preload angle when a preload acts.
        """
        result = []
        for side, ends in (('drive', self.positive_ends), ('coast', self.negative_ends)):
            for i, end in enumerate(ends[:-1]):
                if self.stiffness[i + 1] != self.stiffness[i] or \
                        self.hysteresis[i + 1] != self.hysteresis[i]:
                    result.append((end + self.preload_angle,
                                   f'{side}-side stage {i + 1}/{i + 2} transition'))
        if self.has_preload:
            result.append((self.preload_angle, 'preload transition'))
        return sorted(set(result))

    def transitions_within(self, lo_deg: float, hi_deg: float) -> List[Tuple[float, str]]:
        """Return the transitions inside the twist range ``[lo_deg, hi_deg]``."""
        return [(a, what) for a, what in self.transitions() if lo_deg <= a <= hi_deg]

    def asymmetry(self) -> Optional[str]:
        """Return why the characteristic is not symmetric, or None if it is."""
        reasons = []
        mirrored = [-a for a in self.negative_ends]
        if len(mirrored) != len(self.positive_ends) or any(
                abs(p - n) > SYMMETRY_TOLERANCE_DEG for p, n in zip(self.positive_ends,
                                                                    mirrored)):
            reasons.append(f'drive-side stages end at {_degrees(self.positive_ends)}, '
                           f'coast-side at {_degrees(self.negative_ends)}')
        if self.has_preload and self.preload[0] != -self.preload[1]:
            reasons.append(f'preload {self.preload[0]:g} / {self.preload[1]:g} kgf m')
        stops = (self.stopper_positive, self.stopper_negative)
        if (stops[0] is None) != (stops[1] is None) or (
                None not in stops and abs(stops[0] + stops[1]) > SYMMETRY_TOLERANCE_DEG):
            reasons.append(f'stopper at {_stop(stops[0])} drive side, {_stop(stops[1])} '
                           f'coast side (in coast)')
        return '; '.join(reasons) or None

    def stage_at(self, twist_deg: float) -> int:
        """Return the 0-based stage that ``twist_deg`` lies in (the last one past its end)."""
        d = twist_deg - self.preload_angle
        ends = self.positive_ends if d >= 0.0 else [-a for a in self.negative_ends]
        for i, end in enumerate(ends):
            if abs(d) <= end:
                return i
        return len(ends) - 1


def _degrees(values) -> str:
    return '[' + ', '.join(f'{v:g}' for v in values) + '] deg'


def _stop(value: Optional[float]) -> str:
    return 'none' if value is None else f'{value:g} deg'


def _number(data: Mapping, key: str, default: float = 0.0) -> float:
    value = data.get(key, default) if isinstance(data, Mapping) else default
    try:
        value = float(value)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


def clutch_facts(data: Mapping) -> ClutchFacts:
    """Return the staged damper of merged preset ``data`` (already validated as a preset).

    :param data: merged preset data (``Preset.data``)
    """
    key = 'dmf_spring' if data.get('flywheel') == 'dual_mass' else 'clutch'
    block = data[key]
    preload = block.get('preload') or {}
    stopper = data.get('coast_stopper') or {}
    negative = stopper.get('negative_angle_deg')
    positive = stopper.get('positive_angle_deg')
    if stopper.get('stiffness_kgfm_per_deg') is None:
        negative = positive = None
    return ClutchFacts(
        key, tuple(float(k) for k in block['stiffness_kgfm_per_deg']),
        tuple(float(h) for h in block['hysteresis_kgfm']),
        tuple(float(a) for a in block['positive_angles_deg']),
        tuple(float(a) for a in block['negative_angles_deg']),
        _number(preload, 'angle_deg'),
        (_number(preload, 'positive_kgfm'), _number(preload, 'negative_kgfm')),
        None if negative is None else float(negative),
        None if positive is None else float(positive))
