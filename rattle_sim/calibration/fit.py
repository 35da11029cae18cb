"""The fit: a parallel start sample, then ``scipy.optimize.least_squares`` from the best.

1. **Start** (``fit.start_samples`` > 0): the initial point and that many points of a
   scrambled Halton sequence over the bounds are evaluated in one batch (every cell of
   every point in parallel).  The best one starts the local fit: the lowest P-P cost
   among those that match every measured impact type, else the lowest total cost.  This
   finds the region where the types match even where the penalties' margins are flat
   or jump (a rattle regime that switches), and keeps the local fit out of a distant
   valley.
2. **Local fit**: ``least_squares`` (trust-region reflective, within the bounds) on
   the residuals of :mod:`rattle_sim.calibration.objective`.  Its Jacobian is a
   forward difference of relative step ``fit.diff_step`` (backward at an upper
   bound), whose points run as one batch; the step is wide enough that the
   window-to-window scatter of a rattling cell's P-P does not swamp it.
3. **Result**: the evaluated point with the lowest P-P cost among those that match
   every measured type (the local optimum, unless a penalised step beat it), else the
   local optimum.  Its uncertainty is the standard error of the Jacobian of the P-P
   residuals there: ``cov = s^2 (J^T J)^-1``, ``s^2`` their sum of squares over the
   degrees of freedom (m - n).  It assumes independent residuals of one scale; it does
   not see the impact constraints, nor a parameter held at a bound (flagged).
"""

from dataclasses import dataclass, field
import sys
import time
from typing import Callable, Dict, List, Optional, TextIO, Tuple, Union

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from rattle_sim.calibration.evaluator import Evaluator, initial_point
from rattle_sim.calibration.objective import assess, Assessment
from rattle_sim.calibration.targets import Targets

__all__ = ['FitResult', 'fit', 'start_points', 'uncertainty']

#: Seed of the start sample (so that a calibration can be repeated exactly).
START_SEED = 0

#: A parameter within this fraction of its range from a bound counts as at the bound.
AT_BOUND = 1e-6


@dataclass
class FitResult:
    """What the fit found.

    :param x0: the initial point
    :param start: the point the local fit started from
    :param best: the chosen point's assessment
    :param sd: standard error of each parameter at ``best`` (None: not determined)
    :param at_bound: whether each parameter sits at a bound
    :param assessments: every evaluated point, in order
    :param least_squares: the local fit's outcome (status, message, nfev, njev, x)
    :param wall_s: wall time [s]
    """

    x0: np.ndarray
    start: np.ndarray
    best: Assessment
    sd: Optional[np.ndarray]
    at_bound: List[bool]
    assessments: List[Assessment] = field(default_factory=list)
    least_squares: Dict = field(default_factory=dict)
    wall_s: float = 0.0


def start_points(targets: Targets, x0: np.ndarray) -> List[np.ndarray]:
    """Return the start sample: ``x0`` and ``fit.start_samples`` Halton points of the bounds."""
    n = targets.fit.start_samples
    points = [np.asarray(x0, dtype=float)]
    if n:
        lower = np.array([p.lower for p in targets.parameters])
        upper = np.array([p.upper for p in targets.parameters])
        unit = qmc.Halton(d=len(lower), scramble=True, seed=START_SEED).random(n)
        points.extend(qmc.scale(unit, lower, upper))
    return points


def _steps(targets: Targets, x: np.ndarray) -> np.ndarray:
    """Return the signed finite-difference step of each parameter at ``x``."""
    steps = []
    for p, value in zip(targets.parameters, x):
        h = targets.fit.diff_step * max(abs(value), 0.1 * (p.upper - p.lower))
        if value + h > p.upper:  # backward, or the wider side where neither fits
            h = -h if value - h >= p.lower else (
                p.upper - value if p.upper - value >= value - p.lower else p.lower - value)
        steps.append(h)
    return np.array(steps)


def uncertainty(jacobian: np.ndarray, residuals: np.ndarray) -> Optional[np.ndarray]:
    """Return each parameter's standard error from the residuals' Jacobian (None if unset).

    :param jacobian: d residual / d parameter, shape (m, n)
    :param residuals: the residuals, shape (m,)
    """
    m, n = jacobian.shape
    if m <= n:
        return None
    s2 = float(residuals @ residuals) / (m - n)
    try:
        cov = s2 * np.linalg.inv(jacobian.T @ jacobian)
    except np.linalg.LinAlgError:
        return None
    diagonal = np.diag(cov)
    return np.where(diagonal >= 0.0, np.sqrt(np.abs(diagonal)), np.nan)


