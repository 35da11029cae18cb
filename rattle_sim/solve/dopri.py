"""Dormand-Prince 5(4) integration of the relative-coordinate model, compiled with numba.

This is the paper's integrator (ref. 31): the explicit embedded Runge-Kutta
pair of Dormand & Prince with FSAL, a PI step-size controller and the
fourth-order continuous extension of Hairer, Norsett & Wanner for output at
uniform sample times.  The right-hand side is the one of
:mod:`rattle_sim.solve.rhs`, on its packed model (the engine phase of each
stage is rotated from the step's start, see :func:`rotate_phase`); at every
output sample it is evaluated once more, so the reported accelerations come
from the equations of motion, not from differencing.

This is the smoothed-sigma reference engine (``--engine dopri5``):
:class:`DopriStepper` is its stepper for :func:`rattle_sim.solve.simulate.simulate`
and the node.

The error norm is Hairer's RMS norm with the scale
``atol_i + rtol * max(|y_i|, |ynew_i|, peak_i)``, where ``peak_i`` is the
running peak of ``|y_i|`` with a memory of :data:`PEAK_MEMORY`: the relative
tolerance of an oscillating component (a mesh rate, which sets most step
sizes) refers to its recent amplitude, not to its value at a zero crossing.

Without numba the same code runs as plain Python (slowly); the reference
path for tests is :mod:`rattle_sim.solve.reference` (scipy ``solve_ivp``).
"""

import math

import numpy as np

from rattle_sim.errors import SimulationError
from rattle_sim.jit import jitable, njit
from rattle_sim.solve import rhs as equations
from rattle_sim.solve.stepper import Stepper
from rattle_sim.solve.trace import fill_row

__all__ = ['absolute_tolerance', 'DopriStepper', 'integrate_packed', 'rotate_phase']

# Butcher tableau of DOPRI5.
C2, C3, C4, C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63, A64, A65 = (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0,
                           -5103.0 / 18656.0)
A71, A73, A74, A75, A76 = (35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0,
                           11.0 / 84.0)
# Error coefficients b - b_hat.
E1, E3, E4, E5, E6, E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0,
                          22.0 / 525.0, -1.0 / 40.0)
# Dense output coefficients (Hairer, Norsett & Wanner, dopri5 CONTD5).
D1, D3, D4, D5, D6, D7 = (-12715105075.0 / 11282082432.0, 87487479700.0 / 32700410799.0,
                          -10690763975.0 / 1880347072.0, 701980252875.0 / 199316789632.0,
                          -1453857185.0 / 822651844.0, 69997945.0 / 29380423.0)

#: Step-size controller constants (Hairer's dopri5 defaults).
SAFETY = 0.9
FACTOR_MIN = 0.2
FACTOR_MAX = 10.0
PI_BETA = 0.04

#: Memory of the running peak |y_i| that the relative tolerance refers to [s]
#: (the peak decays by exp(-h / PEAK_MEMORY) per step; a few firing cycles).
PEAK_MEMORY = 0.05

#: Smallest step relative to max(1, |t|) before the integrator gives up.
MIN_STEP_RELATIVE = 1e-15

#: Status codes returned by :func:`integrate`.
STATUS_OK = 0
STATUS_MAX_STEPS = 1
STATUS_STEP_UNDERFLOW = 2

#: Indices of the statistics array.
STAT_NFEV = 0
STAT_NSTEP = 1
STAT_NREJECT = 2

#: Largest rotation angle [rad] for which :func:`rotate_phase` uses its Taylor series.
SMALL_ANGLE = 0.1

#: Default relative tolerance.
DEFAULT_RTOL = 1e-6

#: Displacement scales that set the absolute tolerances [rad, m].
ANGLE_SCALE = 1e-2
MESH_SCALE = 1e-6

#: Rate scales that set the absolute tolerances [rad/s, m/s].  The mesh rate
#: floor is what keeps small-amplitude ringing (the DMF cells, P-P ~ 0.1 m/s^2)
#: within 1 % of the converged P-P; larger motion is governed by the relative
#: tolerance on the running peak.
ANGULAR_RATE_SCALE = 1.0
MESH_RATE_SCALE = 1e-4

