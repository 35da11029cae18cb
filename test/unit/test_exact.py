"""The exact event-driven engine against closed forms and independent references.

* a linear two-inertia oscillator with several harmonics: its closed form;
* a free-play (backlash) oscillator: contact times from the closed-form flight and
  contact phases (and from a root found on the forced flight), the energy across
  each impact against the contact damping's restitution;
* a Coulomb (dry-friction) oscillator: turning times, the 4F/k decay per cycle, the
  final stick, and the stick duration under forcing from the analytic break-away;
* the modes' linear systems against the laws' own force kernels;
* live loads, chunking, coarse steps, chattering, and the failure paths.
"""

import dataclasses
import math
from typing import Callable

import numpy as np
import pytest
from scipy.optimize import brentq

from oscillators import C, forced_oscillator, GAIN, harmonic_response, HARMONICS, K
from oscillators import MOBILITY, OMEGA, T_MEAN, two_inertias
from rattle_sim.errors import SimulationError
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.laws import ClutchDamper, GearMesh
from rattle_sim.model.scenario import build_scenario, Scenario
from rattle_sim.solve import events, modes
from rattle_sim.solve.dopri import DopriStepper
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.exact import ExactStepper
from rattle_sim.solve.modes import mode_matrices


KINDS = {name: i for i, name in enumerate(events.EVENT_KINDS)}


def _stepper(scenario: Scenario, y0, rate_hz: float, **kwargs) -> ExactStepper:
    stepper = ExactStepper(scenario, EngineOptions(sample_rate_hz=rate_hz), **kwargs)
    stepper.set_state(np.asarray(y0, dtype=float))
    return stepper


# --- a linear forced oscillator ------------------------------------------------------------

X0, V0 = 0.01, -0.5


def _oscillator_closed_form(t: np.ndarray) -> tuple:
    """Return (x, x', x'') of x'' + A c x' + A k x = g T(t) with x(0) = X0, x'(0) = V0."""
    t = np.asarray(t, dtype=float)
    w0 = math.sqrt(MOBILITY * K)
    alpha = 0.5 * MOBILITY * C
    wd = math.sqrt(w0 ** 2 - alpha ** 2)
    particular = harmonic_response
    a0 = X0 - particular(np.zeros(1), 0)[0]
    b0 = (V0 - particular(np.zeros(1), 1)[0] + alpha * a0) / wd
    decay = np.exp(-alpha * t)
    x = particular(t, 0) + decay * (a0 * np.cos(wd * t) + b0 * np.sin(wd * t))
    v = particular(t, 1) + decay * ((wd * b0 - alpha * a0) * np.cos(wd * t)
                                    - (alpha * b0 + wd * a0) * np.sin(wd * t))
    torque = T_MEAN + sum(a * np.cos(k * OMEGA * t + ph)
                          for k, (a, ph) in enumerate(HARMONICS, start=1))
    accel = -MOBILITY * (K * x + C * v) + GAIN * torque
    return x, v, accel


