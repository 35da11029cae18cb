"""Rattle metrics on sampled traces: P-P acceleration, impact type, contact statistics.

Definitions follow MODEL_NOTES §9.  A gear pair is *in contact* on the drive
flank while ``delta > b/2`` and on the coast flank while ``delta < -b/2``:

* ``no-impact``: it never leaves contact;
* ``single-sided``: it leaves contact but touches only one flank;
* ``double-sided``: it touches both flanks.
"""

from dataclasses import asdict, dataclass

import numpy as np

NO_IMPACT = 'no-impact'
SINGLE_SIDED = 'single-sided'
DOUBLE_SIDED = 'double-sided'

#: Impact types from the mildest to the most severe.
IMPACT_TYPES = (NO_IMPACT, SINGLE_SIDED, DOUBLE_SIDED)


def peak_to_peak(values: np.ndarray) -> float:
    """Return max - min of ``values`` (0 for an empty array)."""
    values = np.asarray(values)
    return float(values.max() - values.min()) if values.size else 0.0


def contact_side(delta: np.ndarray, half_backlash: float) -> np.ndarray:
    """Return +1 on the drive flank, -1 on the coast flank and 0 in the gap, per sample.

    :param delta: relative mesh displacement [m]
    :param half_backlash: b/2 [m]
    """
    delta = np.asarray(delta, dtype=float)
    return (delta > half_backlash).astype(np.int8) - (delta < -half_backlash).astype(np.int8)


def worst_impact(*impacts: str) -> str:
    """Return the most severe of the given impact types."""
    return max(impacts, key=IMPACT_TYPES.index)


def impact_type(touches_drive: bool, touches_coast: bool, leaves_contact: bool) -> str:
    """Return the impact type from what a trace did (MODEL_NOTES §9).

    :param touches_drive: some sample lies on the drive flank
    :param touches_coast: some sample lies on the coast flank
    :param leaves_contact: some sample lies inside the backlash
    """
    if touches_drive and touches_coast:
        return DOUBLE_SIDED
    if not leaves_contact:
        return NO_IMPACT
    return SINGLE_SIDED


def _impact_of_sides(side: np.ndarray) -> str:
    return impact_type(bool(np.any(side > 0)), bool(np.any(side < 0)), bool(np.any(side == 0)))


def _entries(side: np.ndarray) -> int:
    return int(np.count_nonzero((side[1:] != 0) & (side[:-1] == 0)))


def classify_impact(delta: np.ndarray, half_backlash: float) -> str:
    """Return the impact type of a relative-displacement trace (MODEL_NOTES §9).

    :param delta: relative mesh displacement [m]
    :param half_backlash: b/2 [m]
    """
    return _impact_of_sides(contact_side(delta, half_backlash))


def count_impacts(delta: np.ndarray, half_backlash: float) -> int:
    """Return the number of impacts: entries into contact from the gap, on either flank."""
    return _entries(contact_side(delta, half_backlash))


@dataclass(frozen=True)
class GearMetrics:
    """Rattle metrics of one gear pair over a window.

    :param pp_acceleration_m_s2: peak-to-peak relative mesh acceleration [m/s²]
    :param impact: impact type
    :param out_of_contact_fraction: fraction of the window spent in the backlash
    :param impacts_per_cycle: impacts per firing cycle
    :param displacement_min_m: smallest relative displacement [m]
    :param displacement_max_m: largest relative displacement [m]
    """

    pp_acceleration_m_s2: float
    impact: str
    out_of_contact_fraction: float
    impacts_per_cycle: float
    displacement_min_m: float
    displacement_max_m: float

    def to_dict(self) -> dict:
        """Return a JSON-ready dict."""
        return asdict(self)


def gear_metrics(delta: np.ndarray, accel: np.ndarray, half_backlash: float,
                 n_cycles: float) -> GearMetrics:
    """Return the metrics of one gear pair from its sampled traces.

    :param delta: relative mesh displacement [m]
    :param accel: relative mesh acceleration from the equations of motion [m/s²]
    :param half_backlash: b/2 [m]
    :param n_cycles: number of firing cycles the window spans
    """
    side = contact_side(delta, half_backlash)  # computed once for every contact statistic
    return GearMetrics(
        pp_acceleration_m_s2=peak_to_peak(accel),
        impact=_impact_of_sides(side),
        out_of_contact_fraction=float(np.mean(side == 0)) if side.size else 0.0,
        impacts_per_cycle=_entries(side) / n_cycles if n_cycles > 0 else 0.0,
        displacement_min_m=float(np.min(delta)) if np.size(delta) else 0.0,
        displacement_max_m=float(np.max(delta)) if np.size(delta) else 0.0)


def format_pp(value) -> str:
    """Return a P-P value [m/s²] for tables: 4 significant digits, no exponent ('—' if None)."""
    if value is None:
        return '—'
    return f'{value:.0f}' if abs(value) >= 1e4 else f'{value:.4g}'


def relative_change(new: float, old: float) -> float:
    """Return |new - old| / max(|new|, |old|), or 0 when both are zero."""
    scale = max(abs(new), abs(old))
    return abs(new - old) / scale if scale > 0.0 else 0.0