class _Problem:
    """The residual function and its Jacobian over an evaluator, cached by point."""

    def __init__(self, targets: Targets, evaluator: Evaluator,
                 report: Callable[[Assessment], None]) -> None:
        self.targets = targets
        self.evaluator = evaluator
        self.report = report
        self.assessments: List[Assessment] = []
        self._by_point: Dict[Tuple[float, ...], Assessment] = {}
        self.pp_jacobians: Dict[Tuple[float, ...], np.ndarray] = {}

    def evaluate(self, points: List[np.ndarray], stage: str) -> List[Assessment]:
        keys = [tuple(float(v) for v in x) for x in points]
        missing = [x for x, k in zip(points, keys) if k not in self._by_point]
        unique = list({tuple(float(v) for v in x): x for x in missing}.values())
        if unique:
            for evaluation in self.evaluator.run(unique, stage):
                assessment = assess(self.targets, evaluation)
                self._by_point[tuple(float(v) for v in evaluation.x)] = assessment
                self.assessments.append(assessment)
                self.report(assessment)
        return [self._by_point[k] for k in keys]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate([np.array(x, dtype=float)], 'fit')[0].residuals()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        x = np.array(x, dtype=float)
        steps = _steps(self.targets, x)
        points = [x]
        for i, h in enumerate(steps):
            shifted = x.copy()
            shifted[i] += h
            points.append(shifted)
        base, *shifted = self.evaluate(points, 'jacobian')
        r0 = base.residuals()
        columns = [(s.residuals() - r0) / h for s, h in zip(shifted, steps)]
        jacobian = np.column_stack(columns)
        self.pp_jacobians[tuple(float(v) for v in x)] = jacobian[:len(base.pp_residuals())]
        return jacobian


def _better(a: Assessment, b: Optional[Assessment]) -> bool:
    """Return True if ``a`` is a better start or result than ``b``."""
    if b is None:
        return True
    if a.feasible != b.feasible:
        return a.feasible
    return a.pp_cost < b.pp_cost if a.feasible else a.cost < b.cost


def fit(targets: Targets, evaluator: Evaluator, *,
        stream: Union[TextIO, None] = sys.stderr) -> FitResult:
    """Fit the targets' parameters (see the module) and return the result.

    :param targets: the targets
    :param evaluator: runs the cells of each point
    :param stream: where one line per evaluated point goes (None: nowhere)
    """
    start_time = time.monotonic()
    names = [p.path for p in targets.parameters]

    def report(a: Assessment) -> None:
        if stream is None:
            return
        values = ', '.join(f'{n}={v:.5g}' for n, v in zip(names, a.x))
        rms = a.rms_log_ratio()
        fit_text = f', rms log ratio {rms:.3f} (x{np.exp(rms):.3f})' if rms is not None else ''
        stream.write(f'[{targets.name}] {a.stage} point {len(problem.assessments)}: '
                     f'{values}: cost {a.cost:.5g}{fit_text}, impact types '
                     f'{a.matched}/{a.measured_types}\n')
        stream.flush()

    problem = _Problem(targets, evaluator, report)
    x0 = initial_point(targets)
    start = None
    for a in problem.evaluate(start_points(targets, x0), 'start'):
        if _better(a, start):
            start = a
    lower = np.array([p.lower for p in targets.parameters])
    upper = np.array([p.upper for p in targets.parameters])
    scale = np.maximum(np.abs(start.x), 0.1 * (upper - lower))
    f = targets.fit
    outcome = least_squares(problem.residuals, start.x, jac=problem.jacobian,
                            bounds=(lower, upper), method='trf', x_scale=scale,
                            xtol=f.xtol, ftol=f.ftol, gtol=1e-8, max_nfev=f.max_evaluations)
    local = problem.evaluate([outcome.x], 'fit')[0]
    best = local
    for a in problem.assessments:
        if a.feasible and (not best.feasible or a.pp_cost < best.pp_cost):
            best = a
    key = tuple(float(v) for v in best.x)
    if key not in problem.pp_jacobians:
        problem.jacobian(best.x)
    sd = uncertainty(problem.pp_jacobians[key], best.pp_residuals())
    span = upper - lower
    at_bound = [bool(min(v - lo, hi - v) <= AT_BOUND * s)
                for v, lo, hi, s in zip(best.x, lower, upper, span)]
    return FitResult(x0, start.x, best, sd, at_bound, problem.assessments,
                     {'status': int(outcome.status), 'message': str(outcome.message),
                      'nfev': int(outcome.nfev), 'njev': int(outcome.njev or 0),
                      'x': [float(v) for v in outcome.x], 'success': bool(outcome.success)},
                     time.monotonic() - start_time)
