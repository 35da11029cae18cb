"""Time integration of a scenario: a stateful integrator and steady-state runs.

:class:`Integrator` advances the relative-coordinate state with the compiled
Dormand-Prince integrator, producing uniformly sampled rows (time,
displacements, rates, accelerations from the equations of motion, forces).
Its load (engine excitation and drags) may change between calls, which is
how the node switches between WOT and coast live.

:func:`simulate` runs windows of N firing cycles until the P-P accelerations
of successive windows agree (or for a fixed duration) and reports the rattle
metrics of the last window.
"""

from dataclasses import dataclass, field
import time
from typing import Callable, Union

import numpy as np

from rattle_sim.errors import ParameterError, SimulationError
from rattle_sim.model.scenario import Scenario
from rattle_sim.solve import dopri
from rattle_sim.solve import kernels
from rattle_sim.solve.trace import gear_metrics, GearMetrics, relative_change

#: Default output sample rate [Hz]; resolves the ~4.5 kHz impact ringing (see README).
DEFAULT_SAMPLE_RATE_HZ = 100_000.0

#: Default relative tolerance of the integrator.
DEFAULT_RTOL = 1e-6

#: Displacement scales that set the absolute tolerances [rad, m].
ANGLE_SCALE = 1e-2
MESH_SCALE = 1e-6

#: Rate scales that set the absolute tolerances [rad/s, m/s].  The mesh rate
#: floor is what keeps small-amplitude ringing (the DMF cells, P-P ~ 0.1 m/s^2)
#: within 1 % of the converged P-P; larger motion is governed by the relative
#: tolerance on the running peak (see :mod:`rattle_sim.solve.dopri`).
ANGULAR_RATE_SCALE = 1.0
MESH_RATE_SCALE = 1e-4

#: Largest integration step [s].
DEFAULT_MAX_STEP = 1e-4

#: Step budget per second of simulated time, a guard against runaway runs.
MAX_STEPS_PER_SECOND = 20_000_000


#: The integrator failed (step underflow or step budget exhausted).
IntegrationError = SimulationError


@dataclass(frozen=True)
class SampleLayout:
    """Column layout of sample rows: t, then delta, rate, accel and force per coupling.

    :param names: coupling names in relative-coordinate order
    """

    names: tuple

    FIELDS = ('delta', 'rate', 'accel', 'force')

    @property
    def n(self) -> int:
        """Return the number of couplings."""
        return len(self.names)

    @property
    def width(self) -> int:
        """Return the number of columns."""
        return dopri.sample_fields(self.n)

    def column(self, name: str, quantity: str) -> int:
        """Return the column of ``quantity`` (delta, rate, accel, force) of coupling ``name``."""
        return 1 + self.FIELDS.index(quantity) * self.n + self.names.index(name)

    def column_names(self) -> list:
        """Return a label per column, e.g. ``engaged_mesh.accel``."""
        return ['t'] + [f'{name}.{q}' for q in self.FIELDS for name in self.names]


def absolute_tolerance(scenario: Scenario, rtol: float) -> np.ndarray:
    """Return the per-component absolute tolerance for ``rtol``, shape (2n,)."""
    mesh = np.array([c.is_mesh for c in scenario.driveline.couplings])
    disp = np.where(mesh, MESH_SCALE, ANGLE_SCALE)
    rate = np.where(mesh, MESH_RATE_SCALE, ANGULAR_RATE_SCALE)
    return rtol * np.concatenate((disp, rate))


