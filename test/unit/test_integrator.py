"""The DOPRI5 integrator on closed-form problems: accuracy, order, work and energy.

The problems are small drivelines built here: a forced damped two-inertia oscillator, whose
relative coordinate obeys m_eff x'' + c x' + k x = (m_eff / I_1) T(t) and has a closed form,
and undamped chains whose energy is conserved.
"""

import math
from typing import Callable

import numpy as np
import pytest
from scipy.integrate import quad

from rattle_sim.errors import SimulationError
from rattle_sim.model.driveline import Coupling, Driveline, Inertia
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.laws import ClutchDamper, LinearShaft
from rattle_sim.model.scenario import Scenario
from rattle_sim.solve import dopri
from rattle_sim.solve.dopri import DopriStepper
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.rhs import pack_model

# The oscillator: engine on inertia a, shaft k, damper c between a and b.
I_1, I_2 = 0.2, 0.05
K, C = 100.0, 0.05
T_M, T_P, PHI = 5.0, 3.0, 0.4
OMEGA = 2.0 * math.pi * 13.0
X0, V0 = 0.01, -0.5

MOBILITY = 1.0 / I_1 + 1.0 / I_2          # 1 / m_eff
GAIN = 1.0 / I_1                          # engine torque -> x''
W0 = math.sqrt(MOBILITY * K)
ALPHA = 0.5 * MOBILITY * C                # zeta w0
WD = math.sqrt(W0 ** 2 - ALPHA ** 2)


def exact(t: np.ndarray) -> tuple:
    """Return (x, x') of x'' + A c x' + A k x = g (T_M + T_P cos(W t + phi)), x(0)=X0, x'(0)=V0."""
    t = np.asarray(t, dtype=float)
    x_mean = GAIN * T_M / (MOBILITY * K)
    z = GAIN * T_P * np.exp(1j * PHI) / (MOBILITY * K - OMEGA ** 2 + 1j * OMEGA * MOBILITY * C)

    def xp(s: np.ndarray) -> np.ndarray:
        return x_mean + (z * np.exp(1j * OMEGA * s)).real

    def vp(s: np.ndarray) -> np.ndarray:
        return (1j * OMEGA * z * np.exp(1j * OMEGA * s)).real

    a0 = X0 - xp(np.zeros(1))[0]
    b0 = (V0 - vp(np.zeros(1))[0] + ALPHA * a0) / WD
    decay = np.exp(-ALPHA * t)
    x = xp(t) + decay * (a0 * np.cos(WD * t) + b0 * np.sin(WD * t))
    v = vp(t) + decay * ((WD * b0 - ALPHA * a0) * np.cos(WD * t)
                         - (ALPHA * b0 + WD * a0) * np.sin(WD * t))
    return x, v


def _oscillator(factory: Callable[..., Scenario]) -> Scenario:
    driveline = Driveline('oscillator', (Inertia('a', I_1), Inertia('b', I_2)),
                          (Coupling('clutch_damper', LinearShaft(K), {'a': 1.0, 'b': -1.0}),),
                          'a')
    return factory(driveline, [C], TorqueProfile(T_M, (T_P,), (PHI,)), OMEGA, [X0])


def _integrator(scenario: Scenario, *, max_step: float = dopri.DEFAULT_MAX_STEP,
                **options) -> DopriStepper:
    integrator = DopriStepper(scenario, EngineOptions(**options), max_step=max_step)
    integrator.y[1] = V0
    return integrator


def _fixed_step_end_state(scenario: Scenario, h: float, t_end: float) -> np.ndarray:
    """Integrate with every step accepted (huge rtol) and h_max = h: a fixed-step DOPRI5."""
    model = pack_model(scenario.model, scenario.excitation, np.zeros(1))
    y = np.array([X0, V0])
    samples = np.empty((1, 5))
    stats = np.zeros(3, dtype=np.int64)
    _, _, status = dopri.integrate_packed(0.0, y, t_end, h, 1e12, np.array([1e10, 1e10]), h,
                                          1e9, 1, samples, stats, 10 ** 7, np.zeros(2), model)
    assert status == dopri.STATUS_OK
    assert stats[dopri.STAT_NSTEP] == round(t_end / h)
    assert stats[dopri.STAT_NREJECT] == 0
    return y


def test_oscillator_model_is_the_hand_derived_relative_equation(
        scenario_factory: Callable[..., Scenario]) -> None:
    """The assembled 2-inertia model has A = 1/I1 + 1/I2 and g_E = 1/I1."""
    scenario = _oscillator(scenario_factory)
    assert scenario.model.mobility[0, 0] == pytest.approx(MOBILITY, rel=1e-15)
    assert scenario.model.engine_gain[0] == pytest.approx(GAIN, rel=1e-15)