def test_linear_forced_oscillator_matches_its_closed_form_to_1e_10(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Three harmonics, a transient: every sample of x, x', x'' within 1e-10 of the scale."""
    stepper = _stepper(forced_oscillator(scenario_factory), [X0, V0], 2000.0)
    rows = np.vstack([stepper.advance(t) for t in (0.3137, 0.9, 2.0)])
    x, v, accel = _oscillator_closed_form(rows[:, 0])
    assert len(rows) == 4001 and rows[0, 0] == 0.0
    np.testing.assert_allclose(rows[:, 1], x, rtol=0, atol=1e-10 * np.max(np.abs(x)))
    np.testing.assert_allclose(rows[:, 2], v, rtol=0, atol=1e-10 * np.max(np.abs(v)))
    np.testing.assert_allclose(rows[:, 3], accel, rtol=0, atol=1e-10 * np.max(np.abs(accel)))
    np.testing.assert_allclose(rows[:, 4], K * x + C * v, rtol=0,
                               atol=1e-10 * np.max(np.abs(K * x)))
    assert stepper.counters()['modes_visited'] == 1
    assert sum(stepper.counters()['events'].values()) == 0


# --- a free-play (backlash) oscillator -----------------------------------------------------

M_A, M_B = 0.01, 0.02
MESH_K, BACKLASH, ZETA = 1.0e5, 1.0e-3, 0.05
MESH_A = 1.0 / M_A + 1.0 / M_B
MESH_W = math.sqrt(MESH_A * MESH_K)
MESH_C = 2.0 * ZETA * MESH_W / MESH_A


def _free_play(factory, profile=TorqueProfile(0.0, (), ()), omega=100.0) -> Scenario:
    return two_inertias(GearMesh(MESH_K, BACKLASH), MESH_C, profile, omega, factory,
                        (M_A, M_B))


def test_free_play_contacts_follow_the_closed_form_flight_and_restitution(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Unforced: flights at constant speed, contacts of pi / w_d, each rebound by e."""
    v0 = 0.1
    stepper = _stepper(_free_play(scenario_factory), [0.0, v0], 100e3, record_events=True)
    stepper.advance(0.06)
    log = stepper.event_log()
    kinds = log[:, 1].astype(int)
    wd = MESH_W * math.sqrt(1.0 - ZETA ** 2)
    restitution = math.exp(-ZETA * MESH_W * math.pi / wd)
    # expected: contact, separation, alternating flanks, speeds shrinking by e per impact
    t, speed, expected = 0.0, v0, []
    distance = 0.5 * BACKLASH
    for impact in range(4):
        t += distance / speed
        expected.append(('contact', t, speed))
        t += math.pi / wd
        speed *= restitution
        expected.append(('separation', t, speed))
        distance = BACKLASH
    assert len(log) >= len(expected)
    assert [events.EVENT_KINDS[k] for k in kinds[:8]] == [e[0] for e in expected]
    for row, (kind, when, rate) in zip(log, expected):
        assert row[0] == pytest.approx(when, rel=1e-9)
        assert abs(row[6]) == pytest.approx(rate, rel=1e-9)   # |delta'| at the event
        assert abs(row[5]) == pytest.approx(0.5 * BACKLASH, rel=1e-12)
    # energy across each impact: the contact damping takes 1 - e^2 of it
    speeds = np.abs(log[:8, 6])
    energy = 0.5 * speeds ** 2 / MESH_A
    for before, after in zip(energy[0::2], energy[1::2]):
        assert after / before == pytest.approx(restitution ** 2, rel=1e-9)


def test_forced_free_play_contact_time_is_the_root_of_the_closed_form_flight(
        scenario_factory: Callable[..., Scenario]) -> None:
    """In the gap delta'' = g T(t) exactly: the first contact is the root of delta = b/2."""
    t_mean, t_p, phi, omega = 0.002, 0.004, 0.7, 2.0 * math.pi * 37.0
    g = 1.0 / M_A
    delta0, v0 = -2e-4, 0.01

    def flight(t: float) -> float:
        return (delta0 + v0 * t + g * t_mean * t * t / 2.0
                + g * t_p * ((math.cos(phi) - math.cos(omega * t + phi)) / omega ** 2
                             - t * math.sin(phi) / omega) - 0.5 * BACKLASH)
    grid = np.linspace(0.0, 0.2, 20001)
    values = np.array([flight(t) for t in grid])
    first = int(np.argmax(values > 0.0))
    assert first > 0
    reference = brentq(flight, grid[first - 1], grid[first], xtol=1e-15, rtol=1e-15)
    scenario = _free_play(scenario_factory, TorqueProfile(t_mean, (t_p,), (phi,)), omega)
    stepper = _stepper(scenario, [delta0, v0], 20e3, record_events=True)
    stepper.advance(reference + 0.001)
    log = stepper.event_log()
    assert events.EVENT_KINDS[int(log[0, 1])] == 'contact'
    assert log[0, 0] == pytest.approx(reference, rel=1e-10)


# --- a Coulomb (dry friction) oscillator ---------------------------------------------------

F_K, F_H = 100.0, 2.0            # stiffness [N m/rad], loop width H [N m]: friction F = H/2
F_I = (0.1, 0.1)
F_A = 1.0 / F_I[0] + 1.0 / F_I[1]
F_W = math.sqrt(F_A * F_K)
FRICTION = 0.5 * F_H


def _coulomb(factory, profile=TorqueProfile(0.0, (), ()), omega=100.0) -> Scenario:
    law = ClutchDamper((F_K,), (F_H,), (50.0,), (50.0,))
    return two_inertias(law, 0.0, profile, omega, factory, F_I)


def test_coulomb_oscillator_loses_4f_over_k_per_cycle_and_sticks_inside_the_band(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Free decay: turning points every pi/w, each 2F/k closer, stuck once |delta| < F/k."""
    step = FRICTION / F_K
    delta0 = 20.5 * step
    stepper = _stepper(_coulomb(scenario_factory), [delta0, 0.0], 10e3, record_events=True)
    rows = stepper.advance(2.0)
    turns = stepper.event_log()
    # at rest |k delta0| > F: it breaks away at once (before the first step), then turns
    assert stepper.counters()['events']['breakaway'] == 1
    assert [events.EVENT_KINDS[int(k)] for k in turns[:, 1]] == ['reversal'] * 9 + ['stick']
    for j, row in enumerate(turns, start=1):
        assert row[0] == pytest.approx(j * math.pi / F_W, rel=1e-10)
        assert row[5] == pytest.approx((-1) ** j * (delta0 - 2 * j * step), rel=1e-10,
                                       abs=1e-12)
    amplitudes = np.abs(turns[:, 5])
    np.testing.assert_allclose(amplitudes[:-2] - amplitudes[2:], 4.0 * step, rtol=1e-9)
    # stuck for good at 0.5 F/k: rate exactly zero, deflection constant
    after = rows[rows[:, 0] > turns[-1, 0] + 1e-3]
    assert np.all(after[:, 2] == 0.0)
    assert np.all(after[:, 1] == after[0, 1])
    assert after[0, 1] == pytest.approx(0.5 * step, rel=1e-9)


def test_forced_coulomb_oscillator_sticks_until_the_analytic_break_away(
        scenario_factory: Callable[..., Scenario]) -> None:
    """In stick the friction holds g T(t) / A - k delta_s; it slips once that exceeds F."""
    amplitude, omega = 6.0, 2.0 * math.pi * 2.0
    g = 1.0 / F_I[0]
    scenario = _coulomb(scenario_factory, TorqueProfile(0.0, (amplitude,), (0.0,)), omega)
    stepper = _stepper(scenario, [0.0, 0.0], 10e3, record_events=True)
    stepper.advance(3.0)
    log = stepper.event_log()
    kinds = [events.EVENT_KINDS[int(k)] for k in log[:, 1]]
    sticks = [i for i, k in enumerate(kinds) if k == 'stick' and i + 1 < len(kinds)]
    assert len(sticks) >= 5
    checked = 0
    for i in sticks:
        assert kinds[i + 1] == 'breakaway'
        t_s, delta_s = log[i, 0], log[i, 5]

        def excess(t: float) -> float:
            return abs(g * amplitude * math.cos(omega * t) / F_A - F_K * delta_s) - FRICTION
        grid = np.linspace(t_s + 1e-9, t_s + 2.0 * math.pi / omega, 4001)
        values = np.array([excess(t) for t in grid])
        assert values[0] < 0.0
        first = int(np.argmax(values > 0.0))
        t_break = brentq(excess, grid[first - 1], grid[first], xtol=1e-14, rtol=1e-15)
        assert log[i + 1, 0] - t_s == pytest.approx(t_break - t_s, rel=1e-9)
        checked += 1
    assert checked >= 5


# --- the modes against the laws ------------------------------------------------------------

def _sharpened(scenario: Scenario) -> Scenario:
    """Return the scenario with every smoothed law sharpened (sigma 1e9 /rad, 1e15 /m)."""
    couplings = []
    for c in scenario.driveline.couplings:
        law = c.law
        if hasattr(law, 'sigma'):
            law = dataclasses.replace(law, sigma=1e15 if law.translational else 1e9)
        couplings.append(dataclasses.replace(c, law=law))
    driveline = dataclasses.replace(scenario.driveline, couplings=tuple(couplings))
    return dataclasses.replace(scenario, driveline=driveline,
                               model=driveline.assemble(scenario.damping))


@pytest.mark.parametrize('preset,condition,rpm', [('clutch_a', 'coast', 3000.0),
                                                  ('clutch_b', 'wot', 1800.0),
                                                  ('dmf', 'coast', 3000.0)])
def test_mode_systems_reproduce_the_laws_force_kernels(preset: str, condition: str,
                                                       rpm: float) -> None:
    """In slip, a mode's x' equals -A f + g_E T + g_D with f from each law's own kernel."""
    scenario = _sharpened(build_scenario(preset, condition, rpm))
    model = scenario.model
    data = modes.PiecewiseData.from_model(model)
    rng = np.random.default_rng(3)
    torque = 123.0
    for _ in range(200):
        pieces = [int(rng.integers(0, data.n_breakpoints[j] + 1)) for j in range(data.n)]
        delta = np.empty(data.n)
        for j, p in enumerate(pieces):
            bps = data.breakpoints[j, :data.n_breakpoints[j]]
            lo = bps[p - 1] if p > 0 else (bps[0] - 0.5 if bps.size else -0.5)
            hi = bps[p] if p < bps.size else (bps[-1] + 0.5 if bps.size else 0.5)
            delta[j] = rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo))
        rate = rng.choice([-1.0, 1.0], size=data.n) * rng.uniform(0.5, 3.0, size=data.n)
        states = [modes.SLIP_POS if r > 0 else modes.SLIP_NEG for r in rate]
        m = mode_matrices(data, pieces, states)
        x = np.concatenate((delta, rate))
        xdot = m.a @ x + m.b0 + m.bd @ scenario.drag_accel + m.be * torque
        forces = model.forces(delta, rate)
        accel = -model.mobility @ forces + model.engine_gain * torque + scenario.drag_accel
        np.testing.assert_allclose(xdot[:data.n], rate, rtol=1e-14)
        np.testing.assert_allclose(xdot[data.n:], accel, rtol=1e-9,
                                   atol=1e-9 * np.max(np.abs(accel)))
        np.testing.assert_allclose(m.fx @ x + m.fb0, forces, rtol=1e-9,
                                   atol=1e-9 * np.max(np.abs(forces)))