class Integrator:
    """Stateful Dormand-Prince integration of one scenario.

    :param scenario: the resolved scenario (model, load, initial state)
    :param rtol: relative tolerance
    :param sample_rate_hz: output sample rate [Hz]
    :param max_step: largest step [s]
    :param compiled: use the numba-compiled integrator (False runs the same
        code as plain Python, for tests without numba)
    """

    def __init__(self, scenario: Scenario, *, rtol: float = DEFAULT_RTOL,
                 sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                 max_step: float = DEFAULT_MAX_STEP, compiled: bool = True) -> None:
        if not rtol > 0.0:
            raise ValueError(f'rtol must be positive, got {rtol!r}')
        if not sample_rate_hz > 0.0:
            raise ValueError(f'sample_rate_hz must be positive, got {sample_rate_hz!r}')
        self.scenario = scenario
        self.model = scenario.model
        self.layout = SampleLayout(tuple(scenario.driveline.coupling_names))
        self.rtol = float(rtol)
        self.atol = absolute_tolerance(scenario, rtol)
        self.sample_dt = 1.0 / float(sample_rate_hz)
        self.max_step = float(max_step)
        self.t = 0.0
        self.y = scenario.initial_state()
        self.h = 1e-6
        self.k_next = 0
        self.stats = np.zeros(3, dtype=np.int64)
        self.peak = np.zeros_like(self.y)
        self.excitation = scenario.excitation
        self.drag_accel = scenario.drag_accel
        self._pack()
        self._integrate = dopri.integrate_packed if compiled else getattr(
            dopri.integrate_packed, 'py_func', dopri.integrate_packed)

    @property
    def sample_rate_hz(self) -> float:
        """Return the output sample rate [Hz]."""
        return 1.0 / self.sample_dt

    def set_load(self, excitation: np.ndarray, drag_accel: np.ndarray) -> None:
        """Change the engine excitation and drags from the next step on."""
        self.excitation = np.ascontiguousarray(excitation, dtype=float)
        self.drag_accel = np.ascontiguousarray(drag_accel, dtype=float)
        if not kernels.pack_load(self.packed, self.drag_accel, self.excitation):
            self._pack()

    def _pack(self) -> None:
        """Rebuild the packed model of the compiled integrator from the current load."""
        m = self.model
        self.packed = kernels.pack_model(m.mobility, m.engine_gain, self.drag_accel,
                                         m.couplings, m.clutch_tables, self.excitation)

    def advance(self, t_end: float) -> np.ndarray:
        """Integrate to ``t_end`` [s] and return the new sample rows, shape (m, width)."""
        if t_end <= self.t:
            return np.empty((0, self.layout.width))
        capacity = int(np.floor(t_end / self.sample_dt)) - self.k_next + 2
        rows = np.empty((max(capacity, 1), self.layout.width))
        budget = int(MAX_STEPS_PER_SECOND * (t_end - self.t)) + 10_000
        h, count, status = self._integrate(
            self.t, self.y, t_end, self.h, self.rtol, self.atol, self.max_step, self.sample_dt,
            self.k_next, rows, self.stats, budget, self.peak, self.packed)
        if status != dopri.STATUS_OK:
            what = 'step budget exhausted' if status == dopri.STATUS_MAX_STEPS else \
                'step size underflow'
            raise IntegrationError(f'integration failed at t = {self.t:.6f} s: {what}')
        self.t = t_end
        self.h = h
        self.k_next += count
        return rows[:count]

    @property
    def nfev(self) -> int:
        """Return the number of right-hand-side evaluations so far."""
        return int(self.stats[dopri.STAT_NFEV])

    @property
    def nstep(self) -> int:
        """Return the number of accepted steps so far."""
        return int(self.stats[dopri.STAT_NSTEP])

    @property
    def nreject(self) -> int:
        """Return the number of rejected steps so far."""
        return int(self.stats[dopri.STAT_NREJECT])


def warm_up() -> float:
    """Compile (or load from cache) the integrator; return the time it took [s]."""
    from rattle_sim.model.scenario import build_scenario
    start = time.perf_counter()
    integrator = Integrator(build_scenario('clutch_c', 'wot', 1800.0), sample_rate_hz=1e4)
    integrator.advance(1e-4)
    return time.perf_counter() - start


@dataclass(frozen=True)
class SteadyState:
    """Steady-state detection options.

    :param cycles: firing cycles per window N
    :param tolerance: relative agreement of successive windows' P-P
    :param max_duration_s: give up (unconverged) after this much simulated time [s]
    """

    cycles: int = 20
    tolerance: float = 0.01
    max_duration_s: float = 6.0

    def __post_init__(self) -> None:
        """Validate the options."""
        if self.cycles < 1:
            raise ValueError(f'cycles must be >= 1, got {self.cycles!r}')
        if not self.tolerance > 0.0:
            raise ValueError(f'tolerance must be positive, got {self.tolerance!r}')
        if not self.max_duration_s > 0.0:
            raise ValueError(f'max_duration_s must be positive, got {self.max_duration_s!r}')


@dataclass
class RunResult:
    """The outcome of :func:`simulate`.

    ``samples`` holds the rows of the last window, on which all metrics are
    computed; ``windows`` lists the P-P of every window for inspection.
    """

    scenario: Scenario
    engaged: GearMetrics
    unloaded: GearMetrics
    clutch_deflection_range_rad: tuple
    clutch_torque_range_nm: tuple
    converged: bool
    simulated_s: float
    wall_s: float
    samples: np.ndarray
    layout: SampleLayout
    windows: list = field(default_factory=list)
    nfev: int = 0
    nstep: int = 0
    nreject: int = 0
    rtol: float = DEFAULT_RTOL
    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ
    window_s: float = 0.0

    @property
    def real_time_factor(self) -> float:
        """Return simulated seconds per wall-clock second."""
        return self.simulated_s / self.wall_s if self.wall_s > 0 else float('inf')

    def to_dict(self) -> dict:
        """Return the JSON form (keys as documented for ``rattle-sim run --json``)."""
        s = self.scenario
        return {
            'preset': s.preset.name, 'condition': s.condition, 'rpm': s.rpm,
            'throttle': s.throttle,
            'engaged': self.engaged.to_dict(), 'unloaded': self.unloaded.to_dict(),
            'clutch': {'deflection_min_rad': self.clutch_deflection_range_rad[0],
                       'deflection_max_rad': self.clutch_deflection_range_rad[1],
                       'torque_min_nm': self.clutch_torque_range_nm[0],
                       'torque_max_nm': self.clutch_torque_range_nm[1]},
            'converged': self.converged, 'simulated_s': self.simulated_s,
            'wall_s': self.wall_s, 'real_time_factor': self.real_time_factor,
            'window_s': self.window_s,
            'windows': self.windows,
            'solver': {'method': 'dopri5', 'rtol': self.rtol,
                       'sample_rate_hz': self.sample_rate_hz, 'nfev': self.nfev,
                       'nstep': self.nstep, 'nreject': self.nreject},
            'damping': dict(zip(s.driveline.coupling_names, map(float, s.damping))),
        }


