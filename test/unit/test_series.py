"""The forcing series of many harmonics against direct sums, quadrature and closed forms."""

import math
from typing import Callable

import numpy as np
from scipy.integrate import quad

from oscillators import C, GAIN, I_A, I_B, K, MOBILITY, OMEGA, T_MEAN, two_inertias
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.laws import LinearShaft
from rattle_sim.model.scenario import build_scenario, Scenario
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.exact import ExactStepper
from rattle_sim.solve.modes import SERIES_TERMS
from rattle_sim.solve.series import ForcingSeries, moment_weights, SERIES_MIN_HARMONICS

#: A profile of many harmonics: amplitudes falling as 1/k, phases spread [N·m, rad].
MANY = 80
AMPLITUDES = tuple(3.0 / k for k in range(1, MANY + 1))
PHASES = tuple((0.7 * k) % 6.0 - 3.0 for k in range(1, MANY + 1))


def _excitation(harmonics: int, omega: float) -> np.ndarray:
    return TorqueProfile(T_MEAN, AMPLITUDES[:harmonics], PHASES[:harmonics]).excitation(omega)


def test_moment_weights_are_the_phi_functions() -> None:
    """phi_1(z) = (e^z - 1) / z and phi_2(z) = (e^z - 1 - z) / z^2 on the imaginary axis."""
    theta = np.array([0.05, 0.7, 3.0, 12.0])
    z = 1j * theta
    weights = moment_weights(theta)
    np.testing.assert_allclose(weights[:, 0], (np.exp(z) - 1.0) / z, rtol=0, atol=1e-14)
    # (the closed form of phi_2 cancels at small angles: checked from 0.7 rad)
    np.testing.assert_allclose(weights[1:, 1], ((np.exp(z) - 1.0 - z) / z ** 2)[1:], rtol=0,
                               atol=1e-14)
    # at zero: 1 / (p + 1)!
    np.testing.assert_allclose(moment_weights(np.zeros(1))[0].real,
                               [1.0 / math.factorial(p + 1) for p in range(SERIES_TERMS)],
                               rtol=1e-14)


def test_the_series_table_holds_the_moments_and_the_torque_of_every_step() -> None:
    """Each row against H(t), H'(t) summed directly and the moments by adaptive quadrature."""
    omega, h, first = 2.0 * math.pi * 60.0, 1e-5, 123457
    excitation = _excitation(MANY, omega)
    series = ForcingSeries(excitation, h, steps=300)
    assert series.enabled and series.steps >= 300
    series.fill(first)
    assert series.covers(first, first + 300) and not series.covers(first - 1, first + 5)
    k = np.arange(1, MANY + 1)
    phasors = np.array(AMPLITUDES) * np.exp(1j * np.array(PHASES))

    def torque(t: float) -> float:
        return float(np.sum((phasors * np.exp(1j * k * omega * t)).real))

    def rate(t: float) -> float:
        return float(np.sum((1j * k * omega * phasors * np.exp(1j * k * omega * t)).real))

    scale = float(np.sum(np.abs(phasors)))
    for j in (0, 1, 157, series.steps - 1):
        t = (first + j) * h
        row = series.values[j]
        assert abs(row[SERIES_TERMS] - torque(t + h)) < 1e-11 * scale
        assert abs(row[SERIES_TERMS + 1] - rate(t + h)) < 1e-11 * scale * MANY * omega
        assert row[-1] == 1.0
        for p in (0, 1, 5):
            moment, _ = quad(lambda s: ((h - s) / h) ** p / math.factorial(p) * torque(t + s),
                             0.0, h, epsabs=1e-16 * scale * h, limit=200)
            assert abs(row[p] - moment) < 1e-11 * scale * h


def test_few_harmonics_keep_the_whole_step_matrix() -> None:
    """Below SERIES_MIN_HARMONICS the table is off (the engine's rows stay bitwise)."""
    series = ForcingSeries(_excitation(SERIES_MIN_HARMONICS - 1, 100.0), 1e-4)
    assert not series.enabled and series.span[1] == 0