def test_a_stuck_coupling_has_zero_acceleration_and_carries_the_constraint_force() -> None:
    """Stick: the stuck twist's acceleration is zero and its force is the constraint force."""
    scenario = _sharpened(build_scenario('clutch_c', 'wot', 1800.0))
    model = scenario.model
    data = modes.PiecewiseData.from_model(model)
    rng = np.random.default_rng(5)
    x = np.concatenate((scenario.static_deflections, rng.normal(0, 0.5, data.n)))
    x[data.n] = 0.0
    pieces = [data.piece_of(j, x[j]) for j in range(data.n)]
    states = [modes.STICK] + [modes.SLIP_POS] * (data.n - 1)
    m = mode_matrices(data, pieces, states)
    torque = 200.0
    xdot = m.a @ x + m.b0 + m.bd @ scenario.drag_accel + m.be * torque
    lam = (m.fx @ x + m.fb0 + m.fbd @ scenario.drag_accel + m.fe * torque)[0]
    assert xdot[0] == 0.0 and xdot[data.n] == 0.0
    forces = model.forces(x[:data.n], x[data.n:])
    forces[0] = lam
    accel = -model.mobility @ forces + model.engine_gain * torque + scenario.drag_accel
    assert accel[0] == pytest.approx(0.0, abs=1e-9 * np.max(np.abs(accel)))
    np.testing.assert_allclose(xdot[data.n + 1:], accel[1:], rtol=1e-9)


