"""Periodic orbits by shooting, their stability, and continuation, against independent references.

* the monodromy matrix (mode exponentials and saltation matrices) against central finite
  differences of the exact engine's own period map, on three paper cells: stick phases,
  a 7-DOF dual-mass flywheel with slip reversals, and a rattling orbit with gear impacts;
* a linear forced oscillator: the orbit and its Floquet multipliers in closed form;
* a single-DOF impact oscillator (a mass on a contact spring with a gap): continuation over
  the forcing amplitude grazes where the linear response amplitude equals the distance to
  the gap;
* shooting's P-P against 40-s simulations on paper cells; several starts, one orbit;
* the onset of rattle over engine speed against simulations that bracket it.
"""

import dataclasses
import math
from typing import Callable

import numpy as np
import pytest

from oscillators import C, forced_oscillator, harmonic_response, K, MOBILITY
from oscillators import two_inertias
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.laws import GearMesh
from rattle_sim.model.scenario import build_scenario, Scenario
from rattle_sim.orbits.continuation import ContinuationOptions, continue_orbit
from rattle_sim.orbits.shooting import find_orbit, PeriodMap, ShootingOptions, window_periods
from rattle_sim.orbits.steady import steady_state
from rattle_sim.solve.exact import static_point
from rattle_sim.solve.simulate import simulate
from rattle_sim.solve.trace import Impact


def _finite_differences(pmap: PeriodMap, orbit, relative: float = 1e-6) -> np.ndarray:
    """Return dP/dx by central differences of the period map at the orbit (scaled steps)."""
    x = orbit.state
    n = pmap.n
    stuck = pmap.monodromy.stuck(orbit.start_code)
    columns = np.zeros((x.size, x.size))
    for i in range(x.size):
        if i >= n and stuck[i - n]:
            continue  # a stuck rate is constrained to zero: no column to differentiate
        eps = relative * orbit.scale[i]
        up, down = x.copy(), x.copy()
        up[i] += eps
        down[i] -= eps
        plus, minus = pmap(up), pmap(down)
        assert len(plus.events) == len(minus.events) == len(orbit.events), \
            'the perturbation changed the event sequence'
        columns[:, i] = (plus.end - minus.end) / (2.0 * eps)
    return columns


@pytest.mark.parametrize('cell, kinds', [
    (('clutch_c', 'wot', 1800.0), {'stick', 'breakaway'}),
    (('dmf', 'coast', 3000.0), {'reversal'}),
    (('clutch_a', 'wot', 1800.0), {'contact', 'separation', 'stick', 'breakaway'}),
])
def test_monodromy_matches_central_differences_within_1_percent(cell, kinds) -> None:
    """M within 1 % of central differences in the orbit's scaled norm, column by column.

    (Columns below 1 % of the largest are compared against that 1 %: a perturbation the map
    all but forgets within the period, e.g. of the 4.5 kHz mesh ringing, is measured to
    rounding only.)
    """
    scenario = build_scenario(*cell)
    pmap = PeriodMap(scenario)
    orbit = find_orbit(pmap)
    assert orbit.converged
    assert kinds <= set(orbit.event_counts())
    numeric = _finite_differences(pmap, orbit)
    scale = orbit.scale
    exact = orbit.monodromy / scale[:, None] * scale[None, :]
    numeric = numeric / scale[:, None] * scale[None, :]
    largest = max(np.linalg.norm(numeric[:, i]) for i in range(numeric.shape[1]))
    checked = 0
    for i in range(exact.shape[1]):
        norm = np.linalg.norm(numeric[:, i])
        if norm == 0.0:
            continue
        checked += 1
        error = np.linalg.norm(exact[:, i] - numeric[:, i])
        assert error <= 0.01 * max(norm, 0.01 * largest), f'column {i}: {error / norm:.2g}'
    assert checked >= exact.shape[1] - pmap.n  # all but the stuck rates at most
    assert np.linalg.norm(exact - numeric) <= 0.01 * np.linalg.norm(numeric)
    # and so are the multipliers
    mu = np.sort(np.abs(np.linalg.eigvals(numeric)))[::-1]
    assert abs(orbit.max_multiplier - mu[0]) <= 0.01 * mu[0]


# --- a linear forced oscillator ------------------------------------------------------------

def test_linear_forced_oscillator_orbit_matches_its_closed_form_to_1e_9(
        scenario_factory: Callable[..., Scenario]) -> None:
    """The periodic response of x'' + A c x' + A k x = g T(t), multipliers e^(lambda T)."""
    scenario = forced_oscillator(scenario_factory, name='link')
    pmap = PeriodMap(scenario)
    orbit = find_orbit(pmap, options=ShootingOptions(tolerance=1e-12, run_in_periods=1))
    assert orbit.converged and orbit.iterations <= 2
    t = orbit.phase * orbit.period_s
    x, v = float(harmonic_response(t, 0)), float(harmonic_response(t, 1))
    assert orbit.state[0] == pytest.approx(x, rel=1e-9)
    assert orbit.state[1] == pytest.approx(v, abs=1e-9 * orbit.scale[1])
    alpha = 0.5 * MOBILITY * C
    wd = math.sqrt(MOBILITY * K - alpha ** 2)
    expected = np.exp((-alpha + 1j * wd) * orbit.period_s)
    assert orbit.max_multiplier == pytest.approx(abs(expected), rel=1e-9)
    assert np.min(np.abs(orbit.multipliers - expected)) <= 1e-9
    assert np.min(np.abs(orbit.multipliers - np.conj(expected))) <= 1e-9
    assert orbit.decay_s == pytest.approx(1.0 / alpha, rel=1e-9)


