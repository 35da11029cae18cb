"""Continuation of a periodic orbit over a parameter: grazing and stability loss located.

A *family* maps a parameter value ``p`` (the engine speed, or any number in a preset)
to a scenario.  :func:`continue_orbit` follows the family's periodic orbit from one
value to another by pseudo-arclength continuation in the scaled coordinates
``y = (x / s, p / S)`` (``s`` the orbit's size per coordinate, ``S`` the parameter
range):

* **Predictor.** The secant through the last two orbits, ``y* = y_k + h t``.
* **Corrector.** Newton on ``P(x, p) - x = 0`` together with ``t . (y - y_k) = h``,
  with the exact monodromy matrix ``dP/dx`` and ``dP/dp`` by a forward difference;
  the rates of couplings stuck at the section are held at zero, as in shooting.
* **Step control.** A step whose corrector needs at most :data:`FAST_CORRECTOR`
  iterations grows the step by :data:`GROW`; one that fails, or turns the branch back
  on itself, is halved, down to :data:`MIN_STEP` of the range.
* **Events**, located by bisection on the arclength of the step that brackets them
  (Brent's method on the corrected orbit):

  - *grazing* of a gear mesh: its contact margin (the smallest ``s delta - b/2`` over
    the orbit) changes sign, the onset (or the end) of rattle on that mesh;
  - *stability loss*: the largest Floquet multiplier crosses the unit circle, named by
    where it crosses: +1 a *fold*, -1 a *period doubling*, a complex pair a
    *Neimark-Sacker* bifurcation.  Where bisection finds no crossing, |mu| jumps across
    the circle instead (the orbit's sequence of contacts changes between the bracket's
    ends, a non-smooth transition): a *stability jump*, reported with the bracket.

Each point carries the orbit's P-P and impact type (over the window that samples it
like a long simulation), its contact margins and its multipliers.
"""

from dataclasses import dataclass, field
import math
import time
from typing import Callable, List, Union

import numpy as np
from scipy.optimize import brentq

from rattle_sim.errors import ParameterError, SimulationError
from rattle_sim.orbits.shooting import contact_margins, find_orbit, MapValue, PeriodicOrbit
from rattle_sim.orbits.shooting import PeriodMap, same_model, ShootingOptions, window_periods
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.trace import PAPER_PAIRS, TraceSpec, window_metrics

__all__ = ['Branch', 'BranchEvent', 'BranchPoint', 'continue_orbit', 'ContinuationOptions',
           'EVENT_NAMES']

#: Event kinds, as reported.
EVENT_NAMES = ('grazing', 'fold', 'period-doubling', 'neimark-sacker', 'stability-jump')

#: Corrector iterations before a step is given up.
MAX_CORRECTOR = 8

#: A step whose corrector took at most this many iterations grows.
FAST_CORRECTOR = 3

#: Step growth after a fast corrector.
GROW = 1.5

#: Smallest step, relative to the parameter range.
MIN_STEP = 1e-4

#: Forward-difference step of dP/dp, relative to the parameter range.
FD_STEP = 1e-7

#: Relative precision of a located event on the arclength of its step.
EVENT_XTOL = 1e-9

#: A multiplier this close to +1 lets the parameter turn back (a fold).
FOLD_NEIGHBOURHOOD = 0.05

#: Most maps (one per driveline model) kept while a branch is followed.
MAX_MAPS = 4


@dataclass(frozen=True)
class ContinuationOptions:
    """Settings of :func:`continue_orbit`.

    :param step: first step, relative to the parameter range
    :param max_step: largest step, relative to the range
    :param max_points: most points on the branch
    :param tolerance: the corrector's largest scaled residual
    :param locate: locate the events by bisection (else only bracket them)
    """

    step: float = 0.05
    max_step: float = 0.1
    max_points: int = 200
    tolerance: float = 1e-7
    locate: bool = True

    def __post_init__(self) -> None:
        """Validate the settings."""
        if not MIN_STEP <= self.step <= 1.0 or not MIN_STEP <= self.max_step <= 1.0:
            raise ParameterError('step', (self.step, self.max_step),
                                 f'step and max_step must lie in [{MIN_STEP:g}, 1]')
        if int(self.max_points) != self.max_points or self.max_points < 2:
            raise ParameterError('max_points', self.max_points, 'must be a whole number >= 2')
        if not 0.0 < self.tolerance < 1e-3:
            raise ParameterError('tolerance', self.tolerance, 'must lie in (0, 1e-3)')


