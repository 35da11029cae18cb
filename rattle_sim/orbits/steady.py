"""The steady state of a scenario by ``method``: auto, shooting or simulate.

* ``shooting`` finds the periodic orbit directly (:mod:`rattle_sim.orbits.shooting`:
  damped Newton on the exact engine's period map with its exact monodromy matrix),
  records it over the periods that sample it like a long run
  (:func:`~rattle_sim.orbits.shooting.window_periods`) and reports the trace metrics of
  that window, with the orbit's stability.
* ``simulate`` runs the scenario from its static point until the steady-state detector
  accepts it (:func:`rattle_sim.solve.simulate.simulate`): a quiet trace once its drift
  is below the tolerance, a rattling one as statistics over windows without trend.
* ``auto`` (the default) shoots first and *accepts* the orbit only if

  - its scaled residual is below the shooting tolerance (1e-6),
  - every Floquet multiplier lies inside the unit circle (``|mu| < 1``: a stable
    orbit, the one a long run settles on), and
  - its recorded window has no impact (neither gear pair leaves contact);

  otherwise it falls back to simulation.  The result says which method gave it
  (``steady_state.method``) and, wherever shooting was tried, what it found
  (``orbit``: Newton iterations, residual, the largest ``|mu|`` and the slowest decay
  time ``-T / ln |mu|``, the contact margins, and why an orbit was not accepted).

Shooting needs the exact engine; a fixed ``duration_s`` always simulates.
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Callable, Union

import numpy as np

from rattle_sim.errors import ParameterError, SimulationError
from rattle_sim.model.scenario import Scenario
from rattle_sim.orbits.shooting import contact_margins, find_orbit, PeriodicOrbit, PeriodMap
from rattle_sim.orbits.shooting import same_model, ShootingOptions, window_periods
from rattle_sim.solve.engines import DEFAULT_ENGINE, EngineOptions
from rattle_sim.solve.simulate import RunResult, simulate
from rattle_sim.solve.trace import BAND_EDGE_PERIODS, Impact, last_window, SteadyState
from rattle_sim.solve.trace import TraceSpec, window_metrics, WindowMetrics

__all__ = ['DEFAULT_METHOD', 'METHODS', 'OrbitSolution', 'solve_orbit', 'steady_state']

#: Ways to the steady state, as ``--method`` spells them.
METHODS = ('auto', 'shooting', 'simulate')

#: The method used unless told otherwise.
DEFAULT_METHOD = 'auto'


@dataclass
class OrbitSolution:
    """A periodic orbit with its recorded window, metrics and verdict.

    :param orbit: the orbit found (converged or not)
    :param rows: its samples over ``periods`` periods
    :param periods: the periods of the window (a band's P-P sees a few more: the low-pass
        cuts its start-up from both ends)
    :param metrics: the trace metrics of the window (None without gear-pair roles)
    :param margins: the contact margin of every gear mesh
    :param accepted: whether ``auto`` accepts it (converged, stable, no impact)
    :param reason: why it was not accepted, or None
    :param pmap: the period map it came from (to continue from it)
    :param wall_s: wall-clock time of shooting and recording [s]
    :param simulated_s: time the engine integrated to find and record it [s] (a reused
        period map's earlier work not counted)
    :param work: the engine's counters of that work (``counters()`` of the exact stepper,
        a reused period map's earlier work subtracted)
    """

    orbit: PeriodicOrbit
    rows: np.ndarray
    periods: int
    metrics: Union[WindowMetrics, None]
    margins: list
    accepted: bool
    reason: Union[str, None]
    pmap: PeriodMap
    wall_s: float
    simulated_s: float = 0.0
    work: dict = field(default_factory=dict)

    @property
    def contact_margin(self) -> float:
        """Return the smallest relative contact margin of the gear meshes (nan without one)."""
        values = [m.relative for m in self.margins]
        return float(min(values)) if values else float('nan')

    def to_dict(self) -> dict:
        """Return the JSON form (``run --json`` under ``orbit``)."""
        data = self.orbit.to_dict()
        data.update({
            'method': 'shooting', 'accepted': self.accepted, 'reason': self.reason,
            'window_periods': self.periods, 'contact_margin': self.contact_margin,
            'contact_margins': {m.name: {'margin_m': m.margin_m, 'relative': m.relative,
                                         'flank': 'drive' if m.side > 0 else 'coast'}
                                for m in self.margins},
            'wall_s': self.wall_s})
        return data


def _verdict(orbit: PeriodicOrbit, metrics: Union[WindowMetrics, None], margins: list,
             tolerance: float) -> Union[str, None]:
    """Return why ``auto`` does not accept an orbit, or None if it does."""
    if not orbit.converged:
        return (f'not converged: scaled residual {orbit.residual:.2g} after '
                f'{orbit.iterations} Newton iterations (tolerance {tolerance:g})')
    if not np.isfinite(orbit.max_multiplier) or not orbit.stable:
        return f'unstable: largest Floquet multiplier |mu| = {orbit.max_multiplier:.4g}'
    if metrics is not None and metrics.impact != Impact.NONE:
        return f'impacts in the window ({metrics.impact.value})'
    if any(m.margin_m <= 0.0 for m in margins):
        left = ', '.join(m.name for m in margins if m.margin_m <= 0.0)
        return f'impacts in the window ({left} leaves contact)'
    return None


def solve_orbit(scenario: Scenario, *, options: EngineOptions = EngineOptions(),
                shooting: ShootingOptions = ShootingOptions(), cycles: int = 20,
                band_hz: Union[float, None] = None, start: Union[PeriodicOrbit, None] = None,
                pmap: Union[PeriodMap, None] = None) -> OrbitSolution:
    """Shoot for the periodic orbit of ``scenario``, record it and judge it.

    :param scenario: the resolved scenario
    :param options: engine settings (the sample rate of the window)
    :param shooting: Newton settings
    :param cycles: the most periods the window spans (the steady state's window length)
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    :param start: a neighbouring orbit to start Newton from (its state, phase and scale),
        or None to start from the static point, run in
    :param pmap: a period map of the same driveline model to reuse (its cached modes), or
        None for a new one
    :raises SimulationError: if the engine fails
    """
    clock = time.perf_counter()
    simulated0 = pmap.simulated_s if pmap is not None else 0.0
    before = pmap.stepper.counters() if pmap is not None else None
    if pmap is None:
        pmap = PeriodMap(scenario, options, phase=start.phase if start is not None else 0.0)
    elif pmap.scenario is not scenario:
        pmap.set_scenario(scenario)
    if start is not None:
        if abs(pmap.phase - start.phase) > 1e-12:
            pmap.shift_phase(start.phase, pmap.stepper.y)
        orbit = find_orbit(pmap, start.state, options=shooting, scale=start.scale)
    else:
        orbit = find_orbit(pmap, options=shooting)
    periods = window_periods(orbit.period_s, pmap.stepper.sample_dt, cycles)
    extra = 0
    if band_hz is not None:  # the low-pass cuts its start-up from both ends of what it sees
        extra = math.ceil(2.0 * BAND_EDGE_PERIODS / band_hz / orbit.period_s - 1e-9)
    _, recorded, _ = pmap.run(orbit.state, periods + extra)
    rows = last_window(recorded, periods * orbit.period_s) if extra else recorded
    roles = scenario.driveline.roles
    metrics = None
    if all(r in roles for r in ('engaged_mesh', 'clutch')):
        spec = TraceSpec.from_driveline(scenario.driveline)
        metrics = window_metrics(rows, spec, scenario.firing_hz)
        if band_hz is not None:
            banded = window_metrics(recorded, spec, scenario.firing_hz, band_hz=band_hz)
            metrics = replace(metrics, band_hz=banded.band_hz, pairs=tuple(
                replace(g, pp_band_limited_m_s2=b.pp_band_limited_m_s2)
                for g, b in zip(metrics.pairs, banded.pairs)))
    margins = contact_margins(rows, pmap)
    reason = _verdict(orbit, metrics, margins, shooting.tolerance)
    simulated = pmap.simulated_s - simulated0
    return OrbitSolution(orbit, rows, periods, metrics, margins, reason is None, reason, pmap,
                         time.perf_counter() - clock, simulated,
                         _work(before, pmap.stepper.counters(), simulated))


def _work(before: Union[dict, None], after: dict, simulated_s: float) -> dict:
    """Return the engine's counters of the work between two ``counters()`` snapshots.

    :param before: the counters before (None: the stepper was new)
    :param after: the counters after
    :param simulated_s: the time simulated in between [s]
    """
    if before is None:
        return after
    work = dict(after)
    for key, value in after.items():
        if key == 'events':
            work[key] = {k: v - before[key].get(k, 0) for k, v in value.items()}
        elif key != 'modes_visited' and isinstance(value, (int, float)):
            work[key] = value - before.get(key, 0)
    if 'events_per_s' in after:
        work['events_per_s'] = {k: v / max(simulated_s, 1e-300)
                                for k, v in work['events'].items()}
    return work


def _result(solution: OrbitSolution, steady: SteadyState) -> RunResult:
    """Return the RunResult of an orbit (the shooting method's answer)."""
    pmap, orbit = solution.pmap, solution.orbit
    stepper = pmap.stepper
    if solution.metrics is None:
        raise ParameterError('roles', dict(pmap.scenario.driveline.roles),
                             'the driveline names no gear pairs and clutch: no rattle metrics')
    decay = orbit.decay_s if np.isfinite(orbit.decay_s) and orbit.decay_s > 0.0 else None
    criterion = replace(steady, cycles=solution.periods, decay_s=decay)
    solver = dict(stepper.describe(), **(solution.work or stepper.counters()))
    return RunResult(pmap.scenario, solution.metrics, orbit.converged and orbit.stable,
                     'periodic', criterion, solution.simulated_s, solution.wall_s, solution.rows,
                     stepper.layout, solver=solver, method='shooting', orbit=solution.to_dict(),
                     solution=solution)


def steady_state(scenario: Scenario, *, method: str = DEFAULT_METHOD,
                 engine: str = DEFAULT_ENGINE, duration_s: Union[float, None] = None,
                 steady: SteadyState = SteadyState(), options: EngineOptions = EngineOptions(),
                 coarse: bool = False, band_hz: Union[float, None] = None,
                 shooting: ShootingOptions = ShootingOptions(),
                 seed: Union[OrbitSolution, None] = None,
                 progress: Union[Callable[[float, str], None], None] = None) -> RunResult:
    """Return the steady state of ``scenario`` by ``method`` (see the module docstring).

    :param scenario: the resolved scenario
    :param method: one of :data:`METHODS`
    :param engine: the engine of the simulation (shooting needs ``exact``)
    :param duration_s: a fixed simulated duration [s]: simulate that long (no shooting)
    :param steady: the simulation's steady-state criterion (its window length in cycles
        also bounds the orbit's window)
    :param options: engine settings
    :param coarse: the simulation records only the windows the detector needs
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    :param shooting: Newton settings
    :param seed: the accepted orbit of a neighbouring scenario (e.g. the previous engine
        speed of a sweep): Newton starts from it, on its period map where the driveline model
        is the same; an orbit from it that is not accepted is shot again from the static
        point, so the answer does not depend on the seed
    :param progress: optional callback(fraction done, message) of the simulation
    :raises ParameterError: for an unknown method, or shooting without the exact engine or
        with a fixed duration
    :raises SimulationError: if the engine fails, or ``shooting`` does not converge
    """
    if method not in METHODS:
        raise ParameterError('method', method, f'must be one of {list(METHODS)}')
    if method == 'shooting' and engine != 'exact':
        raise ParameterError('method', method, f'shooting needs the exact engine, not {engine}')
    if method == 'shooting' and duration_s is not None:
        raise ParameterError('method', method, 'shooting finds the steady state; it takes no '
                             'fixed duration (use method simulate)')

    def simulation(orbit: Union[dict, None]) -> RunResult:
        result = simulate(scenario, engine=engine, duration_s=duration_s, steady=steady,
                          options=options, coarse=coarse, band_hz=band_hz, progress=progress)
        result.method = 'simulate'
        result.orbit = orbit
        return result

    if method == 'simulate' or engine != 'exact' or duration_s is not None:
        return simulation(None)
    if seed is not None:
        try:
            reuse = seed.pmap if same_model(scenario, seed.pmap.scenario) else None
            seeded = solve_orbit(scenario, options=options, shooting=shooting,
                                 cycles=steady.cycles, band_hz=band_hz, start=seed.orbit,
                                 pmap=reuse)
        except SimulationError:
            seeded = None
        if seeded is not None and seeded.accepted:
            return _result(seeded, steady)
    try:
        solution = solve_orbit(scenario, options=options, shooting=shooting,
                               cycles=steady.cycles, band_hz=band_hz)
        if seed is not None and seeded is not None:  # the seeded try's time counts too
            solution.wall_s += seeded.wall_s
            solution.simulated_s += seeded.simulated_s
    except SimulationError as exc:
        if method == 'shooting':
            raise
        return simulation({'method': 'shooting', 'accepted': False,
                           'reason': f'the engine failed: {exc}'})
    if method == 'shooting':
        if not solution.orbit.converged:
            msg = f'shooting failed for {_label(scenario)}: {solution.reason}'
            raise SimulationError(msg)
        return _result(solution, steady)
    if solution.accepted:
        return _result(solution, steady)
    return simulation(solution.to_dict())


def _label(scenario: Scenario) -> str:
    name = scenario.preset.name if scenario.preset is not None else scenario.driveline.name
    return f'{name} {scenario.condition} {scenario.rpm:g} rpm'
