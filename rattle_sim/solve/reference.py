"""Reference integration with scipy's ``solve_ivp`` on the same model.

The same right-hand side as every engine (:func:`rattle_sim.solve.rhs.rhs`,
on the same packed model), integrated by scipy's RK45 or DOP853, sampled at
the same uniform times, with the accelerations evaluated from the equations
of motion at each sample.  It is slow (the right-hand side runs as plain
Python unless ``compiled_rhs``), and serves as the reference in tests and
accuracy checks.
"""

from typing import Union

import numpy as np
from scipy.integrate import solve_ivp

from rattle_sim.errors import SimulationError
from rattle_sim.jit import njit
from rattle_sim.model.scenario import Scenario
from rattle_sim.solve import rhs as equations
from rattle_sim.solve.dopri import absolute_tolerance
from rattle_sim.solve.trace import fill_row, SampleLayout

__all__ = ['integrate_reference', 'sample_rows']


@njit
def _compiled_rhs(t, y, model):
    out = np.empty(y.shape[0])
    forces = np.empty(y.shape[0] // 2)
    equations.rhs(t, y, out, forces, model)
    return out


def _python_rhs(t, y, model):
    return equations.evaluate(model, t, y)[0]


def sample_rows(model: np.ndarray, times: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Return sample rows (layout of :class:`SampleLayout`) for states at ``times``.

    :param model: the packed model (:func:`rattle_sim.solve.rhs.pack_model`)
    :param times: sample times [s], shape (m,)
    :param states: states, shape (2n, m)
    """
    n = states.shape[0] // 2
    rows = np.empty((len(times), 1 + 4 * n))
    for k, t in enumerate(times):
        y = np.ascontiguousarray(states[:, k])
        deriv, forces = equations.evaluate(model, t, y)
        fill_row(rows[k], 0, t, y, 0, np.concatenate((deriv[n:], forces)), 0, n)
    return rows


def integrate_reference(scenario: Scenario, t_end: float, *, y0: Union[np.ndarray, None] = None,
                        t0: float = 0.0, method: str = 'DOP853', rtol: float = 1e-9,
                        sample_rate_hz: float = 1e5, compiled_rhs: bool = False,
                        max_step: float = 1e-4) -> tuple:
    """Integrate ``scenario`` with scipy and return ``(rows, layout, solution)``.

    Samples are at ``k / sample_rate_hz`` for every k with t0 <= t <= t_end,
    as the engines sample.

    :param scenario: the scenario
    :param t_end: end time [s]
    :param y0: initial state (default: the static point)
    :param t0: start time [s]
    :param method: ``RK45`` (Dormand-Prince 5(4)) or ``DOP853``
    :param rtol: relative tolerance (absolute tolerances scale with it)
    :param sample_rate_hz: output sample rate [Hz]
    :param compiled_rhs: evaluate the right-hand side compiled (numba) for speed
    :param max_step: largest step [s]
    """
    model = equations.pack_model(scenario.model, scenario.excitation, scenario.drag_accel)
    fun = _compiled_rhs if compiled_rhs else _python_rhs
    y0 = scenario.initial_state() if y0 is None else np.asarray(y0, dtype=float)
    dt = 1.0 / sample_rate_hz
    k0 = int(np.ceil(t0 / dt - 1e-9))
    k1 = int(np.floor(t_end / dt + 1e-9))
    times = np.clip(np.arange(k0, k1 + 1) * dt, t0, t_end)
    solution = solve_ivp(fun, (t0, t_end), y0, method=method, t_eval=times, rtol=rtol,
                         atol=absolute_tolerance(scenario.driveline, rtol), max_step=max_step,
                         args=(model,))
    if not solution.success:
        msg = f'solve_ivp failed: {solution.message}'
        raise SimulationError(msg)
    layout = SampleLayout.from_driveline(scenario.driveline)
    return sample_rows(model, solution.t, solution.y), layout, solution
