"""Periodic steady states by shooting: the period map, damped Newton, Floquet multipliers.

A driveline forced by the engine's firing harmonics (period ``T = 2 pi / Omega``)
that settles without impacts settles on a periodic orbit: a state ``x*`` at the
section ``t = phase (mod T)`` that the exact engine's one-period map carries into
itself, ``P(x*) = x*``.  Instead of simulating until the transient has died out
(the drive-shaft mode decays with a time constant of seconds), shooting solves
that equation by Newton's method with the exact Jacobian of the map, the
monodromy matrix ``M = dP/dx`` (:mod:`rattle_sim.orbits.monodromy`).

* **The map.** :class:`PeriodMap` runs the exact engine over one period from a
  given state (its configuration follows from the state: a friction coupling at
  rest sticks if its constraint force allows) and reads the events of that period.
* **Reduced dimension in stick.** The rate of a coupling that is stuck at the end of
  the period is exactly zero there, so on the orbit it is zero at the section too:
  it is set to zero and left out of the unknowns.
* **Damped Newton.** ``(I - M) dx = P(x) - x`` on the remaining coordinates, scaled
  by the size per coordinate of the states visited; a step that does not lower the
  scaled residual is halved (at most :data:`MAX_HALVINGS` times), and where no halving
  helps, one plain period ``x <- P(x)`` is taken instead.  Convergence is judged in the
  orbit's own size (the run-in's or the neighbour's, and the last period's states),
  never in a scale inflated by a far start; where the Newton correction left is still
  above the tolerance, one more step is taken (:func:`_polish`).
* **The start.** The static point, run in for a few periods (:data:`RUN_IN_PERIODS`),
  whose last period also gives the orbit's size per coordinate and the section's
  phase (the middle of the longest stretch without events, so that no event sits on
  the section), or any state given (a neighbouring orbit).
* **Stability.** The Floquet multipliers are the eigenvalues of ``M`` at the orbit;
  the orbit is asymptotically stable if every ``|mu| < 1``, and its slowest
  transient decays with the time constant ``-T / ln |mu|_max``.
* **The window.** The orbit is recorded over :func:`window_periods` periods at the
  output sample rate, so that its samples fall on the same phases of the period
  as those of a long simulation's window; P-P, impact types and contact statistics
  are the trace metrics of that window (:func:`rattle_sim.solve.trace.window_metrics`).
* **Contact margins.** Per gear mesh, the smallest distance into contact over the
  orbit (``s delta - b/2``, ``s`` the flank the mesh rests on), refined between
  samples by the quintic Hermite interpolant of the exact deflection, rate and
  acceleration: zero where the orbit grazes the backlash, negative once it leaves
  contact.
"""

from dataclasses import dataclass, field
from fractions import Fraction
import math
import time
from typing import Union

import numpy as np

from rattle_sim.errors import ParameterError, SimulationError
from rattle_sim.orbits.monodromy import Monodromy
from rattle_sim.solve import events as ev
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.exact import ExactStepper, static_point

__all__ = ['contact_margins', 'find_orbit', 'MeshMargin', 'PeriodicOrbit', 'PeriodMap',
           'same_model', 'ShootingOptions', 'window_periods']

#: Default largest scaled residual of an accepted orbit: max_i |P(x)_i - x_i| / s_i.
TOLERANCE = 1e-6

#: Periods the static point is run in before Newton starts.
RUN_IN_PERIODS = 2

#: Newton iterations before shooting gives up.
MAX_ITERATIONS = 20

#: Halvings of a Newton step that does not lower the residual.
MAX_HALVINGS = 5

#: A rate scale is at least this fraction of Omega times the coupling's deflection scale
#: (a coupling stuck for the whole period has no rate of its own).
RATE_FLOOR = 1e-6

#: A deflection scale is at least this [rad or m].
DEFLECTION_FLOOR = 1e-12

#: Most periods of the window that samples the orbit like a long simulation.
MAX_WINDOW_PERIODS = 20


