"""Reference integration with scipy's ``solve_ivp`` on the same model.

This is the numpy/scipy path: the same equations of motion, integrated by
scipy's RK45 or DOP853, sampled at the same uniform times, with the
accelerations evaluated from the equations of motion at each sample.  It is
slow (the right-hand side runs as plain Python unless ``compiled_rhs``), and
serves as the reference in tests and accuracy checks.
"""

from typing import Union

import numpy as np
from scipy.integrate import solve_ivp

from rattle_sim.model.scenario import Scenario
from rattle_sim.solve import kernels
from rattle_sim.solve.jit import njit
from rattle_sim.solve.simulate import absolute_tolerance, SampleLayout


@njit
def _compiled_rhs(t, y, mobility, engine_gain, drag_accel, couplings, clutch_tables,
                  excitation):
    out = np.empty(y.shape[0])
    forces = np.empty(y.shape[0] // 2)
    kernels.relative_rhs(t, y, out, forces, mobility, engine_gain, drag_accel, couplings,
                         clutch_tables, excitation)
    return out


def sample_rows(scenario: Scenario, times: np.ndarray, states: np.ndarray,
                excitation: Union[np.ndarray, None] = None,
                drag_accel: Union[np.ndarray, None] = None) -> np.ndarray:
    """Return sample rows (layout of :class:`SampleLayout`) for states at ``times``.

    :param scenario: the scenario
    :param times: sample times [s], shape (m,)
    :param states: states, shape (2n, m)
    """
    model = scenario.model
    excitation = scenario.excitation if excitation is None else excitation
    drag_accel = scenario.drag_accel if drag_accel is None else drag_accel
    n = model.n
    rows = np.empty((len(times), 1 + 4 * n))
    out = np.empty(2 * n)
    forces = np.empty(n)
    for k, t in enumerate(times):
        y = np.ascontiguousarray(states[:, k])
        kernels.relative_rhs(t, y, out, forces, model.mobility, model.engine_gain, drag_accel,
                             model.couplings, model.clutch_tables, excitation)
        rows[k, 0] = t
        rows[k, 1:1 + 2 * n] = y
        rows[k, 1 + 2 * n:1 + 3 * n] = out[n:]
        rows[k, 1 + 3 * n:] = forces
    return rows


def integrate_reference(scenario: Scenario, t_end: float, *, y0: Union[np.ndarray, None] = None,
                        t0: float = 0.0, method: str = 'DOP853', rtol: float = 1e-9,
                        sample_rate_hz: float = 1e5, compiled_rhs: bool = False,
                        max_step: float = 1e-4) -> tuple:
    """Integrate ``scenario`` with scipy and return ``(rows, layout, solution)``.

    Samples are at ``k / sample_rate_hz`` for every k with t0 <= t <= t_end,
    as in :class:`rattle_sim.solve.simulate.Integrator`.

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
    model = scenario.model
    args = (model.mobility, model.engine_gain, scenario.drag_accel, model.couplings,
            model.clutch_tables, scenario.excitation)
    if compiled_rhs:
        def fun(t, y):
            return _compiled_rhs(t, y, *args)
    else:
        def fun(t, y):
            return model.rhs(t, y, scenario.excitation, scenario.drag_accel)
    y0 = scenario.initial_state() if y0 is None else np.asarray(y0, dtype=float)
    dt = 1.0 / sample_rate_hz
    k0 = int(np.ceil(t0 / dt - 1e-9))
    k1 = int(np.floor(t_end / dt + 1e-9))
    times = np.clip(np.arange(k0, k1 + 1) * dt, t0, t_end)
    solution = solve_ivp(fun, (t0, t_end), y0, method=method, t_eval=times, rtol=rtol,
                         atol=absolute_tolerance(scenario, rtol), max_step=max_step)
    if not solution.success:
        raise RuntimeError(f'solve_ivp failed: {solution.message}')
    layout = SampleLayout(tuple(scenario.driveline.coupling_names))
    return sample_rows(scenario, solution.t, solution.y), layout, solution
