"""Running a scenario to its steady state (or for a fixed time) with any engine.

:func:`simulate` advances an engine's stepper window by window (N firing
cycles each, from the static operating point), feeds each window to the
steady-state detector of :mod:`rattle_sim.solve.trace`, and reports the
metrics of the steady state: those of the last window for a quiet trace,
the mean and spread over several windows for a rattling one.

With ``coarse=True`` only the windows the detector needs are recorded and
analysed: while the trace settles, a pair of adjacent windows every slowest
decay time tau (so each is compared with the pair one tau earlier, as the
detector's criterion asks); once a window shows impacts, every window.  The
engine steps the windows in between without output (the ``exact`` engine in
coarse steps, exactly).
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Callable, Union

import numpy as np

from rattle_sim.errors import InputError, SimulationError
from rattle_sim.model.linear import slowest_decay_s
from rattle_sim.model.scenario import Scenario
from rattle_sim.solve.engines import DEFAULT_ENGINE, DEFAULT_SAMPLE_RATE_HZ, ENGINE_NAMES
from rattle_sim.solve.engines import EngineOptions, make_stepper
from rattle_sim.solve.trace import combine, GearMetrics, Impact, SampleLayout, spread
from rattle_sim.solve.trace import SteadyState
from rattle_sim.solve.trace import SteadyStateDetector, TraceSpec, window_metrics
from rattle_sim.solve.trace import WindowMetrics

__all__ = ['DEFAULT_ENGINE', 'DEFAULT_SAMPLE_RATE_HZ', 'ENGINE_NAMES', 'RunResult', 'simulate',
           'SteadyState']

#: Windows kept for the result of a fixed-duration run: the last one.
_FIXED = 'fixed-duration'


@dataclass
class RunResult:
    """The outcome of :func:`simulate`.

    :param scenario: the scenario run
    :param metrics: the steady-state metrics (one window, or several combined)
    :param converged: whether the steady state was reached (a fixed-duration run
        reports whether its last windows were steady)
    :param steady_kind: ``quiet``, ``statistical``, ``fixed-duration``, ``periodic`` (an
        orbit found by shooting) or None (not reached)
    :param steady: the criterion used, its decay time resolved
    :param simulated_s: simulated time [s]
    :param wall_s: wall-clock time of the integration [s]
    :param samples: the rows of the last window (see ``layout``)
    :param layout: their column layout
    :param windows: per window: end time, P-P, damper mean, impact (JSON-ready)
    :param statistics: for a statistical steady state, the spread of each pair's P-P
    :param solver: the engine's settings and work counters
    :param method: how the steady state was found: ``simulate`` or ``shooting``
        (:func:`rattle_sim.solve.steady.steady_state`)
    :param orbit: what shooting found (JSON-ready), where it was tried, or None
    :param solution: the accepted periodic orbit itself (shooting), to seed a neighbour
    """

    scenario: Scenario
    metrics: WindowMetrics
    converged: bool
    steady_kind: Union[str, None]
    steady: SteadyState
    simulated_s: float
    wall_s: float
    samples: np.ndarray
    layout: SampleLayout
    windows: list = field(default_factory=list)
    statistics: Union[dict, None] = None
    solver: dict = field(default_factory=dict)
    method: str = 'simulate'
    orbit: Union[dict, None] = None
    solution: object = field(default=None, repr=False, compare=False)

    @property
    def engaged(self) -> GearMetrics:
        """Return the engaged gear pair's metrics."""
        return self.metrics.engaged

    @property
    def unloaded(self) -> Union[GearMetrics, None]:
        """Return the first loose gear pair's metrics (the paper's unloaded pair), or None."""
        return self.metrics.unloaded

    @property
    def window_s(self) -> float:
        """Return the length of one window [s]."""
        return self.steady.cycles / self.scenario.firing_hz

    @property
    def real_time_factor(self) -> float:
        """Return simulated seconds per wall-clock second."""
        return self.simulated_s / self.wall_s if self.wall_s > 0 else float('inf')

    def to_dict(self) -> dict:
        """Return the JSON form (keys as documented for ``rattle-sim run --json``)."""
        s = self.scenario
        m = self.metrics
        return {
            'preset': s.preset.name, 'condition': s.condition, 'rpm': s.rpm,
            'throttle': s.throttle,
            **m.pairs_dict(),
            'impact': m.impact.value, 'band_hz': m.band_hz,
            'clutch': {'deflection_min_rad': m.clutch_deflection_range_rad[0],
                       'deflection_max_rad': m.clutch_deflection_range_rad[1],
                       'torque_min_nm': m.clutch_torque_range_nm[0],
                       'torque_max_nm': m.clutch_torque_range_nm[1],
                       'stopper_contact_fraction': m.stopper_contact_fraction},
            'converged': self.converged,
            'steady_state': {'kind': self.steady_kind, 'method': self.method,
                             'cycles': self.steady.cycles,
                             'tolerance': self.steady.tolerance,
                             'decay_s': self.steady.decay_s,
                             'statistics_windows': self.steady.statistics_windows,
                             'max_duration_s': self.steady.max_duration_s,
                             'from_s': m.start_s, 'to_s': m.end_s},
            'statistics': self.statistics,
            'simulated_s': self.simulated_s, 'wall_s': self.wall_s,
            'real_time_factor': self.real_time_factor, 'window_s': self.window_s,
            'windows': self.windows, 'solver': self.solver, 'orbit': self.orbit,
            'damping': dict(zip(s.driveline.coupling_names, map(float, s.damping))),
        }