def test_the_mode_table_caches_each_fraction_of_the_step_and_the_powers_of_a() -> None:
    """Each cached fraction j/GRID of a step is expm(A tau) there; gpw is R A^k / (k + 1)!.

    R stacks the state's rows and the force rows F_x: gpw[slot, r, i, k] is entry (r, i)
    of R A^k / (k + 1)!, the Taylor coefficient k + 1 of guard row r per entry i of A w + c.

    Against scipy's exponential at each fraction and numpy's matrix_power, on the modes of a
    run with stick phases, whose stuck coupling keeps its deflection and its zero rate.
    """
    stepper = ExactStepper(build_scenario('clutch_c', 'wot', 1800.0), EngineOptions())
    stepper.advance(0.05, record=False)
    table = stepper.table
    d = 2 * table.data.n
    assert any(table.matrices(code).stuck.any() for code in table.codes)

    def close(actual: np.ndarray, expected: np.ndarray) -> None:
        np.testing.assert_allclose(actual, expected, rtol=1e-11,
                                   atol=1e-12 * np.max(np.abs(expected)))

    for slot, code in enumerate(table.codes):
        m = table.matrices(code)
        frozen = np.concatenate((m.stuck, m.stuck))
        for level, h in enumerate(table.steps):
            for j in (0, 1, 7, modes.GRID):
                phi, psi = table.exponential(code, j * h / modes.GRID)
                phi[frozen], psi[frozen] = np.eye(d)[frozen], 0.0
                close(table.flow[level, slot, j, :d, :d].T, phi)
                close(table.psi[level, slot, j], psi)
        for k in (0, 1, 7, modes.MAX_TAYLOR - 1):
            power = np.linalg.matrix_power(m.a, k) / math.factorial(k + 1)
            close(table.gpw[slot, :d, :, k], power)
            close(table.gpw[slot, d:, :, k], m.fx @ power)
        assert np.all(table.gpw[slot, :, :, modes.MAX_TAYLOR:] == 0.0)