@dataclass(frozen=True)
class ShootingOptions:
    """Settings of :func:`find_orbit`.

    :param tolerance: largest scaled residual of a converged orbit
    :param max_iterations: Newton iterations before giving up
    :param run_in_periods: periods run from the static point before Newton starts (at
        least 1: its last period sets the scale and the section's phase)
    """

    tolerance: float = TOLERANCE
    max_iterations: int = MAX_ITERATIONS
    run_in_periods: int = RUN_IN_PERIODS

    def __post_init__(self) -> None:
        """Validate the settings."""
        if not 0.0 < self.tolerance < 1.0:
            raise ParameterError('tolerance', self.tolerance, 'must lie in (0, 1)')
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ParameterError('max_iterations', self.max_iterations,
                                 'must be a whole number >= 1')
        if int(self.run_in_periods) != self.run_in_periods or self.run_in_periods < 1:
            raise ParameterError('run_in_periods', self.run_in_periods,
                                 'must be a whole number >= 1')


def window_periods(period_s: float, sample_dt: float, most: int = MAX_WINDOW_PERIODS) -> int:
    """Return the periods after which the sample grid repeats on the orbit (at most ``most``).

    Over ``q`` periods, where ``T / dt = p / q`` in lowest terms, the samples of a periodic
    orbit fall on every phase a long run's samples ever fall on (the grid ``dt / q``);
    where ``q`` exceeds ``most``, ``most`` periods are taken, like a simulation's window.

    :param period_s: the period T [s]
    :param sample_dt: the sample interval [s]
    :param most: the most periods (the steady state's window length in cycles)
    """
    ratio = Fraction(period_s / sample_dt).limit_denominator(most)
    if abs(float(ratio) - period_s / sample_dt) <= 1e-9 * period_s / sample_dt:
        return max(1, min(int(ratio.denominator), most))
    return most


@dataclass
class MapValue:
    """One evaluation of the period map.

    :param start: the state at the section, as configured (stuck rates zero), shape (2n,)
    :param end: the state one period later, P(start), shape (2n,)
    :param start_code: the mode at the section
    :param end_code: the mode at the end
    :param t0: the section's time [s]
    :param events: the event-log rows of the period
    :param rows: the recorded samples (empty unless recorded)
    """

    start: np.ndarray
    end: np.ndarray
    start_code: int
    end_code: int
    t0: float
    events: np.ndarray
    rows: np.ndarray
    _monodromy: Union[np.ndarray, None] = None


