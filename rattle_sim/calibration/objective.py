"""The objective of a calibration: log-ratio residuals of P-P and impact-type penalties.

For every measured P-P (cell ``i``, gear pair ``p``) the residual is

    r_ip = sqrt(w_i) ln(P_ip,model / P_ip,measured),

the model's P-P taken raw, or after the cell's measurement band (the zero-phase
low-pass of :func:`rattle_sim.solve.trace.band_limited`).  A log ratio weighs a
factor of two the same on a 1 m/s^2 cell as on a 10^4 m/s^2 one.

Impact types are **large penalties**, not hard constraints, made usable for a
gradient method: the impact type is a piecewise-constant function of the
parameters (its gradient is zero), so the penalty is taken from *contact margins*
instead, which vary continuously with the motion.  From a gear pair's extreme
relative displacements δ_min, δ_max over the steady-state windows and its half
backlash h (all in units of the backlash b = 2h):

* ``drive = (δ_max - h) / b``: positive where the pair touches its drive flank;
* ``coast = (-h - δ_min) / b``: positive where it touches its coast flank;
* ``leave = min(h - δ_min, δ_max + h) / b``: positive where it leaves contact.

A pair is double-sided where ``min(drive, coast) > 0``, no-impact where
``leave <= 0``, single-sided otherwise, as the trace classifies it.  A cell's
violation ``v`` (in backlashes, zero where the type is met with the margin ``m``):

* ``no-impact``: the sum over both pairs of ``max(0, leave)`` (no margin: a lightly
  loaded pair rests a thousandth of a backlash inside its flank);
* ``single-sided``: the sum over both pairs of ``max(0, min(drive, coast) + m)``,
  plus ``max(0, m - max(leave))`` (some pair must leave contact);
* ``double-sided``: ``max(0, m - max over the pairs of min(drive, coast))``.

The penalty residual is ``W v`` (``fit.impact_weight``, 1000 per backlash by
default: a violation of 0.1 % of the backlash costs as much as a factor e in one
P-P).  Inside the region where every type matches all penalties are zero, so they
do not bias the P-P fit there; the margin keeps the optimum off the boundary,
where a type would flip.  The types themselves (the match reported) are always
those of the simulated samples.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, List, Mapping, Optional, Sequence, Union

import numpy as np

from rattle_sim.calibration.evaluator import Evaluation
from rattle_sim.calibration.targets import FitOptions, PAIRS, TargetCell, Targets
from rattle_sim.errors import ParameterError
from rattle_sim.solve.trace import pair_records

__all__ = ['Assessment', 'CellFit', 'PPResidual', 'assess', 'impact_margins',
           'impact_violation']


@dataclass(frozen=True)
class PPResidual:
    """One measured P-P against the model.

    :param pair: ``engaged`` or ``unloaded``
    :param measured: the measured P-P [m/s^2]
    :param simulated: the model's P-P, raw or band-limited as measured [m/s^2]
    :param residual: sqrt(weight) ln(simulated / measured)
    """

    pair: str
    measured: float
    simulated: float
    residual: float

    @property
    def ratio(self) -> float:
        """Return simulated / measured."""
        return self.simulated / self.measured


@dataclass
class CellFit:
    """One target cell at one point: its P-P residuals and its impact type.

    :param target: the measured cell
    :param record: the simulated cell's record
    :param pp: the P-P residuals (one per measured pair)
    :param impact: the simulated impact type (the more severe of the two pairs)
    :param margins: per pair, ``drive``, ``coast`` and ``leave`` (in backlashes)
    :param violation: the impact violation v (in backlashes; 0 without a measured type)
    """

    target: TargetCell
    record: dict
    pp: List[PPResidual]
    impact: str
    margins: Dict[str, Dict[str, float]]
    violation: float

    @property
    def impact_matches(self) -> Optional[bool]:
        """Return whether the simulated type is the measured one (None: none measured)."""
        return None if self.target.impact is None else self.impact == self.target.impact


@dataclass
class Assessment:
    """A point's fit to the targets.

    :param x: the point
    :param stage: what evaluated it
    :param cells: one :class:`CellFit` per target cell
    :param impact_weight: the penalty weight W
    """

    x: np.ndarray
    stage: str
    cells: List[CellFit]
    impact_weight: float
    evaluation: Optional[Evaluation] = field(default=None, repr=False)

    def pp_residuals(self) -> np.ndarray:
        """Return the log-ratio residuals, cell by cell, pair by pair."""
        return np.array([r.residual for c in self.cells for r in c.pp], dtype=float)

    def penalties(self) -> np.ndarray:
        """Return the impact penalty residuals W v, one per cell with a measured type."""
        return np.array([self.impact_weight * c.violation for c in self.cells
                         if c.target.impact is not None], dtype=float)

    def residuals(self) -> np.ndarray:
        """Return every residual: the log ratios, then the impact penalties."""
        return np.concatenate((self.pp_residuals(), self.penalties()))

    @property
    def pp_cost(self) -> float:
        """Return the sum of squared log-ratio residuals."""
        r = self.pp_residuals()
        return float(r @ r)

    @property
    def cost(self) -> float:
        """Return the sum of squared residuals, penalties included."""
        r = self.residuals()
        return float(r @ r)

    @property
    def matched(self) -> int:
        """Return how many measured impact types the model matches."""
        return sum(1 for c in self.cells if c.impact_matches)

    @property
    def measured_types(self) -> int:
        """Return how many cells have a measured impact type."""
        return sum(1 for c in self.cells if c.target.impact is not None)

    @property
    def feasible(self) -> bool:
        """Return True if every measured impact type matches."""
        return self.matched == self.measured_types

    def rms_log_ratio(self) -> Optional[float]:
        """Return the root mean square of the unweighted log ratios (None without P-P)."""
        logs = [math.log(r.ratio) for c in self.cells for r in c.pp]
        return math.sqrt(sum(v * v for v in logs) / len(logs)) if logs else None


def impact_margins(record: dict, half_backlash: Union[Sequence[float], Mapping[str, float]]
                   ) -> Dict[str, Dict[str, float]]:
    """Return ``drive``, ``coast`` and ``leave`` of each gear pair, in backlashes.

    :param record: a simulated cell's record (``displacement_min_m``/``max_m`` per pair)
    :param half_backlash: b/2 of each pair [m]: ``{label: b/2}`` (a gearbox's pairs), or
        those of the engaged and the unloaded pair
    """
    margins = {}
    pairs = pair_records(record)
    half = half_backlash if isinstance(half_backlash, Mapping) else dict(zip(PAIRS,
                                                                             half_backlash))
    for pair, h in half.items():
        lo = float(pairs[pair]['displacement_min_m'])
        hi = float(pairs[pair]['displacement_max_m'])
        b = 2.0 * h if h > 0.0 else 1.0  # a pair without play: margins in metres
        margins[pair] = {'drive': (hi - h) / b, 'coast': (-h - lo) / b,
                         'leave': min(h - lo, hi + h) / b}
    return margins


def impact_violation(target: Optional[str], margins: Dict[str, Dict[str, float]],
                     margin: float) -> float:
    """Return the violation v of a measured impact type, in backlashes (see the module).

    :param target: the measured type, or None
    :param margins: :func:`impact_margins` of the cell
    :param margin: the margin m [backlashes]
    """
    if target is None:
        return 0.0
    double = [min(m['drive'], m['coast']) for m in margins.values()]
    leave = [m['leave'] for m in margins.values()]
    if target == 'no-impact':
        return float(sum(max(0.0, v) for v in leave))
    if target == 'single-sided':
        return float(sum(max(0.0, d + margin) for d in double) +
                     max(0.0, margin - max(leave)))
    return float(max(0.0, margin - max(double)))


def _simulated_pp(record: dict, pair: str, band_hz: Optional[float]) -> float:
    pairs = dict(pair_records(record), engaged=record['engaged'])
    if pair not in pairs:
        raise ParameterError(f'pp_m_s2.{pair}', None, 'no such gear pair in the preset '
                             f'of the cell (it has {", ".join(pairs)})')
    metrics = pairs[pair]
    value = metrics['pp_band_limited_m_s2'] if band_hz is not None else \
        metrics['pp_acceleration_m_s2']
    return max(float(value), np.finfo(float).tiny)


def assess(targets: Targets, evaluation: Evaluation,
           fit: Optional[FitOptions] = None) -> Assessment:
    """Return the fit of one evaluated point to the targets.

    :param targets: the targets
    :param evaluation: the point's simulated cells
    :param fit: the fit options (default: the targets')
    """
    fit = fit or targets.fit
    cells = []
    for target, record, half in zip(targets.cells, evaluation.records,
                                    evaluation.half_backlash):
        w = math.sqrt(target.weight)
        pp = []
        for pair, measured in target.pp_m_s2.items():
            simulated = _simulated_pp(record, pair, target.band_hz)
            pp.append(PPResidual(pair, measured, simulated, w * math.log(simulated / measured)))
        margins = impact_margins(record, half)
        cells.append(CellFit(target, record, pp, record['impact'], margins,
                             impact_violation(target.impact, margins, fit.impact_margin)))
    return Assessment(evaluation.x, evaluation.stage, cells, fit.impact_weight, evaluation)