@dataclass
class BranchPoint:
    """One periodic orbit on a branch.

    :param value: the parameter value
    :param orbit: the orbit (state, multipliers, residual, ...)
    :param margins: the gear meshes' contact margins
    :param pp: each gear pair's P-P over the orbit's window [m/s²] (the paper's: engaged,
        unloaded), or None
    :param impact: the window's impact type, or None (no gear-pair roles)
    :param iterations: corrector (or shooting) iterations
    :param arclength: the scaled arclength from the branch's start
    :param labels: the gear pairs' labels, in the order of ``pp``
    """

    value: float
    orbit: PeriodicOrbit
    margins: list
    pp: Union[tuple, None]
    impact: Union[str, None]
    iterations: int
    arclength: float = 0.0
    labels: tuple = PAPER_PAIRS

    @property
    def stable(self) -> bool:
        """Return True if every Floquet multiplier lies inside the unit circle."""
        return self.orbit.stable

    @property
    def contact_margin(self) -> float:
        """Return the smallest relative contact margin of the meshes (nan without one)."""
        values = [m.relative for m in self.margins]
        return float(min(values)) if values else math.nan

    def to_dict(self) -> dict:
        """Return a JSON-ready row."""
        o = self.orbit
        return {'value': self.value, 'stable': o.stable, 'max_multiplier': o.max_multiplier,
                'decay_s': o.decay_s, 'residual': o.residual,
                'iterations': self.iterations, 'arclength': self.arclength,
                **{f'{label}_pp_m_s2': self.pp[i] if self.pp else None
                   for i, label in enumerate(self.labels)},
                'impact': self.impact, 'contact_margin': self.contact_margin,
                'contact_margins': {m.name: {'margin_m': m.margin_m, 'relative': m.relative}
                                    for m in self.margins},
                'multipliers': [{'abs': float(abs(m)), 'angle_deg': float(np.degrees(np.angle(m)))}
                                for m in o.multipliers[:4]]}


@dataclass
class BranchEvent:
    """A grazing or a loss (or gain) of stability, located on the branch.

    :param kind: one of :data:`EVENT_NAMES`
    :param value: the parameter value where it occurs
    :param point: the orbit there
    :param detail: what grazes (a mesh) or which multiplier crosses, and how
    :param bracket: the parameter values of the two branch points around it
    """

    kind: str
    value: float
    point: BranchPoint
    detail: str
    bracket: tuple

    def to_dict(self) -> dict:
        """Return a JSON-ready description."""
        return {'kind': self.kind, 'value': self.value, 'detail': self.detail,
                'bracket': list(self.bracket), 'point': self.point.to_dict()}


@dataclass
class Branch:
    """A branch of periodic orbits over a parameter.

    :param parameter: the parameter's name (``rpm`` or a preset path)
    :param start: the first value
    :param stop: the last value asked for
    :param points: the orbits, in order along the branch
    :param events: the located events, in order along the branch
    :param stopped: why the branch ended before ``stop``, or None
    :param wall_s: wall-clock time [s]
    :param evaluations: period-map evaluations
    """

    parameter: str
    start: float
    stop: float
    points: List[BranchPoint] = field(default_factory=list)
    events: List[BranchEvent] = field(default_factory=list)
    stopped: Union[str, None] = None
    wall_s: float = 0.0
    evaluations: int = 0

    def to_dict(self) -> dict:
        """Return the JSON form (``rattle-sim continue --json``)."""
        return {'parameter': self.parameter, 'from': self.start, 'to': self.stop,
                'points': [p.to_dict() for p in self.points],
                'events': [e.to_dict() for e in self.events], 'stopped': self.stopped,
                'wall_s': self.wall_s, 'period_evaluations': self.evaluations}