def simulate(scenario: Scenario, *, engine: str = DEFAULT_ENGINE,
             duration_s: Union[float, None] = None, steady: SteadyState = SteadyState(),
             options: EngineOptions = EngineOptions(), coarse: bool = False,
             band_hz: Union[float, None] = None,
             progress: Union[Callable[[float, str], None], None] = None) -> RunResult:
    """Simulate ``scenario`` from its static point and return its steady-state metrics.

    Without ``duration_s`` the run stops at the steady state of ``steady``
    (see :class:`rattle_sim.solve.trace.SteadyStateDetector`) or, unconverged,
    at ``steady.max_duration_s``.  With ``duration_s`` it lasts exactly that
    long and the metrics cover its last window.

    :param scenario: the resolved scenario
    :param engine: one of :data:`ENGINE_NAMES`
    :param duration_s: fixed simulated duration [s], or None for the steady state
    :param steady: window and steady-state options (a decay time of None is taken
        from the scenario's damped linear modes)
    :param options: the engine's settings
    :param coarse: record and analyse only the windows the steady-state detector needs
        (see the module docstring); the result is the same steady state
    :param band_hz: measurement band [Hz]: also report each pair's P-P after a zero-phase
        low-pass there (:func:`rattle_sim.solve.trace.band_limited`); the raw P-P stays
        the metric that the steady state is judged on
    :param progress: optional callback(fraction done, message)
    """
    if steady.decay_s is None:
        steady = replace(steady, decay_s=slowest_decay_s(scenario))
    stepper = make_stepper(engine, scenario, options)
    spec = TraceSpec.from_driveline(scenario.driveline)
    layout = stepper.layout
    damper = layout.role_column('damper', 'delta') if 'damper' in layout.roles else None
    detector = SteadyStateDetector(steady, damper)
    window = steady.cycles / scenario.firing_hz
    end = duration_s if duration_s is not None else steady.max_duration_s
    if not end > 0.0:
        raise InputError(f'duration must be positive, got {end!r}')
    previous = rows = analysed = np.empty((0, layout.width))
    lag = max(1, math.ceil(steady.decay_s / window - 1e-9)) if math.isfinite(steady.decay_s) \
        else 1
    last_full = math.floor(end / window + 1e-9)
    dense = not coarse
    start = time.perf_counter()
    k = 0
    steady_now = False
    while stepper.t < end - 1e-12:
        k += 1
        t_end = min(k * window, end)
        wanted = dense or k % lag in (0, lag - 1) or k >= last_full - 1
        if not wanted:
            previous, rows = rows, stepper.advance(t_end, record=False)
            continue
        previous, rows = rows, stepper.advance(t_end)
        if t_end - (k - 1) * window < window * (1.0 - 1e-9):
            break  # a trailing partial window: it only completes the last full window
        if not len(rows):  # the window was not recorded (coarse): nothing to analyse
            continue
        metrics = window_metrics(rows, spec, scenario.firing_hz, band_hz=band_hz)
        steady_now = detector.add(rows, metrics)
        analysed = rows
        if metrics.impact != Impact.NONE:
            dense = True  # impacts: statistics need every window
        if progress is not None:
            pp = ', '.join(f'{label} {g.pp_acceleration_m_s2:.4g}'
                           for label, g in zip(metrics.labels, metrics.pairs))
            progress(t_end / end, f't = {t_end:.3f} s, P-P {pp} m/s^2, {metrics.impact}')
        if steady_now and duration_s is None:
            break
    wall = time.perf_counter() - start
    tail = np.concatenate((previous, rows))  # the last full window and any remainder
    statistics = None
    metrics = None
    if duration_s is not None:
        # The metrics cover the last full window's length, ending where the run ended.
        rows = tail[tail[:, 0] > stepper.t - window * (1.0 + 1e-9)]
        kind = _FIXED
    else:
        rows = analysed
        kind = detector.kind
        chosen = detector.statistics() if detector.records else []
        metrics = combine([r.metrics for r in chosen]) if chosen else None
        if kind == 'statistical':
            first = chosen[0].metrics
            statistics = {'windows': len(chosen), **{
                f'{label}_pp_m_s2': spread([r.metrics.pairs[i].pp_acceleration_m_s2
                                            for r in chosen])
                for i, label in enumerate(first.labels)}}
    if metrics is None:  # a fixed duration, or no full window: the rows that there are
        if not len(rows):
            rows = tail
        if not len(rows):
            msg = f'the run ({stepper.t:.4g} s) produced no sample'
            raise SimulationError(msg)
        metrics = window_metrics(rows, spec, scenario.firing_hz, band_hz=band_hz)
    solver = dict(stepper.describe(), **stepper.counters())
    return RunResult(scenario, metrics, bool(steady_now), kind if steady_now or kind == _FIXED
                     else None, steady, stepper.t, wall, rows, layout,
                     [r.to_dict() for r in detector.records], statistics, solver)