# --- live loads, chunks, coarse steps ------------------------------------------------------

def test_output_does_not_depend_on_how_the_run_is_chunked() -> None:
    """1 ms chunks (as the node advances) give the rows of one advance."""
    scenario = build_scenario('clutch_c', 'coast', 3000.0)
    whole = ExactStepper(scenario, EngineOptions()).advance(0.05)
    stepper = ExactStepper(scenario, EngineOptions())
    parts = np.vstack([stepper.advance(k * 1e-3) for k in range(1, 51)])
    np.testing.assert_array_equal(parts[:, 0], whole[:, 0])
    scale = np.max(np.abs(whole), axis=0) + 1e-300
    assert np.max(np.abs(parts - whole) / scale) < 1e-9


def test_chunk_ends_that_drift_off_the_grid_by_rounding_lose_no_sample() -> None:
    """The node's chunk ends t + 1e-3 + 1e-3 ... drift by rounding: every sample comes once.

    After a second the drift reaches 1e-14 s, the tolerance of a grid time.
    """
    scenario = build_scenario('clutch_c', 'wot', 1800.0)
    stepper = ExactStepper(scenario, EngineOptions())
    rows = []
    while stepper.t < 1.5:
        rows.append(stepper.advance(stepper.t + 1e-3))
    times = np.vstack(rows)[:, 0]
    k = np.rint(times / 1e-5).astype(int)
    np.testing.assert_array_equal(k, np.arange(len(k)))
    np.testing.assert_array_equal(times, k * 1e-5)


def test_coarse_steps_without_output_reach_the_same_state() -> None:
    """advance(record=False) takes coarse steps; they are exact too."""
    scenario = build_scenario('clutch_c', 'coast', 3000.0)
    fine = ExactStepper(scenario, EngineOptions())
    fine.advance(0.4)
    coarse = ExactStepper(scenario, EngineOptions())
    assert coarse.advance(0.4, record=False).shape[0] == 0
    assert coarse.counters()['coarse_steps'] > 0
    scale = np.max(np.abs(fine.y.reshape(2, -1)), axis=1).repeat(scenario.model.n)
    assert np.max(np.abs(coarse.y - fine.y) / scale) < 1e-9
    # the next recorded rows continue on the global sample grid
    rows = coarse.advance(0.401)
    assert rows[0, 0] == pytest.approx(0.40001, abs=1e-12) and len(rows) == 100