class PeriodMap:
    """The one-period map of a scenario under the exact engine, and its monodromy matrix.

    The stepper runs on from section to section, ``t = (k + phase) T``: each evaluation
    sets the state at the current section and advances one period.

    :param scenario: the resolved scenario
    :param options: engine settings (the sample rate of recorded windows)
    :param phase: the section's phase as a fraction of the period, in [0, 1)
    :ivar static: the scenario's static point [delta_s, 0], shape (2n,)
    """

    def __init__(self, scenario, options: EngineOptions = EngineOptions(), *,
                 phase: float = 0.0) -> None:
        self.scenario = scenario
        self.options = options
        self.stepper = ExactStepper(scenario, options, record_events=True)
        self.static = self.stepper.static
        self.monodromy = Monodromy(self.stepper)
        self.period_s = 2.0 * math.pi / abs(float(scenario.omega))
        self.phase = float(phase) % 1.0
        self.section = 0
        self.evaluations = 0
        self.simulated_s = 0.0
        self._seen = 0
        self._go_to(self.t)

    @property
    def n(self) -> int:
        """Return the number of couplings."""
        return self.stepper.data.n

    @property
    def t(self) -> float:
        """Return the time of the current section [s]."""
        return (self.section + self.phase) * self.period_s

    @property
    def phase_s(self) -> float:
        """Return the section's phase [s] in [0, T)."""
        return self.phase * self.period_s

    def set_scenario(self, scenario) -> None:
        """Change the load (engine speed, torque profile, drags) of the same driveline model.

        The section keeps its phase as a fraction of the (new) period.

        :raises ValueError: if the scenario's model differs (build a new map for it)
        """
        if not same_model(scenario, self.scenario):
            raise ParameterError('scenario', scenario.preset.name,
                                 'changes the driveline model: build a new PeriodMap')
        t = self.stepper.t
        self.scenario = scenario
        self.static = static_point(scenario)
        self.period_s = 2.0 * math.pi / abs(float(scenario.omega))
        self.stepper.set_load(scenario.excitation, scenario.drag_accel)
        self.section = int(math.ceil(t / self.period_s - self.phase - 1e-9))
        self._go_to(self.t)

    def shift_phase(self, phase: float, state: np.ndarray) -> np.ndarray:
        """Move the section to ``phase`` (a fraction of the period); return the state there.

        :param phase: the new section's phase in [0, 1)
        :param state: the state at the current section
        """
        t = self.t
        self.stepper.set_state(np.asarray(state, dtype=float))
        self.phase = float(phase) % 1.0
        self.section = int(math.ceil(t / self.period_s - self.phase - 1e-9))
        if self.t < t + 1e-12 * self.period_s:
            self.section += 1
        self._go_to(self.t)
        return self.stepper.y

    def __call__(self, x: np.ndarray, *, record: bool = False) -> MapValue:
        """Return P(x): one period from state ``x`` at the current section.

        :param x: the state [delta, rate] at the section, shape (2n,)
        :param record: keep the period's samples (``rows``)
        :raises SimulationError: if the engine fails
        """
        t0 = self.t
        self.stepper.set_state(np.asarray(x, dtype=float))
        start = self.stepper.y
        start_code = self.stepper.mode_code
        self.section += 1
        rows = self.stepper.advance(self.t, record=record)
        self.evaluations += 1
        self.simulated_s += self.period_s
        return MapValue(start, self.stepper.y, start_code, self.stepper.mode_code, t0,
                        self._events(), rows)

    def jacobian(self, value: MapValue) -> np.ndarray:
        """Return the monodromy matrix dP/dx of an evaluation (computed once)."""
        if value._monodromy is None:
            value._monodromy = self.monodromy.matrix(value.t0, value.t0 + self.period_s,
                                                     value.start_code, value.start,
                                                     value.events)
        return value._monodromy

    def run(self, x: np.ndarray, periods: int, *, record: bool = True) -> tuple:
        """Run ``periods`` periods from ``x`` at the current section.

        :return: (the state at the end, the rows, the event-log rows)
        """
        t0 = self.t
        self.stepper.set_state(np.asarray(x, dtype=float))
        self.section += int(periods)
        rows = self.stepper.advance(self.t, record=record)
        self.simulated_s += self.t - t0
        return self.stepper.y, rows, self._events()

    def _go_to(self, t: float) -> None:
        """Advance the stepper, unrecorded, to ``t`` [s] (a section)."""
        if t > self.stepper.t:
            start = self.stepper.t
            self.stepper.advance(t, record=False)
            self.simulated_s += t - start
            self._events()

    def _events(self) -> np.ndarray:
        log = self.stepper.event_log()
        new = log[self._seen:]
        self._seen = len(log)
        return new


def same_model(a, b) -> bool:
    """Return True if two scenarios share the driveline model (they may differ in load)."""
    ma, mb = a.model, b.model
    return (a.driveline == b.driveline and np.array_equal(ma.mobility, mb.mobility)
            and np.array_equal(ma.damping, mb.damping)
            and np.array_equal(ma.engine_gain, mb.engine_gain))


@dataclass(frozen=True)
class MeshMargin:
    """The contact margin of one gear mesh over an orbit.

    :param name: the coupling's name
    :param side: +1 if the mesh rests on its drive flank, -1 on its coast flank
    :param margin_m: smallest ``side * delta - b/2`` over the orbit [m] (negative: it left
        contact)
    :param static_m: the same at the static point [m] (the margin of a motionless mesh)
    :param time_s: when the smallest margin occurs [s]
    """

    name: str
    side: int
    margin_m: float
    static_m: float
    time_s: float

    @property
    def relative(self) -> float:
        """Return the margin relative to the static one (1: no motion, 0: grazing)."""
        return self.margin_m / self.static_m if self.static_m > 0.0 else math.nan


def _quintic_minimum(t0, t1, g0, d0, a0, g1, d1, a1) -> tuple:
    """Return (time, value) of the minimum of the quintic Hermite interpolant on [t0, t1].

    The interpolant matches value, slope and curvature at both ends; the slope changes
    sign from negative to non-negative over the interval.
    """
    h = t1 - t0
    # coefficients of p(s), s in [0, 1], from the Hermite basis
    y0, y1 = g0, g1
    v0, v1 = d0 * h, d1 * h
    w0, w1 = a0 * h * h, a1 * h * h
    c = np.array([
        y0, v0, 0.5 * w0,
        -10 * y0 - 6 * v0 - 1.5 * w0 + 10 * y1 - 4 * v1 + 0.5 * w1,
        15 * y0 + 8 * v0 + 1.5 * w0 - 15 * y1 + 7 * v1 - w1,
        -6 * y0 - 3 * v0 - 0.5 * w0 + 6 * y1 - 3 * v1 + 0.5 * w1])
    roots = np.roots((c[1:] * np.arange(1, 6))[::-1])  # of the slope p'(s)
    candidates = np.concatenate(([0.0, 1.0], roots.real[
        (np.abs(roots.imag) < 1e-9) & (roots.real > 0.0) & (roots.real < 1.0)]))
    values = np.polyval(c[::-1], candidates)
    k = int(np.argmin(values))
    return t0 + float(candidates[k]) * h, float(values[k])


