"""The compiled DOPRI5 engine against scipy's solve_ivp on the same equations (reference.py)."""

import numpy as np
import pytest

from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.dopri import DopriStepper
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.reference import integrate_reference
from rattle_sim.solve.trace import classify_impact, peak_to_peak

MESHES = ('engaged_mesh', 'unloaded_mesh')


def _by_time(rows: np.ndarray, times: np.ndarray) -> np.ndarray:
    index = np.searchsorted(rows[:, 0], times - 1e-12)
    np.testing.assert_allclose(rows[index, 0], times, rtol=0.0, atol=1e-12)
    return rows[index]


@pytest.mark.parametrize('preset', ['clutch_a', 'clutch_c'])
def test_compiled_integrator_and_scipy_rk45_agree_on_pp_and_impact_type(preset: str) -> None:
    """From the same state at 0.3 s, 20 ms of each path agree: P-P within 0.5%, same impacts."""
    scenario = build_scenario(preset, 'wot', 1800.0)
    integrator = DopriStepper(scenario, EngineOptions(rtol=1e-9))
    integrator.advance(0.3)
    y0 = integrator.y.copy()
    compiled = integrator.advance(0.32)
    reference, layout, solution = integrate_reference(scenario, 0.32, y0=y0, t0=0.3, rtol=1e-9,
                                                      method='RK45', compiled_rhs=True)
    assert solution.success
    reference = _by_time(reference, compiled[:, 0])
    impacts = set()
    for name in MESHES:
        accel = layout.column(name, 'accel')
        pp_c, pp_r = peak_to_peak(compiled[:, accel]), peak_to_peak(reference[:, accel])
        assert pp_c == pytest.approx(pp_r, rel=5e-3)
        delta = layout.column(name, 'delta')
        half_b = scenario.half_backlash(name)
        impact = classify_impact(compiled[:, delta], half_b)
        assert impact == classify_impact(reference[:, delta], half_b)
        impacts.add(impact)
    # the comparison covers a rattling and a quiet preset (MODEL_NOTES §9, Table 4)
    assert ('double-sided' in impacts) == (preset == 'clutch_a')


@pytest.mark.parametrize('preset', ['clutch_a', 'clutch_c'])
def test_pure_python_rhs_reference_matches_the_compiled_integrator(preset: str) -> None:
    """2 ms with the plain-Python right-hand side match the compiled integrator's samples.

    Both paths call the one right-hand side (:mod:`rattle_sim.solve.rhs`), so what is
    left is the two integrators' error: at rtol 1e-11 within 1e-7 of each signal's peak,
    across a clutch stick-slip transition (clutch_c).
    """
    scenario = build_scenario(preset, 'wot', 1800.0)
    integrator = DopriStepper(scenario, EngineOptions(rtol=1e-11))
    integrator.advance(0.32)
    y0 = integrator.y.copy()
    compiled = integrator.advance(0.322)
    reference, layout, _ = integrate_reference(scenario, 0.322, y0=y0, t0=0.32, rtol=1e-11,
                                               method='RK45', compiled_rhs=False)
    reference = _by_time(reference, compiled[:, 0])
    for name in layout.names:
        for quantity in ('delta', 'rate', 'accel', 'force'):
            col = layout.column(name, quantity)
            scale = np.max(np.abs(compiled[:, col]))
            np.testing.assert_allclose(reference[:, col], compiled[:, col], rtol=0.0,
                                       atol=1e-7 * scale + 1e-300,
                                       err_msg=f'{name}.{quantity}')


def test_reference_accepts_an_end_time_that_is_not_a_round_multiple_in_binary() -> None:
    """integrate_reference(..., t0=0.3, t_end=0.302) samples (0.3, 0.302] without error."""
    scenario = build_scenario('clutch_c', 'wot', 1800.0)
    rows, _, _ = integrate_reference(scenario, 0.302, y0=scenario.initial_state(), t0=0.3,
                                     rtol=1e-6, method='RK45', compiled_rhs=True)
    assert rows[-1, 0] <= 0.302 and rows[-1, 0] == pytest.approx(0.302)