def test_the_series_matrix_maps_the_moments_as_the_whole_step_matrix_maps_the_phasors() -> None:
    """Every mode a rattling cell visits: gt [x, mu, H, H', 1] = ft [x, Re q, Im q, 1]."""
    scenario = build_scenario('clutch_a', 'wot', 1800.0)
    stepper = ExactStepper(scenario, EngineOptions())
    excitation = TorqueProfile(scenario.profile.mean, tuple(200.0 / k for k in range(1, 101)),
                               PHASES[:80] + PHASES[:20]).excitation(scenario.omega)
    stepper.set_load(excitation, scenario.drag_accel)
    stepper.advance(0.05)
    table, series = stepper.table, stepper.series
    assert series.enabled and table.size >= 4 and table.gok[:table.size].all()
    nh, d = 100, 2 * stepper.data.n
    rng = np.random.default_rng(7)
    i = 98765
    series.fill(i)
    phase = series.w * (i * stepper.h)
    q = series.amplitudes * (np.cos(phase) + 1j * np.sin(phase))
    for m in range(table.size):
        x = stepper.static + 1e-3 * rng.standard_normal(d)
        z = np.concatenate((x, q.real, q.imag, [1.0]))
        ft = table.ft[0, m, :d + 2 * nh + 1]
        expected = z @ ft
        got = np.concatenate((x, series.values[0])) @ table.gt[m]
        scale = np.abs(z) @ np.abs(ft) + 1e-300
        assert np.max(np.abs(got - expected) / scale) < 1e-12, m


def test_many_harmonics_on_a_linear_oscillator_follow_its_closed_form(
        scenario_factory: Callable[..., Scenario]) -> None:
    """80 harmonics (the series path), a transient: x, x', x'' within 1e-10 of the scale."""
    x0, v0 = 0.01, -0.5
    profile = TorqueProfile(T_MEAN, AMPLITUDES, PHASES)
    scenario = two_inertias(LinearShaft(K), C, profile, OMEGA, scenario_factory, (I_A, I_B))
    stepper = ExactStepper(scenario, EngineOptions(sample_rate_hz=20000.0))
    stepper.set_state(np.array([x0, v0]))
    rows = np.vstack([stepper.advance(t) for t in (0.1013, 0.25, 0.4)])
    assert stepper.series.enabled and stepper.series.span[1] > 0
    t = rows[:, 0]
    w0 = math.sqrt(MOBILITY * K)
    alpha = 0.5 * MOBILITY * C
    wd = math.sqrt(w0 ** 2 - alpha ** 2)
    k = np.arange(1, MANY + 1)[:, None]
    w = k * OMEGA
    z = (GAIN * np.array(AMPLITUDES)[:, None] * np.exp(1j * np.array(PHASES)[:, None])
         / (MOBILITY * K - w ** 2 + 1j * w * MOBILITY * C))
    wave = z * np.exp(1j * w * t)
    xp = GAIN * T_MEAN / (MOBILITY * K) + wave.real.sum(axis=0)
    vp = (1j * w * wave).real.sum(axis=0)
    a0 = x0 - xp[0]
    b0 = (v0 - vp[0] + alpha * a0) / wd
    decay = np.exp(-alpha * t)
    x = xp + decay * (a0 * np.cos(wd * t) + b0 * np.sin(wd * t))
    v = vp + decay * ((wd * b0 - alpha * a0) * np.cos(wd * t)
                      - (alpha * b0 + wd * a0) * np.sin(wd * t))
    torque = T_MEAN + (np.array(AMPLITUDES)[:, None]
                       * np.cos(w * t + np.array(PHASES)[:, None])).sum(axis=0)
    accel = -MOBILITY * (K * x + C * v) + GAIN * torque
    np.testing.assert_allclose(rows[:, 1], x, rtol=0, atol=1e-10 * np.max(np.abs(x)))
    np.testing.assert_allclose(rows[:, 2], v, rtol=0, atol=1e-10 * np.max(np.abs(v)))
    np.testing.assert_allclose(rows[:, 3], accel, rtol=0, atol=1e-10 * np.max(np.abs(accel)))


def test_the_table_computed_ahead_is_the_table_computed_at_once() -> None:
    """Advances through three tables: each taken over from ahead equals a fresh one."""
    excitation = _excitation(MANY, 2.0 * math.pi * 60.0)
    ahead = ForcingSeries(excitation, 1e-5, steps=200)
    fresh = ForcingSeries(excitation, 1e-5, steps=200)
    first = 777
    offset = (3 * ahead.steps) // 4
    for chunk in range(2 * offset // 10 + 6):
        start, end = first + 10 * chunk, first + 10 * (chunk + 1)
        ahead.prepare(start, end)
        assert ahead.covers(start, end)
    i0 = int(ahead.span[0])
    assert i0 == first + 2 * offset      # a new table three quarters into the last
    fresh.fill(i0)
    np.testing.assert_allclose(ahead.values, fresh.values, rtol=0, atol=1e-15 * 3.0 * MANY)