@pytest.mark.parametrize('rtol', [1e-6, 1e-8, 1e-10])
def test_dopri5_error_on_forced_damped_oscillator_is_within_tolerance(
        scenario_factory: Callable[..., Scenario], rtol: float) -> None:
    """End state and dense samples match the closed form to ~nstep * local tolerance."""
    scenario = _oscillator(scenario_factory)
    integrator = _integrator(scenario, rtol=rtol, sample_rate_hz=1000.0, max_step=1.0)
    rows = integrator.advance(1.0)
    x, v = exact(rows[:, 0])
    x_scale = np.max(np.abs(x))
    bound = integrator.nstep * (rtol * x_scale + integrator.atol[0])
    assert abs(integrator.y[0] - x[-1]) <= bound
    assert abs(integrator.y[1] - v[-1]) <= integrator.nstep * (rtol * np.max(np.abs(v))
                                                               + integrator.atol[1])
    np.testing.assert_allclose(rows[:, 1], x, rtol=0.0, atol=2.0 * bound)
    # accelerations in the samples come from the equation of motion
    force = K * rows[:, 1] + C * rows[:, 2]
    torque = T_M + T_P * np.cos(OMEGA * rows[:, 0] + PHI)
    np.testing.assert_allclose(rows[:, 3], -MOBILITY * force + GAIN * torque, rtol=1e-12,
                               atol=1e-9)
    np.testing.assert_allclose(rows[:, 4], force, rtol=1e-12, atol=1e-12)
    assert len(rows) == 1001 and rows[0, 0] == 0.0 and rows[-1, 0] == pytest.approx(1.0)