@pytest.mark.parametrize('engine', [ExactStepper, DopriStepper])
def test_an_out_buffer_holds_the_same_rows_as_fresh_arrays(engine) -> None:
    """advance(out=) writes the rows a fresh array would get, into the caller's buffer.

    Windows of uneven length reuse one buffer; the rows are a view of it.  A buffer too
    small, or not float64 C-contiguous rows of the layout's width, is refused with one
    line, before any work.
    """
    scenario = build_scenario('clutch_a', 'wot', 1800.0)
    fresh = engine(scenario, EngineOptions())
    reused = engine(scenario, EngineOptions())
    buffer = reused.layout.rows(reused.row_capacity(0.0123) + 4)
    for t_end in (0.0123, 0.02, 0.0317):
        expected = fresh.advance(t_end)
        assert len(expected) <= reused.row_capacity(t_end)
        rows = reused.advance(t_end, out=buffer)
        assert np.shares_memory(rows, buffer)
        np.testing.assert_array_equal(rows, expected)
    assert reused.advance(0.04, record=False, out=buffer).shape == (0, reused.layout.width)
    fresh.advance(0.04, record=False)
    small = reused.layout.rows(reused.row_capacity(0.05) - 1)
    bad = [small, np.zeros(buffer.shape, dtype=np.float32), np.empty((buffer.shape[0], 3)),
           np.asfortranarray(buffer), [[0.0] * buffer.shape[1]]]
    for out in bad:
        with pytest.raises(ValueError, match=r'^out must be a writeable C-contiguous') as info:
            reused.advance(0.05, out=out)
        assert '\n' not in str(info.value)
    assert reused.t == pytest.approx(0.04)
    np.testing.assert_array_equal(reused.advance(0.05, out=buffer), fresh.advance(0.05))


def test_zero_padded_harmonics_give_the_same_trajectory() -> None:
    """A 60-harmonic profile whose extra harmonics are zero is the same load."""
    scenario = build_scenario('clutch_b', 'wot', 1800.0)
    padded = scenario.profile.padded(60)
    five = ExactStepper(scenario, EngineOptions())
    sixty = ExactStepper(scenario, EngineOptions())
    five.advance(0.05)
    sixty.advance(0.05)
    sixty.set_load(padded.excitation(scenario.omega), scenario.drag_accel)
    a, b = five.advance(0.15), sixty.advance(0.15)
    scale = np.max(np.abs(a), axis=0) + 1e-300
    assert np.max(np.abs(a - b) / scale) < 1e-9


def test_a_tip_out_carries_the_state_over_and_matches_dopri5() -> None:
    """A load change at a chunk boundary carries the state; the swing that follows is DOPRI5's.

    The tip-out (WOT to coast at 3000 rpm) throws the clutch from +21 deg to the coast
    stopper and back: both engines follow the same clutch torque within 0.5 % of its range
    (99 % of the samples; the rest sit on the friction steps).
    """
    # zeta = 0.05, where the swing reaches the stopper deep and comes back far
    wot = build_scenario('clutch_a', 'wot', 3000.0, damping_ratio=0.05)
    coast = build_scenario('clutch_a', 'coast', 3000.0, damping_ratio=0.05)  # stopper on
    exact = ExactStepper(coast, EngineOptions())
    reference = DopriStepper(coast, EngineOptions(rtol=1e-8))
    traces = []
    for stepper in (exact, reference):
        stepper.set_load(wot.excitation, wot.drag_accel)
        stepper.advance(0.1)
        y = stepper.y.copy()
        stepper.set_load(coast.excitation, coast.drag_accel)
        np.testing.assert_array_equal(stepper.y, y)
        traces.append(stepper.advance(0.3))
    n = coast.model.n
    torque = [t[:, 1 + 3 * n] for t in traces]
    assert torque[0].min() < -500.0 and torque[0].max() > 400.0
    # within 0.5 % of the range but at the friction steps (the loop width H jumps where
    # stick and slip switch; the smoothed law puts each a few microseconds apart)
    span = torque[1].max() - torque[1].min()
    assert np.percentile(np.abs(torque[0] - torque[1]), 99) < 5e-3 * span
    assert exact.counters()['events']['load'] == 2