def window_metrics(scenario: Scenario, rows: np.ndarray, layout: SampleLayout,
                   n_cycles: float) -> tuple:
    """Return (engaged, unloaded) :class:`GearMetrics` of sample ``rows``."""
    result = []
    for name in ('engaged_mesh', 'unloaded_mesh'):
        result.append(gear_metrics(rows[:, layout.column(name, 'delta')],
                                   rows[:, layout.column(name, 'accel')],
                                   scenario.half_backlash(name), n_cycles))
    return tuple(result)


#: Names of the engines that :func:`simulate` can run.
ENGINE_NAMES = ('dopri5',)

#: The engine :func:`simulate` uses unless told otherwise.
DEFAULT_ENGINE = 'dopri5'


def simulate(scenario: Scenario, *, engine: str = DEFAULT_ENGINE,
             duration_s: Union[float, None] = None, steady: SteadyState = SteadyState(),
             rtol: float = DEFAULT_RTOL,
             sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ, compiled: bool = True,
             progress: Union[Callable[[float, str], None], None] = None) -> RunResult:
    """Simulate ``scenario`` from its static point and return the steady-state metrics.

    With ``duration_s`` the run lasts exactly that long and the metrics cover
    its last window; otherwise it stops when two successive windows' P-P
    agree within ``steady.tolerance`` or at ``steady.max_duration_s``.

    :param scenario: the resolved scenario
    :param engine: one of :data:`ENGINE_NAMES`
    :param duration_s: fixed simulated duration [s], or None for steady-state detection
    :param steady: window and convergence options
    :param rtol: integrator relative tolerance
    :param sample_rate_hz: output sample rate [Hz]
    :param compiled: use the numba-compiled integrator
    :param progress: optional callback(fraction done, message)
    """
    if engine not in ENGINE_NAMES:
        raise ParameterError('engine', engine, f'must be one of {list(ENGINE_NAMES)}')
    integrator = Integrator(scenario, rtol=rtol, sample_rate_hz=sample_rate_hz,
                            compiled=compiled)
    window = steady.cycles / scenario.firing_hz
    end = duration_s if duration_s is not None else steady.max_duration_s
    if not end > 0.0:
        raise ValueError(f'duration must be positive, got {end!r}')
    layout = integrator.layout
    windows = []
    converged = False
    previous = rows = np.empty((0, layout.width))
    start = time.perf_counter()
    k = 0
    while integrator.t < end - 1e-12:
        k += 1
        t_end = min(k * window, end)
        previous, rows = rows, integrator.advance(t_end)
        if t_end - (k - 1) * window < window * (1.0 - 1e-9):
            break  # a trailing partial window: it only completes the last full window
        engaged, unloaded = window_metrics(scenario, rows, layout, steady.cycles)
        windows.append({'t_end_s': t_end, 'engaged_pp_m_s2': engaged.pp_acceleration_m_s2,
                        'unloaded_pp_m_s2': unloaded.pp_acceleration_m_s2})
        if progress is not None:
            progress(t_end / end, f't = {t_end:.3f} s, P-P engaged '
                     f'{engaged.pp_acceleration_m_s2:.4g}, unloaded '
                     f'{unloaded.pp_acceleration_m_s2:.4g} m/s^2')
        if len(windows) >= 2:
            a, b = windows[-1], windows[-2]
            agree = all(relative_change(a[key], b[key]) <= steady.tolerance
                        for key in ('engaged_pp_m_s2', 'unloaded_pp_m_s2'))
            if duration_s is None and agree:
                converged = True
                break
            converged = agree
    wall = time.perf_counter() - start
    # The metrics cover the last full window's length, ending where the run ended.
    rows = np.concatenate((previous, rows))
    rows = rows[rows[:, 0] > integrator.t - window * (1.0 + 1e-9)] if len(rows) else rows
    engaged, unloaded = window_metrics(scenario, rows, layout,
                                       (rows[-1, 0] - rows[0, 0]) * scenario.firing_hz
                                       if len(rows) > 1 else 0.0)
    d = rows[:, layout.column('clutch_damper', 'delta')] if len(rows) else np.zeros(1)
    f = rows[:, layout.column('clutch_damper', 'force')] if len(rows) else np.zeros(1)
    return RunResult(scenario, engaged, unloaded, (float(d.min()), float(d.max())),
                     (float(f.min()), float(f.max())), converged, integrator.t, wall, rows,
                     layout, windows, integrator.nfev, integrator.nstep, integrator.nreject,
                     rtol, sample_rate_hz, window)