@dataclass
class _Solved:
    """A corrected orbit: its state, parameter, last map evaluation and map."""

    x: np.ndarray
    p: float
    value: MapValue
    pmap: PeriodMap
    iterations: int


class _Follower:
    """The period maps of a family, and the corrector on them."""

    def __init__(self, family: Callable[[float], object], options: EngineOptions,
                 shooting: ShootingOptions, settings: ContinuationOptions, span: float,
                 cycles: int) -> None:
        self.family = family
        self.options = options
        self.shooting = shooting
        self.settings = settings
        self.span = span
        self.cycles = cycles
        self.maps = []
        self.phase = 0.0
        self.scale = None
        self.evaluations = 0

    def pmap(self, p: float) -> PeriodMap:
        """Return a period map at the scenario of ``p`` (a cached one of the same model)."""
        scenario = self.family(p)
        for pmap in self.maps:
            if same_model(scenario, pmap.scenario):
                if pmap.scenario is not scenario:
                    pmap.set_scenario(scenario)
                self.maps.remove(pmap)
                self.maps.insert(0, pmap)
                return pmap
        pmap = PeriodMap(scenario, self.options, phase=self.phase)
        self.maps.insert(0, pmap)
        del self.maps[MAX_MAPS:]
        return pmap

    def evaluate(self, x: np.ndarray, p: float) -> tuple:
        """Return (P(x) at p, its map)."""
        pmap = self.pmap(p)
        self.evaluations += 1
        return pmap(x), pmap

    def scaled(self, x: np.ndarray, p: float) -> np.ndarray:
        """Return y = (x / s, p / S)."""
        return np.concatenate((x / self.scale, [p / self.span]))

    def correct(self, y_guess: np.ndarray, tangent: np.ndarray, anchor: np.ndarray,
                sigma: float) -> Union[_Solved, None]:
        """Solve P(x, p) = x with t . (y - anchor) = sigma from ``y_guess``; None if it fails."""
        d = y_guess.size - 1
        x = y_guess[:d] * self.scale
        p = float(y_guess[d] * self.span)
        tol = self.settings.tolerance
        for iteration in range(MAX_CORRECTOR + 1):
            try:
                value, pmap = self.evaluate(x, p)
            except (SimulationError, ParameterError):  # the engine, or no scenario at p
                return None
            x = value.start
            residual = (value.end - value.start) / self.scale
            y = self.scaled(x, p)
            arc = float(tangent @ (y - anchor)) - sigma
            if np.max(np.abs(residual)) < tol and abs(arc) < tol:
                try:  # now, while the map carries this load
                    pmap.jacobian(value)
                except SimulationError:
                    pass
                return _Solved(x, p, value, pmap, iteration)
            if iteration == MAX_CORRECTOR or not np.all(np.isfinite(residual)):
                return None
            try:
                m = pmap.jacobian(value)
                dp = FD_STEP * self.span
                shifted, _ = self.evaluate(value.start, p + dp)
            except (SimulationError, ParameterError):
                return None
            rp = (shifted.end - value.end) / self.scale / FD_STEP
            ms = m * (1.0 / self.scale)[:, None] * self.scale[None, :]
            fixed = pmap.n + np.flatnonzero(pmap.monodromy.stuck(value.end_code))
            free = np.setdiff1d(np.arange(d), fixed)
            step = np.zeros(d + 1)
            step[fixed] = -y[fixed]
            k = free.size
            system = np.zeros((k + 1, k + 1))
            system[:k, :k] = ms[np.ix_(free, free)] - np.eye(k)
            system[:k, k] = rp[free]
            system[k, :k] = tangent[free]
            system[k, k] = tangent[d]
            rhs = np.concatenate((
                -(residual[free] + (ms[np.ix_(free, fixed)]) @ step[fixed]),
                [-(arc + tangent[fixed] @ step[fixed])]))
            try:
                solution = np.linalg.solve(system, rhs)
            except np.linalg.LinAlgError:
                return None
            step[free] = solution[:k]
            step[d] = solution[k]
            x = x + step[:d] * self.scale
            x[fixed] = 0.0
            p = p + step[d] * self.span
            if not np.all(np.isfinite(x)) or not math.isfinite(p):
                return None
        return None

    def point(self, solved: _Solved, arclength: float) -> BranchPoint:
        """Return the branch point of a corrected orbit (multipliers, window, margins)."""
        value = solved.value
        monodromy = value._monodromy
        if monodromy is None:
            monodromy = np.full((value.start.size,) * 2, np.nan)
            multipliers = np.full(value.start.size, np.nan)
        else:
            multipliers = np.linalg.eigvals(monodromy)
            multipliers = multipliers[np.argsort(-np.abs(multipliers), kind='stable')]
        pmap = self.pmap(solved.p)
        residual = float(np.max(np.abs(value.end - value.start) / self.scale))
        orbit = PeriodicOrbit(value.start, pmap.period_s, pmap.phase, True, solved.iterations,
                              0, residual, self.scale.copy(), monodromy, multipliers,
                              value.events, value.start_code)
        periods = window_periods(pmap.period_s, pmap.stepper.sample_dt, self.cycles)
        _, rows, _ = pmap.run(value.start, periods)
        scenario = pmap.scenario
        margins = contact_margins(rows, pmap)
        pp, impact = None, None
        roles = scenario.driveline.roles
        labels = tuple(scenario.driveline.gear_pairs)
        if all(r in roles for r in ('engaged_mesh', 'clutch')):
            metrics = window_metrics(rows, TraceSpec.from_driveline(scenario.driveline),
                                     scenario.firing_hz)
            pp, impact = metrics.pp(), metrics.impact.value
        return BranchPoint(solved.p, orbit, margins, pp, impact, solved.iterations, arclength,
                           labels)

    def margin_at(self, solved: _Solved, mesh: str) -> float:
        """Return the contact margin of ``mesh`` on a corrected orbit (one period recorded)."""
        pmap = self.pmap(solved.p)
        _, rows, _ = pmap.run(solved.value.start, 1)
        for m in contact_margins(rows, pmap):
            if m.name == mesh:
                return m.margin_m
        return math.nan

    def stability_at(self, solved: _Solved) -> float:
        """Return |mu|_max - 1 on a corrected orbit."""
        m = solved.value._monodromy
        if m is None:
            raise SimulationError('no monodromy matrix at this orbit (a grazing event)')
        return float(np.max(np.abs(np.linalg.eigvals(m)))) - 1.0