def contact_margins(rows: np.ndarray, pmap: PeriodMap) -> list:
    """Return the :class:`MeshMargin` of every gear mesh over recorded rows.

    :param rows: sample rows of the orbit (``SampleLayout``), at least two
    :param pmap: the period map (its stepper's piecewise structure names the meshes, its
        static point gives each mesh's margin at rest)
    """
    data = pmap.stepper.data
    n = data.n
    resting = pmap.static
    margins = []
    for j, kind in enumerate(data.kinds):
        if kind != 'mesh':
            continue
        half = 0.5 * float(data.breakpoints[j, 1] - data.breakpoints[j, 0])
        centre = 0.5 * float(data.breakpoints[j, 1] + data.breakpoints[j, 0])
        delta = rows[:, 1 + j] - centre
        side = 1 if float(np.mean(delta)) >= 0.0 else -1
        g = side * delta - half
        rate = side * rows[:, 1 + n + j]
        accel = side * rows[:, 1 + 2 * n + j]
        i = int(np.argmin(g))
        best_t, best = float(rows[i, 0]), float(g[i])
        for a, b in ((i - 1, i), (i, i + 1)):
            if a < 0 or b >= len(rows) or not (rate[a] <= 0.0 <= rate[b]):
                continue
            t, value = _quintic_minimum(rows[a, 0], rows[b, 0], g[a], rate[a], accel[a],
                                        g[b], rate[b], accel[b])
            if value < best:
                best_t, best = t, value
        static = side * (float(resting[j]) - centre) - half
        margins.append(MeshMargin(data.names[j], side, best, static, best_t))
    return margins


def orbit_scale(rows: np.ndarray, n: int, omega: float) -> np.ndarray:
    """Return the size of each state coordinate over recorded rows: max |x_i(t)|.

    :param rows: sample rows (``SampleLayout``)
    :param n: number of couplings
    :param omega: the firing angular frequency [rad/s] (for the rate floor)
    """
    size = np.max(np.abs(rows[:, 1:1 + 2 * n]), axis=0)
    size[:n] = np.maximum(size[:n], DEFLECTION_FLOOR)
    size[n:] = np.maximum(size[n:], RATE_FLOOR * abs(omega) * size[:n])
    return size