def test_dopri5_global_error_shrinks_with_tolerance(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Tolerance proportionality: 100x smaller rtol gives at least 20x smaller error."""
    scenario = _oscillator(scenario_factory)
    errors = []
    for rtol in (1e-6, 1e-8, 1e-10):
        integrator = _integrator(scenario, rtol=rtol, sample_rate_hz=10.0, max_step=1.0)
        integrator.advance(1.0)
        errors.append(abs(integrator.y[0] - exact(np.array([1.0]))[0][0]))
    assert errors[1] < errors[0] / 20.0
    assert errors[2] < errors[1] / 20.0


def test_fixed_step_dopri5_converges_at_fifth_order(
        scenario_factory: Callable[..., Scenario]) -> None:
    """With every step accepted and h_max = h, the global error scales like h^5."""
    scenario = _oscillator(scenario_factory)
    t_end = 0.5
    x, v = exact(np.array([t_end]))
    steps = np.array([2.0 ** -m for m in range(7, 11)])   # w0 h from 0.39 to 0.05
    errors = []
    for h in steps:
        y = _fixed_step_end_state(scenario, h, t_end)
        errors.append(math.hypot(y[0] - x[0], (y[1] - v[0]) / W0))
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 4.5 < order < 5.5
    local = np.diff(np.log(errors)) / np.diff(np.log(steps))
    assert np.all((local > 4.5) & (local < 5.5))


def test_dopri5_work_at_rtol_1e8_is_bounded(scenario_factory: Callable[..., Scenario]) -> None:
    """The work stays below 6 w T / rtol^(1/5) evaluations plus one per sample."""
    scenario = _oscillator(scenario_factory)
    rtol, t_end, rate = 1e-8, 1.0, 100.0
    integrator = _integrator(scenario, rtol=rtol, sample_rate_hz=rate, max_step=1.0)
    integrator.advance(t_end)
    w = max(W0, OMEGA)
    bound = 6.0 * w * t_end / rtol ** 0.2 + rate * t_end + 10
    assert integrator.nfev < bound
    # six evaluations per step tried, the FSAL start, one per dense sample
    assert integrator.nfev >= 6 * (integrator.nstep + integrator.nreject) + 1 + 100


def test_pure_python_integrator_matches_compiled_and_closed_form(
        scenario_factory: Callable[..., Scenario]) -> None:
    """DopriStepper(compiled=False) runs the same DOPRI5 in Python with the same result."""
    scenario = _oscillator(scenario_factory)
    runs = []
    for compiled in (True, False):
        integrator = _integrator(scenario, rtol=1e-8, sample_rate_hz=200.0, max_step=1.0,
                                 compiled=compiled)
        runs.append((integrator.advance(0.3), integrator))
    (rows_c, it_c), (rows_p, it_p) = runs
    assert it_p.nstep == it_c.nstep and it_p.nfev == it_c.nfev
    np.testing.assert_allclose(rows_p, rows_c, rtol=1e-10, atol=1e-13)
    x, _ = exact(rows_p[:, 0])
    np.testing.assert_allclose(rows_p[:, 1], x, rtol=0.0, atol=1e-7 * np.max(np.abs(x)))


def test_integrator_output_is_independent_of_how_the_run_is_chunked(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Advancing in windows gives the samples of one run at the same global times."""
    scenario = _oscillator(scenario_factory)
    whole = _integrator(scenario, rtol=1e-9, sample_rate_hz=1000.0, max_step=1.0)
    rows = whole.advance(0.5)
    chunked = _integrator(scenario, rtol=1e-9, sample_rate_hz=1000.0, max_step=1.0)
    parts = np.vstack([chunked.advance(t) for t in (0.1237, 0.25, 0.3, 0.5)])
    np.testing.assert_array_equal(parts[:, 0], rows[:, 0])
    np.testing.assert_allclose(parts[:, 1], rows[:, 1], rtol=0.0, atol=1e-9 * X0)


def test_run_whose_steps_sum_to_t_end_up_to_rounding_completes(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Steps pinned at h_max = 0.01 from t = 0.05 to 0.1 finish instead of failing."""
    scenario = _oscillator(scenario_factory)
    integrator = _integrator(scenario, rtol=1e-3, sample_rate_hz=100.0, max_step=0.01)
    integrator.advance(0.05)
    try:
        integrator.advance(0.1)
    except SimulationError as exc:
        pytest.fail(str(exc))
    assert integrator.t == 0.1


def _chain_energy(scenario: Scenario, y: np.ndarray, potential: Callable[[int, float], float]
                  ) -> float:
    """Return 1/2 rate^T A^-1 rate + sum of strain energies (relative-frame energy)."""
    n = scenario.model.n
    p = np.array([[1.0, -1.0, 0.0, 0.0], [0.0, 1.0, -1.0, 0.0], [0.0, 0.0, 1.0, -1.0]])[:n,
                                                                                        :n + 1]
    m_inv = np.diag([1.0 / i.value for i in scenario.driveline.inertias])
    a = p @ m_inv @ p.T
    rate = y[n:]
    return 0.5 * rate @ np.linalg.solve(a, rate) + sum(potential(j, y[j]) for j in range(n))


def test_undamped_linear_chain_conserves_energy(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Free vibration of a 4-inertia shaft chain keeps its energy to 1e-7 over ~60 periods."""
    inertias = (Inertia('a', 0.3), Inertia('b', 0.02), Inertia('c', 0.05), Inertia('d', 0.4))
    k = (800.0, 2500.0, 300.0)
    names = [i.name for i in inertias]
    couplings = tuple(Coupling(f's{j}', LinearShaft(k[j]), {names[j]: 1.0, names[j + 1]: -1.0})
                      for j in range(3))
    driveline = Driveline('chain', inertias, couplings, 'a')
    scenario = scenario_factory(driveline, [0.0, 0.0, 0.0], TorqueProfile(0.0, (), ()), 100.0,
                                [0.02, -0.01, 0.03])
    integrator = DopriStepper(scenario, EngineOptions(rtol=1e-10, sample_rate_hz=200.0),
                              max_step=1.0)
    integrator.y[3:] = [1.5, -2.0, 0.7]

    def potential(j: int, d: float) -> float:
        return 0.5 * k[j] * d * d

    e0 = _chain_energy(scenario, integrator.y, potential)
    rows = integrator.advance(2.0)
    energies = [_chain_energy(scenario, row[1:7], potential) for row in rows[::8]]
    energies.append(_chain_energy(scenario, integrator.y, potential))
    assert max(abs(e - e0) for e in energies) < 1e-7 * e0
    # the slowest flexible mode is ~ 20-30 Hz, so 2 s spans dozens of periods
    crossings = np.count_nonzero(np.diff(np.sign(rows[:, 1])) != 0)
    assert crossings > 60


def test_undamped_chain_with_hysteresis_free_staged_clutch_conserves_energy(
        scenario_factory: Callable[..., Scenario]) -> None:
    """A two-stage clutch with H = 0 is conservative: its potential is the integral of T_S."""
    clutch = ClutchDamper((200.0, 1500.0), (0.0, 0.0), (0.03, 1.0), (0.02, 1.0))
    inertias = (Inertia('a', 0.1), Inertia('b', 0.02), Inertia('c', 0.3))
    couplings = (Coupling('clutch_damper', clutch, {'a': 1.0, 'b': -1.0}),
                 Coupling('shaft', LinearShaft(1000.0), {'b': 1.0, 'c': -1.0}))
    driveline = Driveline('staged', inertias, couplings, 'a')
    scenario = scenario_factory(driveline, [0.0, 0.0], TorqueProfile(0.0, (), ()), 100.0,
                                [0.06, 0.0])
    integrator = DopriStepper(scenario, EngineOptions(rtol=1e-10, sample_rate_hz=200.0),
                              max_step=1.0)
    integrator.y[2:] = [0.5, -1.0]

    def potential(j: int, d: float) -> float:
        if j == 1:
            return 500.0 * d * d
        value, _ = quad(lambda x: float(clutch.stiffness_torque(x)), 0.0, d,
                        points=[p for p in (0.03, -0.02) if min(0.0, d) < p < max(0.0, d)],
                        epsabs=1e-14, epsrel=1e-13, limit=200)
        return value

    e0 = _chain_energy(scenario, integrator.y, potential)
    rows = integrator.advance(1.0)
    deltas = rows[:, 1]
    assert deltas.max() > 0.035 and deltas.min() < -0.025   # both transitions are crossed
    energies = [_chain_energy(scenario, row[1:5], potential) for row in rows[::10]]
    assert max(abs(e - e0) for e in energies) < 1e-7 * e0