# --- a single-DOF impact oscillator: a mass on a contact spring, with a gap ---------------

M_A, M_B = 0.01, 0.02
MESH_K, BACKLASH, ZETA = 1.0e5, 1.0e-3, 0.05
MESH_A = 1.0 / M_A + 1.0 / M_B
MESH_W = math.sqrt(MESH_A * MESH_K)
MESH_C = 2.0 * ZETA * MESH_W / MESH_A
MEAN_FORCE = 2.0          # pushes the mass onto its drive flank [N]
FORCING = 2.0 * math.pi * 150.0


def test_impact_oscillator_grazes_where_the_linear_amplitude_equals_the_gap(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Continuation over the forcing amplitude finds grazing within 1e-4 of the closed form.

    In contact the motion is linear: the mass rests at u0 = g F_M / (A k) beyond the flank
    and answers F cos(W t) with X = g F / |A k - W^2 + i A c W|; it grazes (leaves contact)
    once X = u0.
    """
    gain = 1.0 / M_A
    u0 = gain * MEAN_FORCE / (MESH_A * MESH_K)
    grazing = u0 * abs(MESH_A * MESH_K - FORCING ** 2 + 1j * MESH_A * MESH_C * FORCING) / gain

    def family(amplitude: float) -> Scenario:
        scenario = two_inertias(GearMesh(MESH_K, BACKLASH), MESH_C,
                                TorqueProfile(MEAN_FORCE, (amplitude,), (0.0,)), FORCING,
                                scenario_factory, (M_A, M_B), name='link')
        # rest on the drive flank: the static force of the mean load
        return dataclasses.replace(scenario, static_forces=np.array([MESH_K * u0]))
    branch = continue_orbit(family, 0.5 * grazing, 1.05 * grazing, parameter='amplitude',
                            options=dataclasses.replace(_options(), sample_rate_hz=2e5),
                            settings=ContinuationOptions(step=0.1, max_points=60))
    grazes = [e for e in branch.events if e.kind == 'grazing']
    assert len(grazes) == 1
    assert grazes[0].value == pytest.approx(grazing, rel=1e-4)
    before = [p for p in branch.points if p.value < grazes[0].value]
    after = [p for p in branch.points if p.value > grazes[0].value]
    assert before and after
    assert all(p.margins[0].margin_m > 0.0 for p in before)
    assert all(p.margins[0].margin_m < 0.0 for p in after)
    # the quiet orbits' margin is the closed form's u0 - X
    p = before[0]
    expected = u0 - gain * p.value / abs(MESH_A * MESH_K - FORCING ** 2
                                         + 1j * MESH_A * MESH_C * FORCING)
    assert p.margins[0].margin_m == pytest.approx(expected, rel=1e-6)


def _options():
    from rattle_sim.solve.engines import EngineOptions
    return EngineOptions()


# --- paper cells -----------------------------------------------------------------------------

@pytest.mark.parametrize('cell', [('clutch_a', 'wot', 3000.0), ('clutch_c', 'wot', 1800.0),
                                  ('dmf', 'coast', 3000.0)])
def test_shooting_pp_matches_a_40_s_simulation_within_0_3_percent(cell) -> None:
    """The orbit's window against the last window of a 40-s run (30 slowest decay times)."""
    scenario = build_scenario(*cell)
    shot = steady_state(scenario, method='shooting')
    assert shot.method == 'shooting' and shot.steady_kind == 'periodic' and shot.converged
    assert shot.orbit['accepted'] and shot.orbit['residual'] < 1e-6
    assert shot.orbit['max_multiplier'] < 1.0
    long_run = simulate(scenario, duration_s=40.0, coarse=True)
    for pair in ('engaged', 'unloaded'):
        a, b = getattr(shot, pair), getattr(long_run, pair)
        assert a.pp_acceleration_m_s2 == pytest.approx(b.pp_acceleration_m_s2, rel=3e-3)
        assert a.impact == b.impact == Impact.NONE
    # the sample grid repeats on the orbit after the window's periods
    periods = window_periods(2 * math.pi / scenario.omega, 1e-5)
    assert periods == (3 if cell[2] == 1800.0 else 1)


def test_several_starts_reach_the_same_orbit() -> None:
    """From the static point, from run-ins of 1 to 10 periods and from perturbed states."""
    scenario = build_scenario('clutch_b', 'wot', 3000.0)
    pmap = PeriodMap(scenario)
    x_static = static_point(scenario)
    starts = [x_static]
    x = x_static
    for periods in (1, 3, 10):
        x, _, _ = pmap.run(x, periods if x is x_static else periods - 1, record=False)
        starts.append(x)
    rng = np.random.default_rng(13)
    n = pmap.n
    for _ in range(3):
        perturbed = starts[-1].copy()
        perturbed[:n] *= 1.0 + 0.03 * rng.standard_normal(n)
        perturbed[n:] += 0.5 * rng.standard_normal(n) * np.max(np.abs(starts[-1][n:]))
        starts.append(perturbed)
    orbits = [find_orbit(pmap, start) for start in starts]
    assert all(o.converged for o in orbits)
    reference = orbits[0]
    for o in orbits[1:]:
        assert np.max(np.abs(o.state - reference.state) / reference.scale) < 1e-6
        assert o.max_multiplier == pytest.approx(reference.max_multiplier, abs=1e-6)


def test_auto_accepts_a_quiet_orbit_and_falls_back_on_a_rattling_cell() -> None:
    """Auto: shooting on a quiet cell; on a rattling one the simulation, with the reason."""
    quiet = steady_state(build_scenario('clutch_c', 'coast', 3000.0))
    assert quiet.method == 'shooting' and quiet.orbit['accepted']
    data = quiet.to_dict()
    assert data['steady_state']['method'] == 'shooting'
    for key in ('newton_iterations', 'residual', 'max_multiplier', 'decay_s'):
        assert data['orbit'][key] is not None
    assert data['orbit']['decay_s'] == pytest.approx(
        -data['orbit']['period_s'] / math.log(data['orbit']['max_multiplier']))
    rattling = steady_state(build_scenario('clutch_a', 'wot', 2700.0))
    assert rattling.method == 'simulate' and rattling.steady_kind == 'statistical'
    assert rattling.orbit['accepted'] is False
    assert 'impacts' in rattling.orbit['reason']
    assert rattling.metrics.impact != Impact.NONE


def test_grazing_found_by_continuation_lies_between_simulated_speeds_that_change_type() -> None:
    """Clutch A at WOT rattles below about 2800 rpm: simulation brackets, continuation locates."""
    speeds = (2700.0, 2800.0, 2900.0)
    types = [simulate(build_scenario('clutch_a', 'wot', rpm), coarse=True).metrics.impact
             for rpm in speeds]
    changes = [(a, b) for a, b, ta, tb in zip(speeds, speeds[1:], types, types[1:]) if ta != tb]
    assert len(changes) == 1
    low, high = changes[0]

    def family(rpm: float) -> Scenario:
        return build_scenario('clutch_a', 'wot', rpm)
    branch = continue_orbit(family, 3000.0, 2700.0, parameter='rpm')
    grazes = [e for e in branch.events if e.kind == 'grazing']
    assert grazes, [p.contact_margin for p in branch.points]
    assert low < grazes[0].value < high
    assert 'unloaded_mesh' in grazes[0].detail
    assert all(p.stable for p in branch.points)


def test_the_diagram_draws_each_run_of_stability_in_its_own_style() -> None:
    """A lone unstable orbit between stable ones: dashed there, solid on either side."""
    from types import SimpleNamespace

    from rattle_sim.plots.branch import _runs, run_style
    pattern = (True, True, False, True, True)
    points = [SimpleNamespace(value=float(i), stable=s) for i, s in enumerate(pattern)]
    runs = _runs(points)
    assert [[p.value for p in run] for run in runs] == [[0, 1], [1, 2], [2, 3, 4]]
    assert [run_style(run) for run in runs] == ['-', '--', '-']


def test_an_unstable_rattling_orbit_grows_a_perturbation_as_its_multiplier_says() -> None:
    """Clutch A WOT 2380.5 rpm: the period-1 rattle orbit has mu < -1 (from the saltation).

    The multiplier is checked against the period map itself: a small perturbation along
    its eigenvector, run on for k periods, grows as |mu|^k (no linearisation involved).
    """
    from rattle_sim.orbits.steady import solve_orbit
    solution = solve_orbit(build_scenario('clutch_a', 'wot', 2380.52))
    orbit, pmap = solution.orbit, solution.pmap
    assert orbit.converged and solution.metrics.unloaded.impact != Impact.NONE
    values, vectors = np.linalg.eig(orbit.monodromy)
    k = int(np.argmax(np.abs(values)))
    mu = values[k]
    assert abs(mu.imag) < 1e-9 and mu.real < -1.1  # a real multiplier beyond -1
    direction = np.real(vectors[:, k])
    dx = 1e-7 * direction / np.max(np.abs(direction) / orbit.scale)
    for periods in (1, 3, 6):
        reference, _, _ = pmap.run(orbit.state, periods, record=False)
        perturbed, _, _ = pmap.run(orbit.state + dx, periods, record=False)
        growth = np.max(np.abs(perturbed - reference) / orbit.scale) / \
            np.max(np.abs(dx) / orbit.scale)
        assert growth == pytest.approx(abs(mu) ** periods, rel=5e-3)