@dataclass
class PeriodicOrbit:
    """A periodic orbit found by shooting, with its stability.

    :param state: the state x* at the section [delta, rate], shape (2n,)
    :param period_s: the period T [s]
    :param phase: the section's phase, a fraction of the period in [0, 1)
    :param converged: whether the scaled residual fell below the tolerance
    :param iterations: Newton steps taken
    :param evaluations: period-map evaluations (Newton steps, halvings, the run-in)
    :param residual: the scaled residual max_i |P(x*)_i - x*_i| / s_i
    :param scale: the size s_i of each coordinate on the orbit, shape (2n,)
    :param monodromy: dP/dx at x*, shape (2n, 2n)
    :param multipliers: its eigenvalues, the Floquet multipliers, largest |mu| first
    :param events: the event-log rows of one period of the orbit
    :param start_code: the mode at the section
    :param simulated_s: simulated time spent [s]
    :param wall_s: wall-clock time spent [s]
    :param history: the scaled residual after each evaluation
    """

    state: np.ndarray
    period_s: float
    phase: float
    converged: bool
    iterations: int
    evaluations: int
    residual: float
    scale: np.ndarray
    monodromy: np.ndarray
    multipliers: np.ndarray
    events: np.ndarray
    start_code: int
    simulated_s: float = 0.0
    wall_s: float = 0.0
    history: list = field(default_factory=list)

    @property
    def max_multiplier(self) -> float:
        """Return the largest Floquet multiplier's modulus |mu|_max."""
        return float(np.abs(self.multipliers[0])) if self.multipliers.size else 0.0

    @property
    def stable(self) -> bool:
        """Return True if every Floquet multiplier lies inside the unit circle."""
        return self.max_multiplier < 1.0

    @property
    def decay_s(self) -> float:
        """Return the slowest transient's decay time -T / ln |mu|_max [s] (inf if unstable)."""
        mu = self.max_multiplier
        if mu <= 0.0:
            return 0.0
        return -self.period_s / math.log(mu) if mu < 1.0 else math.inf

    def event_counts(self) -> dict:
        """Return the events of one period of the orbit, by kind."""
        kinds = self.events[:, 1].astype(int) if len(self.events) else np.array([], int)
        return {ev.EVENT_KINDS[k]: int(np.sum(kinds == k)) for k in sorted(set(kinds))}

    def to_dict(self) -> dict:
        """Return the JSON form (``run --json`` under ``orbit``)."""
        mu = self.multipliers[:4]
        return {'converged': self.converged, 'newton_iterations': self.iterations,
                'period_evaluations': self.evaluations, 'residual': self.residual,
                'max_multiplier': self.max_multiplier, 'decay_s': self.decay_s,
                'stable': self.stable,
                'multipliers': [{'abs': float(abs(m)), 'angle_deg': float(np.degrees(np.angle(m)))}
                                for m in mu],
                'period_s': self.period_s, 'section_phase': self.phase,
                'events_per_period': self.event_counts()}


def _residual(value: MapValue, scale: np.ndarray) -> float:
    return float(np.max(np.abs(value.end - value.start) / scale))


def _update_scale(scale: np.ndarray, value: MapValue, n: int, omega: float) -> np.ndarray:
    """Grow the scale with the states an evaluation visited (its ends and its events)."""
    size = np.maximum(np.abs(value.start), np.abs(value.end))
    if len(value.events):
        size = np.maximum(size, np.abs(value.events[:, 5:]).max(axis=0))
    size[:n] = np.maximum(size[:n], DEFLECTION_FLOOR)
    size[n:] = np.maximum(size[n:], RATE_FLOOR * abs(omega) * size[:n])
    return np.maximum(scale, size) if scale is not None else size


def _stuck_rates(pmap: PeriodMap, code: int) -> np.ndarray:
    """Return the indices of the rates of the couplings stuck in mode ``code``."""
    return pmap.n + np.flatnonzero(pmap.monodromy.stuck(code))


def _newton_step(pmap: PeriodMap, value: MapValue, scale: np.ndarray) -> np.ndarray:
    """Return the Newton step dx for (I - M) dx = P(x) - x on the free coordinates."""
    m = pmap.jacobian(value)
    d = m.shape[0]
    fixed = np.zeros(d, dtype=bool)
    fixed[_stuck_rates(pmap, value.end_code)] = True
    free = ~fixed
    ms = m * (1.0 / scale)[:, None] * scale[None, :]
    rs = (value.end - value.start) / scale
    step = np.zeros(d)
    step[fixed] = -value.start[fixed] / scale[fixed]
    rows = ms[free]
    system = np.eye(rows.shape[0]) - rows[:, free]
    rhs = rs[free] + rows[:, fixed] @ step[fixed]
    try:
        step[free] = np.linalg.solve(system, rhs)
    except np.linalg.LinAlgError:
        step[free] = np.linalg.lstsq(system, rhs, rcond=None)[0]
    return step * scale


def _polish(pmap: PeriodMap, value: MapValue, scale: np.ndarray, residual: float,
            tolerance: float, history: list) -> tuple:
    """Return the converged evaluation, with one more Newton step where it is still far.

    A small residual r = P(x) - x leaves x at the distance (I - M)^-1 r from the orbit,
    up to r / (1 - |mu|) for a multiplier mu near 1: where that Newton correction exceeds
    the tolerance (in the scale), it is taken once (the Jacobian is needed for the
    multipliers anyway), and kept if the residual falls.

    :return: (the evaluation, its scaled residual)
    """
    try:
        step = _newton_step(pmap, value, scale)
    except SimulationError:
        return value, residual
    if not np.max(np.abs(step) / scale) > tolerance:
        return value, residual
    trial = value.start + step
    trial[_stuck_rates(pmap, value.end_code)] = 0.0
    candidate = pmap(trial)
    r = _residual(candidate, scale)
    history.append(r)
    return (candidate, r) if r < residual else (value, residual)