#: Largest integration step [s].
DEFAULT_MAX_STEP = 1e-4

#: Step budget per second of simulated time, a guard against runaway runs.
MAX_STEPS_PER_SECOND = 20_000_000


@jitable
def rotate_phase(cos_a, sin_a, angle):
    """Return ``(cos(a + angle), sin(a + angle))`` from ``cos a``, ``sin a``.

    For ``|angle| <= SMALL_ANGLE`` the cosine and sine of ``angle`` come from
    their Taylor series to x^8 and x^9 (truncation below 3e-17), else from libm.

    :param cos_a: cos a
    :param sin_a: sin a
    :param angle: rotation [rad]
    """
    if abs(angle) <= SMALL_ANGLE:
        x2 = angle * angle
        c = 1.0 - 0.5 * x2 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0)))
        s = angle * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0))))
    else:
        c = math.cos(angle)
        s = math.sin(angle)
    return cos_a * c - sin_a * s, sin_a * c + cos_a * s


@njit
def _write_sample(row, t, cos_phase, sin_phase, y, model, outputs):
    """Write the sample row at time t [s] (engine phase given as its cos and sin).

    :param outputs: scratch for the derivative [rate, accel] and the forces, shape (3n,)
    """
    n2 = y.shape[0]
    equations.rhs_at_phase(cos_phase, sin_phase, y, outputs[:n2], outputs[n2:], model)
    fill_row(row, 0, t, y, 0, outputs, n2 // 2, n2 // 2)


@njit
def integrate_packed(t, y, t_end, h, rtol, atol, h_max, sample_dt, k_first, samples, stats,
                     max_steps, peak, model):
    """Integrate from ``t`` to ``t_end`` in place; return ``(h_next, n_samples, status)``.

    Samples are taken at the global times ``k * sample_dt`` for
    ``k = k_first, k_first + 1, ...`` up to ``t_end`` and written to
    consecutive rows of ``samples`` (see :class:`rattle_sim.solve.trace.SampleLayout`).

    :param t: start time [s]
    :param y: state [delta, rate], shape (2n,), overwritten with y(t_end)
    :param t_end: end time [s]
    :param h: first trial step [s] (e.g. the h_next of the previous call)
    :param rtol: relative tolerance
    :param atol: absolute tolerance per state component, shape (2n,)
    :param h_max: largest step [s]
    :param sample_dt: output sample interval [s]
    :param k_first: index of the first output sample
    :param samples: output rows, shape (>= n_samples, 1 + 4n)
    :param stats: counters [nfev, nstep, nreject], incremented in place
    :param max_steps: the most steps (accepted and rejected) in this call
    :param peak: running peak |y_i| of the error scale, shape (2n,), updated in place
    :param model: packed model (:func:`rattle_sim.solve.rhs.pack_model`)
    """
    n2 = y.shape[0]
    n = n2 // 2
    k1 = np.empty(n2)
    k2 = np.empty(n2)
    k3 = np.empty(n2)
    k4 = np.empty(n2)
    k5 = np.empty(n2)
    k6 = np.empty(n2)
    k7 = np.empty(n2)
    ytmp = np.empty(n2)
    ynew = np.empty(n2)
    ysample = np.empty(n2)
    outputs = np.empty(n2 + n)
    forces = np.empty(n)
    omega = equations.excitation_omega(model)
    equations.rhs(t, y, k1, forces, model)
    stats[STAT_NFEV] += 1
    n_samples = 0
    k_next = k_first
    t_next = k_next * sample_dt
    # A sample due exactly at the start time is written from the initial state.
    if t_next <= t and n_samples < samples.shape[0]:
        _write_sample(samples[0], t, np.cos(omega * t), np.sin(omega * t), y, model, outputs)
        n_samples = 1
        k_next += 1
        t_next = k_next * sample_dt
    err_old = 1e-4
    rejected = False
    steps = 0
    h = min(abs(h), h_max)
    if h <= 0.0:
        h = 1e-7
    while t < t_end:
        if steps >= max_steps:
            return h, n_samples, STATUS_MAX_STEPS
        steps += 1
        if h < MIN_STEP_RELATIVE * max(1.0, abs(t)):
            return h, n_samples, STATUS_STEP_UNDERFLOW
        h_try = h
        last = False
        # Stretch the step by up to 1 % to land on t_end rather than leave a sliver
        # (which rounding would otherwise make arbitrarily small).
        if t + 1.01 * h_try >= t_end:
            h_try = t_end - t
            last = True
        # Engine phase at the stage times, rotated from the step's start.
        phase = omega * t
        cos0 = np.cos(phase)
        sin0 = np.sin(phase)
        for i in range(n2):
            ytmp[i] = y[i] + h_try * A21 * k1[i]
        cos_s, sin_s = rotate_phase(cos0, sin0, omega * C2 * h_try)
        equations.rhs_at_phase(cos_s, sin_s, ytmp, k2, forces, model)
        for i in range(n2):
            ytmp[i] = y[i] + h_try * (A31 * k1[i] + A32 * k2[i])
        cos_s, sin_s = rotate_phase(cos0, sin0, omega * C3 * h_try)
        equations.rhs_at_phase(cos_s, sin_s, ytmp, k3, forces, model)
        for i in range(n2):
            ytmp[i] = y[i] + h_try * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i])
        cos_s, sin_s = rotate_phase(cos0, sin0, omega * C4 * h_try)
        equations.rhs_at_phase(cos_s, sin_s, ytmp, k4, forces, model)
        for i in range(n2):
            ytmp[i] = y[i] + h_try * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i])
        cos_s, sin_s = rotate_phase(cos0, sin0, omega * C5 * h_try)
        equations.rhs_at_phase(cos_s, sin_s, ytmp, k5, forces, model)
        for i in range(n2):
            ytmp[i] = y[i] + h_try * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i]
                                      + A65 * k5[i])
        cos_s, sin_s = rotate_phase(cos0, sin0, omega * h_try)
        equations.rhs_at_phase(cos_s, sin_s, ytmp, k6, forces, model)
        for i in range(n2):
            ynew[i] = y[i] + h_try * (A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i]
                                      + A76 * k6[i])
        equations.rhs_at_phase(cos_s, sin_s, ynew, k7, forces, model)
        stats[STAT_NFEV] += 6
        err = 0.0
        for i in range(n2):
            scale = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]), peak[i])
            e = h_try * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i]
                         + E7 * k7[i]) / scale
            err += e * e
        err = np.sqrt(err / n2)
        if not np.isfinite(err):
            err = 1e10
        fac11 = err ** (0.2 - PI_BETA * 0.75)
        if err <= 1.0:
            fac = fac11 / err_old ** PI_BETA
            fac = max(1.0 / FACTOR_MAX, min(1.0 / FACTOR_MIN, fac / SAFETY))
            h_new = h_try / fac
            if rejected:
                h_new = min(h_new, h_try)
            err_old = max(err, 1e-4)
            # Dense output at every sample inside (t, t + h_try].
            t_new = t + h_try
            while t_next <= t_new and n_samples < samples.shape[0]:
                theta = (t_next - t) / h_try
                theta1 = 1.0 - theta
                for i in range(n2):
                    dy = ynew[i] - y[i]
                    bspl = h_try * k1[i] - dy
                    r4 = dy - h_try * k7[i] - bspl
                    r5 = h_try * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i]
                                  + D6 * k6[i] + D7 * k7[i])
                    ysample[i] = y[i] + theta * (dy + theta1 * (bspl + theta * (r4 + theta1 * r5)))
                cos_s, sin_s = rotate_phase(cos0, sin0, omega * (t_next - t))
                _write_sample(samples[n_samples], t_next, cos_s, sin_s, ysample, model,
                              outputs)
                stats[STAT_NFEV] += 1
                n_samples += 1
                k_next += 1
                t_next = k_next * sample_dt
            decay = np.exp(-h_try / PEAK_MEMORY)
            for i in range(n2):
                y[i] = ynew[i]
                k1[i] = k7[i]
                peak[i] = max(abs(ynew[i]), decay * peak[i])
            t = t_end if last else t_new
            stats[STAT_NSTEP] += 1
            rejected = False
            if not last or h_new < h:
                h = min(h_new, h_max)
        else:
            h = h_try / min(1.0 / FACTOR_MIN, fac11 / SAFETY)
            rejected = True
            stats[STAT_NREJECT] += 1
    return h, n_samples, STATUS_OK