def test_a_load_change_recomputes_the_modes_it_uses_as_an_eager_refresh_would() -> None:
    """After a load change each mode's load parts are recomputed on its next use only.

    A second stepper recomputes every built mode at once (what a change of load cost
    before): both give the same samples to rounding (the kernel pauses to recompute a
    mode, as on a first visit), and the lazy one recomputed fewer modes than it built.
    A mode left with the old load would be off by the load's change, 100 % of it.
    """
    wot = build_scenario('clutch_a', 'wot', 1800.0)
    coast = build_scenario('clutch_a', 'coast', 1800.0)
    lazy, eager = ExactStepper(wot, EngineOptions()), ExactStepper(wot, EngineOptions())
    runs = []
    for stepper in (lazy, eager):
        stepper.advance(0.1)
        stepper.set_load(coast.excitation, coast.drag_accel)
        stepper.advance(0.2)
        stepper.set_load(wot.excitation, wot.drag_accel)
        if stepper is eager:
            for code in list(stepper.table.codes):
                stepper.table.add(code, stepper.excitation, stepper.drag_accel)
        runs.append(stepper.advance(0.21))  # 10 ms: few of the modes built
    scale = np.max(np.abs(runs[1]), axis=0) + 1e-300
    assert np.max(np.abs(runs[0] - runs[1]) / scale) < 1e-9
    assert 0 < lazy.table.refreshes < eager.table.refreshes


# --- chattering and failures ---------------------------------------------------------------

def test_a_preload_step_pointing_back_holds_the_coordinate_without_chattering(
        scenario_factory: Callable[..., Scenario]) -> None:
    """No friction, a force step of +-P at zero: it is held there instead of chattering."""
    law = ClutchDamper((50.0,), (0.0,), (1.0,), (1.0,), preload_positive=2.0,
                       preload_negative=-2.0)
    scenario = two_inertias(law, 2.0, TorqueProfile(0.0, (), ()), 100.0, scenario_factory)
    stepper = _stepper(scenario, [0.01, 0.0], 10e3, record_events=True)
    rows = stepper.advance(2.0)
    counts = stepper.counters()['events']
    assert counts['hold'] == 1
    assert counts['stage'] > 10          # it bounced across the step before it was held
    assert rows[-1, 1] == 0.0 and rows[-1, 2] == 0.0


def test_a_non_finite_load_is_a_simulation_error() -> None:
    """A NaN in the excitation stops with a clear error instead of propagating."""
    scenario = build_scenario('clutch_c', 'wot', 1800.0)
    stepper = ExactStepper(scenario, EngineOptions())
    bad = scenario.excitation.copy()
    bad[3] = math.nan
    with pytest.raises(SimulationError, match='not finite'):
        stepper.set_load(bad, scenario.drag_accel)


def test_a_failed_exponential_names_its_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    """If expm returns non-finite entries the error names the mode."""
    monkeypatch.setattr(modes.scipy.linalg, 'expm', lambda m: np.full_like(m, np.nan))
    scenario = build_scenario('clutch_c', 'wot', 1800.0)
    with pytest.raises(SimulationError, match='exponential of mode clutch_damper stick'):
        ExactStepper(scenario, EngineOptions()).advance(0.01)