def _gaps_phase(events: np.ndarray, t0: float, period: float) -> Union[float, None]:
    """Return the middle of the longest stretch of a period without events (a phase), or None."""
    if not len(events):
        return None
    times = np.sort((events[:, 0] - t0) % period)
    gaps = np.diff(np.concatenate((times, [times[0] + period])))
    k = int(np.argmax(gaps))
    return float(((t0 + times[k] + 0.5 * gaps[k]) / period) % 1.0)


def find_orbit(pmap: PeriodMap, start: Union[np.ndarray, None] = None, *,
               options: ShootingOptions = ShootingOptions(),
               scale: Union[np.ndarray, None] = None) -> PeriodicOrbit:
    """Find the periodic orbit of ``pmap`` by damped Newton shooting (see the module docstring).

    :param pmap: the period map (its stepper at a section)
    :param start: the starting state at the current section; None runs the static point
        in for ``options.run_in_periods`` periods and moves the section to the middle of
        the longest stretch without events
    :param options: tolerance and iteration limits
    :param scale: the size of each coordinate (default: from the run-in, or from the
        states the iterations visit)
    :return: the orbit (``converged`` False if Newton did not reach the tolerance)
    :raises SimulationError: if the engine fails
    """
    clock = time.perf_counter()
    simulated0, evaluations0 = pmap.simulated_s, pmap.evaluations
    n, omega = pmap.n, float(pmap.scenario.omega)
    if start is None:
        x = pmap.static
        if options.run_in_periods > 1:
            x, _, _ = pmap.run(x, options.run_in_periods - 1, record=False)
        value = pmap(x, record=True)
        found = orbit_scale(value.rows, n, omega) if len(value.rows) else None
        scale = found if scale is None else np.maximum(scale, found)
        phase = _gaps_phase(value.events, value.t0, pmap.period_s)
        x = value.end
        if phase is not None:
            x = pmap.shift_phase(phase, x)
    else:
        x = np.asarray(start, dtype=float).copy()
    size = None if scale is None else scale.copy()  # the orbit's size: run-in or neighbour
    value = pmap(x)
    scale = _update_scale(scale, value, n, omega)
    residual = _residual(value, scale)
    history = [residual]
    iterations = 0
    while (_residual(value, _update_scale(size, value, n, omega)) >= options.tolerance
           and iterations < options.max_iterations):
        iterations += 1
        try:
            step = _newton_step(pmap, value, scale)
        except SimulationError:
            step = value.end - value.start  # no Jacobian (a grazing event): a plain period
        accepted = None
        lam = 1.0
        for _ in range(MAX_HALVINGS + 1):
            trial = value.start + lam * step
            trial[_stuck_rates(pmap, value.end_code)] = 0.0
            candidate = pmap(trial)
            scale = _update_scale(scale, candidate, n, omega)
            r = _residual(candidate, scale)
            history.append(r)
            if r < (1.0 - 1e-4 * lam) * residual:
                accepted = candidate
                residual = r
                break
            lam *= 0.5
        if accepted is None:  # no halving helped: one plain period, x <- P(x)
            accepted = pmap(value.end)
            scale = _update_scale(scale, accepted, n, omega)
            residual = _residual(accepted, scale)
            history.append(residual)
        value = accepted
    # judged in the orbit's own size, not in the merit's scale (which grows with every
    # state a far start visits, and would let a far start pass as converged)
    scale = _update_scale(size, value, n, omega)
    residual = _residual(value, scale)
    if residual < options.tolerance:
        value, residual = _polish(pmap, value, scale, residual, options.tolerance, history)
    try:
        monodromy = pmap.jacobian(value)
        multipliers = np.linalg.eigvals(monodromy)
        multipliers = multipliers[np.argsort(-np.abs(multipliers), kind='stable')]
    except SimulationError:
        monodromy = np.full((2 * n, 2 * n), np.nan)
        multipliers = np.full(2 * n, np.nan)
    return PeriodicOrbit(value.start, pmap.period_s, pmap.phase, residual < options.tolerance,
                         iterations, pmap.evaluations - evaluations0, residual, scale,
                         monodromy, multipliers, value.events, value.start_code,
                         pmap.simulated_s - simulated0, time.perf_counter() - clock, history)