def _crossing_kind(multipliers: np.ndarray) -> tuple:
    """Return (kind, detail) of the multiplier nearest the unit circle."""
    k = int(np.argmin(np.abs(np.abs(multipliers) - 1.0)))
    mu = complex(multipliers[k])
    if abs(mu.imag) > 1e-6 * abs(mu):
        return 'neimark-sacker', (f'complex pair |mu| = {abs(mu):.6f} at '
                                  f'+-{abs(math.degrees(math.atan2(mu.imag, mu.real))):.2f} deg')
    if mu.real > 0.0:
        return 'fold', f'mu = {mu.real:+.6f} (crossing +1)'
    return 'period-doubling', f'mu = {mu.real:+.6f} (crossing -1)'


def continue_orbit(family: Callable[[float], object], start: float, stop: float, *,
                   parameter: str = 'p', options: EngineOptions = EngineOptions(),
                   shooting: ShootingOptions = ShootingOptions(),
                   settings: ContinuationOptions = ContinuationOptions(), cycles: int = 20,
                   progress: Union[Callable[[str], None], None] = None) -> Branch:
    """Follow the periodic orbit of ``family`` from ``start`` to ``stop``.

    :param family: the scenario at a parameter value
    :param start: the first value (its orbit by shooting from the static point)
    :param stop: the last value
    :param parameter: the parameter's name, for the report
    :param options: engine settings
    :param shooting: the first orbit's Newton settings
    :param settings: step control and tolerances
    :param cycles: the most periods of each point's window
    :param progress: optional callback(message) per point
    :raises SimulationError: if no orbit is found at ``start``
    """
    clock = time.perf_counter()
    start, stop = float(start), float(stop)
    if start == stop:
        raise ParameterError('--to', stop, 'the parameter range is empty (from = to)')
    span = abs(stop - start)
    direction = 1.0 if stop > start else -1.0
    follower = _Follower(family, options, shooting, settings, span, cycles)
    branch = Branch(parameter, start, stop)
    first_map = follower.pmap(start)
    orbit = find_orbit(first_map, options=shooting)
    if not orbit.converged:
        msg = (f'no periodic orbit at {parameter} = {start:g}: scaled residual '
               f'{orbit.residual:.2g} after {orbit.iterations} Newton iterations')
        raise SimulationError(msg)
    follower.phase = first_map.phase
    follower.scale = orbit.scale
    d = orbit.state.size
    value = first_map(orbit.state)
    try:
        first_map.jacobian(value)
    except SimulationError:
        pass
    current = _Solved(value.start, start, value, first_map, orbit.iterations)
    branch.points.append(follower.point(current, 0.0))
    _report(progress, branch.points[-1], parameter)
    previous_y = None
    y = follower.scaled(current.x, start)
    h = settings.step
    arclength = 0.0
    while len(branch.points) < settings.max_points:
        if previous_y is None:
            tangent = np.zeros(d + 1)
            tangent[d] = direction
        else:
            tangent = y - previous_y
            tangent /= np.linalg.norm(tangent)
        remaining = (stop - current.p) * direction / span
        if remaining <= 1e-12:
            break
        final = False
        guess = y + h * tangent
        if (guess[d] * span - stop) * direction >= 0.0 or remaining < MIN_STEP:
            # land on the last value exactly: a natural-parameter step
            fraction = remaining / max(abs(tangent[d]) * h, 1e-300)
            guess = y + min(fraction, 1.0) * h * tangent
            guess[d] = stop / span
            step_tangent = np.zeros(d + 1)
            step_tangent[d] = direction
            sigma = remaining
            final = True
        else:
            step_tangent, sigma = tangent, h
        solved = follower.correct(guess, step_tangent, y, sigma)
        if solved is not None and not _onward(solved, current, branch, direction):
            solved = None
        if solved is None:
            h *= 0.5
            if h < MIN_STEP:
                branch.stopped = (f'the corrector failed at {parameter} = {current.p:.6g} '
                                  f'with the smallest step ({MIN_STEP:g} of the range)')
                break
            continue
        new_y = follower.scaled(solved.x, solved.p)
        arclength += float(np.linalg.norm(new_y - y))
        point = follower.point(solved, arclength)
        before = branch.points[-1]
        located = _events(follower, before, point, current, solved, y, step_tangent, sigma,
                          settings.locate, parameter)
        branch.events.extend(located)
        for event in located:
            if progress is not None:
                progress(f'{event.kind} at {parameter} = {event.value:.6g}: {event.detail}')
        branch.points.append(point)
        _report(progress, point, parameter)
        # past an event the branch has a corner (grazing is a non-smooth bifurcation): the
        # secant through it points off the branch, so the next step starts afresh
        previous_y, y, current = (None if located else y), new_y, solved
        if final:
            break
        if located:
            h = min(h, settings.step)
        elif solved.iterations <= FAST_CORRECTOR:
            h = min(h * GROW, settings.max_step)
        elif solved.iterations >= MAX_CORRECTOR - 2:
            h = max(h * 0.7, MIN_STEP)
    else:
        branch.stopped = f'reached max_points = {settings.max_points}'
    branch.wall_s = time.perf_counter() - clock
    branch.evaluations = follower.evaluations + orbit.evaluations
    return branch