@pytest.mark.parametrize('value', [np.nan, np.inf])
@pytest.mark.parametrize('record', [True, False])
def test_a_state_turning_non_finite_stops_the_run_naming_the_mode(value: float,
                                                                  record: bool) -> None:
    """A non-finite entry in the whole-step matrix (an overflow) stops the run at once.

    It poisons an input-shaft row, which no guard bounds, of the mode a quiet cell cruises
    in: the run stops within the advance, with its time and mode, instead of recording NaN.
    """
    stepper = ExactStepper(build_scenario('clutch_c', 'wot', 1800.0), EngineOptions())
    stepper.advance(0.02)
    slot = int(stepper.table.lookup[stepper.mode_code])
    n = stepper.data.n
    for level in range(stepper.table.ft.shape[0]):
        stepper.table.ft[level, slot, 1, 1] = value       # delta_1 from delta_1
        stepper.table.ft[level, slot, n + 1, n + 1] = value
    with pytest.raises(SimulationError,
                       match=r'non-finite at t = 0\.02[0-9]* s in mode clutch_damper'):
        stepper.advance(0.04, record=record)


def test_chattering_stops_with_an_error_naming_the_guard(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """Past the per-step event budget the run stops instead of hanging."""
    monkeypatch.setattr(events, 'MAX_EVENTS_PER_STEP', 0)
    scenario = build_scenario('clutch_c', 'wot', 1800.0)
    stepper = ExactStepper(scenario, EngineOptions())
    with pytest.raises(SimulationError, match=r'chattering at t = 0\.00[0-9]+ s: .* guard of '
                                              r'clutch_damper in mode clutch_damper'):
        stepper.advance(0.01)


def test_the_harmonic_taylor_table_is_each_harmonics_series() -> None:
    """Column j is Re((i w_j)^k / k!), column nh + j its Im, for k = 1 .. rows (closed form)."""
    from rattle_sim.solve.events import harmonic_taylor_table
    omega, nh, rows = -2 * math.pi * 100.0, 3, 40
    table = harmonic_taylor_table(omega, nh, rows)
    assert table.shape == (2 * nh, rows)
    for j in range(nh):
        w = (j + 1) * omega
        expected = np.array([(1j * w) ** k / math.factorial(k) for k in range(1, rows + 1)])
        np.testing.assert_allclose(table[j], expected.real, rtol=1e-12,
                                   atol=1e-15 * np.max(np.abs(expected)))
        np.testing.assert_allclose(table[nh + j], expected.imag, rtol=1e-12,
                                   atol=1e-15 * np.max(np.abs(expected)))
    assert np.all(harmonic_taylor_table(omega, 0, rows) == 0.0)


def test_a_crossing_is_refined_in_a_few_newton_steps_to_the_closed_form_root(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Rising sine crossings at known times: each root to 1e-12 of the step, in <= 8 evaluations.

    The guard is the degree-14 Taylor polynomial of A sin(w t + phi) - A sin(w r + phi) over
    a 10 us step at the unloaded mesh's 4.5 kHz, rising through zero at r.  Newton's last
    step below rounding lands on an end of the bracket: it must end the refinement there,
    not fall back to bisection for the rest of the digits (which took up to 43).
    """
    span, degree, w, amplitude = 1e-5, 14, 2 * math.pi * 4500.0, 1e-4
    evaluations = [0]
    slope = events.polynomial_slope

    def counted(*args):
        evaluations[0] += 1
        return slope(*args)

    monkeypatch.setattr(events, 'polynomial_slope', counted)
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 60:
        phi, root = rng.uniform(0, 2 * math.pi), rng.uniform(0.05, 0.95) * span
        if math.cos(w * root + phi) <= 0.0 or math.sin(phi) >= math.sin(w * root + phi):
            continue   # falling there, or already outside at the step's start
        if any(math.sin(w * t + phi) > math.sin(w * root + phi)
               for t in np.linspace(0.0, root, 50, endpoint=False)):
            continue   # an earlier crossing
        coef = np.zeros(degree + 2)
        for k in range(degree + 1):
            coef[k] = amplitude * w ** k * math.sin(phi + k * math.pi / 2) / math.factorial(k)
        coef[0] -= amplitude * math.sin(w * root + phi)
        evaluations[0] = 0
        found = events.first_crossing(coef, degree, span)
        assert found == pytest.approx(root, abs=1e-12 * span)
        assert evaluations[0] <= 8
        checked += 1