def absolute_tolerance(driveline, rtol: float) -> np.ndarray:
    """Return the per-component absolute tolerance for ``rtol``, shape (2n,)."""
    mesh = np.array([c.translational for c in driveline.couplings])
    disp = np.where(mesh, MESH_SCALE, ANGLE_SCALE)
    rate = np.where(mesh, MESH_RATE_SCALE, ANGULAR_RATE_SCALE)
    return rtol * np.concatenate((disp, rate))


class DopriStepper(Stepper):
    """The smoothed model integrated by compiled DOPRI5: the reference engine's stepper.

    It advances the relative state in place and returns uniformly sampled rows
    (see :class:`rattle_sim.solve.trace.SampleLayout`); its load (engine
    excitation and drags) may change between calls, which is how the node
    switches between WOT and coast live.

    :param scenario: the resolved scenario (model, load, initial state)
    :param options: :class:`rattle_sim.solve.engines.EngineOptions` (``rtol``,
        ``sample_rate_hz``, ``compiled``: False runs the same code as plain Python)
    :param max_step: largest step [s]
    """

    #: Engine name, as ``--engine`` spells it.
    name = 'dopri5'

    #: RHS evaluations, accepted steps, rejected steps (``counts``, in that order).
    COUNTERS = ('nfev', 'nstep', 'nreject')

    #: The kernel samples every row either way: ``record`` only decides what is returned.
    SAMPLES_UNRECORDED = True

    def __init__(self, scenario, options, *, max_step: float = DEFAULT_MAX_STEP) -> None:
        super().__init__(scenario, options)
        self.rtol = float(options.rtol)
        self.atol = absolute_tolerance(scenario.driveline, options.rtol)
        self.max_step = float(max_step)
        self.y = scenario.initial_state()
        self.h = 1e-6
        self.peak = np.zeros_like(self.y)
        self.set_load(scenario.excitation, scenario.drag_accel)
        self._integrate = integrate_packed if options.compiled else getattr(
            integrate_packed, 'py_func', integrate_packed)

    def set_load(self, excitation: np.ndarray, drag_accel: np.ndarray) -> None:
        """Change the engine excitation and drags from the next step on."""
        self.packed = equations.pack_model(self.model, excitation, drag_accel)

    def _step_impl(self, t_end: float, record: bool, rows: np.ndarray) -> int:
        """Integrate to ``t_end``, sampling every row; return the rows written.

        :raises SimulationError: on a step-size underflow or an exhausted step budget
        """
        budget = int(MAX_STEPS_PER_SECOND * (t_end - self.t)) + 10_000
        h, count, status = self._integrate(
            self.t, self.y, t_end, self.h, self.rtol, self.atol, self.max_step, self.sample_dt,
            self.k_next, rows, self.counts, budget, self.peak, self.packed)
        if status != STATUS_OK or not np.all(np.isfinite(self.y)):
            what = {STATUS_MAX_STEPS: 'step budget exhausted',
                    STATUS_STEP_UNDERFLOW: 'step size underflow'}.get(status, 'non-finite state')
            msg = f'integration failed at t = {self.t:.6f} s: {what}'
            raise SimulationError(msg)
        self.h = h
        self.k_next += count
        return count

    def describe(self) -> dict:
        """Return the engine's settings (JSON-ready)."""
        return {'method': self.name, 'rtol': self.rtol, 'sample_rate_hz': self.sample_rate_hz}

    @property
    def nfev(self) -> int:
        """Return the number of right-hand-side evaluations so far."""
        return int(self.counts[STAT_NFEV])

    @property
    def nstep(self) -> int:
        """Return the number of accepted steps so far."""
        return int(self.counts[STAT_NSTEP])

    @property
    def nreject(self) -> int:
        """Return the number of rejected steps so far."""
        return int(self.counts[STAT_NREJECT])