def _onward(solved: _Solved, current: _Solved, branch: Branch, direction: float) -> bool:
    """Return False if a step turned back along the branch without a fold.

    The parameter may reverse only where the branch folds, i.e. where the largest
    multiplier is near +1 at either end of the step; elsewhere a reversal means the
    corrector jumped back along the branch (off a corner, say).
    """
    points = branch.points
    progress = (solved.p - current.p) * direction
    if len(points) < 2:
        return progress > 0.0
    heading = (points[-1].value - points[-2].value) * direction
    if progress * heading > 0.0 or progress == 0.0 and heading == 0.0:
        return True
    ends = [points[-1].orbit.multipliers]
    if solved.value._monodromy is not None:
        ends.append(np.linalg.eigvals(solved.value._monodromy))
    return any(np.any(np.abs(mu - 1.0) < FOLD_NEIGHBOURHOOD) for mu in ends)


def _report(progress, point: BranchPoint, parameter: str) -> None:
    if progress is None:
        return
    pp = 'P-P ' + ' / '.join(f'{v:.4g}' for v in point.pp) + f' m/s^2, {point.impact}, ' \
        if point.pp else ''
    progress(f'{parameter} = {point.value:.6g}: {pp}margin {point.contact_margin:.4g}, '
             f'|mu|max {point.orbit.max_multiplier:.5f} '
             f'({"stable" if point.stable else "unstable"})')


def _events(follower: _Follower, before: BranchPoint, after: BranchPoint, start: _Solved,
            end: _Solved, anchor: np.ndarray, tangent: np.ndarray, sigma: float,
            locate: bool, parameter: str) -> list:
    """Return the events between two branch points, located by bisection on the arclength."""
    found = []
    bracket = (before.value, after.value)

    def solve_at(s: float) -> _Solved:
        guess = anchor + s * tangent
        if s >= sigma:
            return end
        if s <= 0.0:
            return start
        solved = follower.correct(guess, tangent, anchor, s)
        if solved is None:
            msg = f'the corrector failed while locating an event near {parameter} = ' \
                  f'{guess[-1] * follower.span:.6g}'
            raise SimulationError(msg)
        return solved

    def locate_root(g: Callable[[_Solved], float]) -> tuple:
        """Return (the orbit where g = 0, True), or (the step's end, False) if not located."""
        if not locate:
            return end, False
        try:
            s = brentq(lambda s: g(solve_at(s)), 0.0, sigma, xtol=EVENT_XTOL * max(sigma, 1e-12),
                       rtol=4 * np.finfo(float).eps, maxiter=100)
            return solve_at(s), True
        except (SimulationError, ValueError, RuntimeError):
            return end, False
    for mb, ma in zip(before.margins, after.margins):
        if (mb.margin_m > 0.0) != (ma.margin_m > 0.0):
            at, located = locate_root(
                lambda solved, name=mb.name: follower.margin_at(solved, name))
            point = follower.point(at, before.arclength + float(
                np.linalg.norm(follower.scaled(at.x, at.p) - anchor)))
            direction = 'leaves contact' if mb.margin_m > 0.0 else 'regains contact'
            flank = 'drive' if mb.side > 0 else 'coast'
            detail = f'{mb.name} grazes its {flank} flank ({direction} beyond)'
            found.append(BranchEvent('grazing', at.p, point,
                                     detail + ('' if located else ' (bracketed, not located)'),
                                     bracket))
    gb, ga = before.orbit.max_multiplier - 1.0, after.orbit.max_multiplier - 1.0
    if np.isfinite(gb) and np.isfinite(ga) and (gb < 0.0) != (ga < 0.0):
        at, located = locate_root(follower.stability_at)
        point = follower.point(at, before.arclength + float(
            np.linalg.norm(follower.scaled(at.x, at.p) - anchor)))
        if located:
            kind, detail = _crossing_kind(point.orbit.multipliers)
        else:  # no multiplier crosses: |mu| jumps where the orbit's event sequence changes
            kind = 'stability-jump'
            detail = (f'|mu|max jumps from {gb + 1.0:.4g} to {ga + 1.0:.4g} within the bracket '
                      '(no continuous crossing: a non-smooth transition of the orbit)')
        detail += '; stability lost' if gb < 0.0 else '; stability gained'
        found.append(BranchEvent(kind, at.p, point, detail, bracket))
    found.sort(key=lambda e: e.point.arclength)
    return found
