"""Rattle metrics on constructed traces, and steady-state detection with a known decay."""

import math
from typing import Callable

import numpy as np
import pytest
import scipy.linalg

from rattle_sim.errors import ParameterError

from rattle_sim.model.driveline import Coupling, Driveline, Inertia
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.laws import GearMesh, LinearShaft
from rattle_sim.model.linear import slowest_decay_s
from rattle_sim.model.scenario import Scenario
from rattle_sim.solve import simulate as simulate_module
from rattle_sim.solve import trace as metrics
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.simulate import simulate, SteadyState
from rattle_sim.solve.trace import classify_impact, count_impacts, gear_metrics, GearMetrics

HALF_B = 5e-5
T = np.linspace(0.0, 1.0, 20001)


def _trace(mean: float, amplitude: float, cycles: float = 10.0) -> np.ndarray:
    return mean + amplitude * np.sin(2.0 * math.pi * cycles * T)


def test_trace_always_on_the_drive_flank_is_no_impact() -> None:
    """A trace above b/2 throughout is no-impact, never out of contact, without impacts."""
    delta = _trace(2.0 * HALF_B, 0.9 * HALF_B)
    assert classify_impact(delta, HALF_B) == metrics.NO_IMPACT
    assert count_impacts(delta, HALF_B) == 0
    m = gear_metrics(delta, np.zeros_like(delta), HALF_B, 10.0)
    assert m.out_of_contact_fraction == 0.0 and m.impacts_per_cycle == 0.0


def test_trace_always_on_the_coast_flank_is_no_impact() -> None:
    """A trace below -b/2 throughout (coast flank) is also no-impact."""
    delta = _trace(-2.0 * HALF_B, 0.9 * HALF_B)
    assert classify_impact(delta, HALF_B) == metrics.NO_IMPACT
    assert count_impacts(delta, HALF_B) == 0


def test_trace_dipping_into_the_gap_without_reaching_the_other_flank_is_single_sided() -> None:
    """Leaving the drive flank but never below -b/2: single-sided, one impact per cycle."""
    delta = _trace(1.5 * HALF_B, 1.2 * HALF_B, cycles=10.0)
    assert delta.min() > -HALF_B and delta.min() < HALF_B
    assert classify_impact(delta, HALF_B) == metrics.SINGLE_SIDED
    assert count_impacts(delta, HALF_B) == 10
    assert classify_impact(-delta, HALF_B) == metrics.SINGLE_SIDED


def test_trace_crossing_both_flanks_is_double_sided() -> None:
    """Touching both b/2 and -b/2 is double-sided; each cycle re-enters contact twice."""
    delta = _trace(0.2 * HALF_B, 2.0 * HALF_B, cycles=7.0)
    assert classify_impact(delta, HALF_B) == metrics.DOUBLE_SIDED
    assert count_impacts(delta, HALF_B) == 14


def test_count_impacts_counts_each_reentry_from_the_gap() -> None:
    """A hand-made trace with 2 drive and 2 coast re-entries counts 4 impacts."""
    b = HALF_B
    levels = [2, 0, 2, 0, -2, 0, 2, 0, -2, 0.5, 0.3]   # in units of b/2, held 50 samples each
    delta = np.repeat(np.array(levels) * b, 50)
    assert count_impacts(delta, b) == 4
    assert classify_impact(delta, b) == metrics.DOUBLE_SIDED


def test_out_of_contact_fraction_of_a_sinusoid_matches_arcsine_law() -> None:
    """For d0 + a sin(wt) the time fraction below b/2 is 1/2 + arcsin((b/2 - d0)/a)/pi."""
    d0, a = 1.3 * HALF_B, 0.8 * HALF_B
    delta = _trace(d0, a, cycles=25.0)[:-1]
    m = gear_metrics(delta, np.zeros_like(delta), HALF_B, 25.0)
    expected = 0.5 + math.asin((HALF_B - d0) / a) / math.pi
    # 800 samples per cycle: each of the two crossings per cycle is placed within a sample
    assert m.out_of_contact_fraction == pytest.approx(expected, abs=2.0 / 800.0)
    assert m.impacts_per_cycle == pytest.approx(1.0)
    assert m.impact == metrics.SINGLE_SIDED


def test_peak_to_peak_acceleration_is_max_minus_min() -> None:
    """P-P is max - min of the acceleration trace."""
    accel = 3.0 + 7.5 * np.sin(2.0 * math.pi * 4.0 * T)
    m = gear_metrics(np.full_like(T, 1.0), accel, HALF_B, 4.0)
    assert m.pp_acceleration_m_s2 == pytest.approx(15.0, rel=1e-8)
    assert metrics.relative_change(110.0, 100.0) == pytest.approx(10.0 / 110.0)
    assert metrics.relative_change(0.0, 0.0) == 0.0


def _bilinear_butterworth_power_gain(f: float, corner: float, rate: float) -> float:
    """Return |H|^2 of a digital Butterworth low-pass of order 4 (bilinear, prewarped).

    |H(e^jw)|^2 = 1 / (1 + (tan(pi f / fs) / tan(pi fc / fs))^(2N)): the closed form,
    written here independently of scipy's filter design.
    """
    ratio = math.tan(math.pi * f / rate) / math.tan(math.pi * corner / rate)
    return 1.0 / (1.0 + ratio ** (2 * metrics.BAND_ORDER))


@pytest.mark.parametrize('f', [200.0, 700.0, 1000.0, 1400.0, 2500.0])
def test_band_limited_pp_of_a_sinusoid_is_scaled_by_the_filters_power_gain(f: float) -> None:
    """A zero-phase (forward-backward) low-pass scales a sinusoid by |H(f)|^2."""
    rate, corner, amplitude = 100_000.0, 1000.0, 3.0
    t = np.arange(int(0.4 * rate)) / rate
    accel = amplitude * np.sin(2.0 * math.pi * f * t + 0.3)
    delta = np.full_like(t, 1e-4)
    m = gear_metrics(delta, accel, 0.5e-4, 24.0, band_hz=corner, sample_rate_hz=rate)
    sampling = 1.0 - math.cos(math.pi * f / rate)  # most a sampled peak can miss, relative
    assert m.pp_acceleration_m_s2 == pytest.approx(2.0 * amplitude, rel=sampling + 1e-9)
    expected = 2.0 * amplitude * _bilinear_butterworth_power_gain(f, corner, rate)
    assert m.pp_band_limited_m_s2 == pytest.approx(expected, rel=sampling + 2e-3,
                                                   abs=1e-4 * amplitude)


def test_band_limited_pp_keeps_the_low_tone_of_a_ringing_trace() -> None:
    """A 60 Hz tone under 4.5 kHz ringing: the band keeps the tone, the raw P-P both."""
    rate = 100_000.0
    t = np.arange(int(1.0 / 3.0 * rate)) / rate
    accel = 2.0 * np.cos(2 * math.pi * 60.0 * t) + 5.0 * np.sin(2 * math.pi * 4500.0 * t)
    m = gear_metrics(np.full_like(t, 1e-4), accel, 0.5e-4, 20.0, band_hz=1000.0,
                     sample_rate_hz=rate)
    assert m.pp_acceleration_m_s2 > 10.0
    assert m.pp_band_limited_m_s2 == pytest.approx(4.0, rel=2e-3)


def test_a_band_above_nyquist_is_a_parameter_error() -> None:
    """band_hz must lie below half the sample rate."""
    with pytest.raises(ParameterError, match='band_hz'):
        gear_metrics(np.zeros(100), np.zeros(100), 1e-4, 1.0, band_hz=6000.0,
                     sample_rate_hz=10_000.0)


# --- steady-state detection ----------------------------------------------------------------

ROLES = {'engaged_mesh': 'engaged_mesh', 'unloaded_mesh': 'unloaded_mesh',
         'clutch': 'clutch_damper', 'damper': 'clutch_damper'}


def _three_coupling_linear_driveline(soft: bool = False) -> tuple:
    """Return a 4-inertia linear driveline with the roles that simulate() reads.

    The meshes have zero backlash, so they are linear springs k_g (r1 th_1 + r2 th_2).  The
    stiff variant's mesh modes (4.9 and 6.6 kHz, w h = 3-4 at h = 1e-4 s, past DOPRI5's
    stability limit) keep the integrator's steps below simulate's 1e-4 s step cap; the soft
    variant's (<= 600 Hz) let them sit on it.
    Returns the driveline and (P, M, k, c) written out by hand.
    """
    r = 0.04
    masses = (0.1, 0.01, 0.02, 0.005) if soft else (0.1, 0.01, 0.002, 5e-4)
    inertias = tuple(Inertia(name, value) for name, value in zip('fhou', masses))
    k = np.array([800.0, 2.0e6, 1.0e6]) if soft else np.array([800.0, 1.0e9, 5.0e8])
    c = np.array([1.2, 30.0, 10.0]) if soft else np.array([1.2, 3200.0, 1600.0])
    couplings = (Coupling('clutch_damper', LinearShaft(k[0]), {'f': 1.0, 'h': -1.0}),
                 Coupling('engaged_mesh', GearMesh(k[1], 0.0), {'h': r, 'o': r}),
                 Coupling('unloaded_mesh', GearMesh(k[2], 0.0), {'h': r, 'u': r}))
    p = np.array([[1.0, -1.0, 0.0, 0.0], [0.0, r, r, 0.0], [0.0, r, 0.0, r]])
    return Driveline('linear', inertias, couplings, 'f', roles=ROLES), \
        (p, np.diag(masses), k, c)


def _steady_amplitudes(p: np.ndarray, m: np.ndarray, k: np.ndarray, c: np.ndarray,
                       omega: float, torque: float) -> np.ndarray:
    """Return |delta_j| of the harmonic steady state (K - w^2 M + j w C) theta = e_f T."""
    stiffness, damping = p.T @ np.diag(k) @ p, p.T @ np.diag(c) @ p
    force = np.zeros(m.shape[0])
    force[0] = torque
    theta = scipy.linalg.solve(stiffness - omega ** 2 * m + 1j * omega * damping, force)
    return np.abs(p @ theta)


def test_slowest_decay_time_is_that_of_the_closed_form_damped_mode(
        scenario_factory: Callable[..., Scenario]) -> None:
    """A 2-inertia shaft with damper c decays with 1/sigma = 2 m_eff / c (underdamped)."""
    driveline = Driveline('pair', (Inertia('a', 0.2), Inertia('b', 0.05)),
                          (Coupling('clutch_damper', LinearShaft(100.0), {'a': 1.0, 'b': -1.0}),),
                          'a')
    scenario = scenario_factory(driveline, [0.05], TorqueProfile(0.0, (), ()), 100.0)
    m_eff = 1.0 / (1.0 / 0.2 + 1.0 / 0.05)
    assert slowest_decay_s(scenario) == pytest.approx(2.0 * m_eff / 0.05, rel=1e-9)


def test_simulate_converges_to_the_harmonic_steady_state_of_a_linear_driveline(
        scenario_factory: Callable[..., Scenario]) -> None:
    """Steady-state detection stops as quiet, at the frequency-response P-P."""
    driveline, (p, m, k, c) = _three_coupling_linear_driveline()
    omega, torque = 2.0 * math.pi * 50.0, 40.0
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (torque,), (0.3,)), omega)
    decay = slowest_decay_s(scenario)
    steady = SteadyState(cycles=10, tolerance=1e-3, max_duration_s=30.0)
    # The stiff meshes are quasi-static at 50 Hz: their accelerations are residuals
    # ~(50 Hz / 6 kHz)^2 of the terms that make them up, hence the tight rtol.
    result = simulate(scenario, steady=steady,
                      options=EngineOptions(rtol=1e-10, sample_rate_hz=20000.0))
    assert result.converged and result.steady_kind == 'quiet'
    assert result.steady.decay_s == pytest.approx(decay)
    assert decay <= result.simulated_s < steady.max_duration_s
    window = steady.cycles / 50.0
    assert result.simulated_s == pytest.approx(len(result.windows) * window, rel=1e-12)
    amplitude = _steady_amplitudes(p, m, k, c, omega, torque)
    expected = 2.0 * omega ** 2 * amplitude
    # sampling a sine at 400 samples per cycle loses at most 1 - cos(pi/400) = 3e-5 of its
    # P-P; the transient still to come is below the tolerance
    assert result.engaged.pp_acceleration_m_s2 == pytest.approx(expected[1], rel=1.5e-3)
    assert result.unloaded.pp_acceleration_m_s2 == pytest.approx(expected[2], rel=1.5e-3)


def _fake_windows(pp: Callable[[float], float], impact=metrics.NO_IMPACT) -> Callable:
    """Return a window_metrics whose P-P at the window's end time t is pp(t)."""
    def fake(rows, spec, firing_hz, band_hz=None):
        gear = GearMetrics(pp(rows[-1, 0]), impact, 0.0, 0.0, 0.0, 0.0)
        return metrics.WindowMetrics((gear, gear), (0.0, 0.0), (0.0, 0.0), 0.0,
                                     float(rows[0, 0]), float(rows[-1, 0]))
    return fake


def _predicted_stop(pp: Callable[[float], float], window: float, tau: float,
                    tolerance: float) -> int:
    """Return the window count at which the documented quiet criterion first holds twice.

    At window k (end t = k w) the drift D against the window ending at t - tau (rounded
    down to a window) bounds what is still to come by D / (exp(lag / tau) - 1).
    """
    lag = math.ceil(tau / window - 1e-9)
    agreeing = 0
    k = 0
    while True:
        k += 1
        if k <= lag:
            continue
        a, b = pp(k * window), pp((k - lag) * window)
        bound = abs(a - b) / max(a, b) / (math.exp(lag * window / tau) - 1.0)
        agreeing = agreeing + 1 if bound <= tolerance else 0
        if agreeing == 2:
            return k


@pytest.mark.parametrize('eps,tau,tolerance', [(2.0, 0.15, 0.01), (0.5, 0.4, 0.002),
                                               (0.3, 2.0, 0.005), (5.0, 0.05, 0.05)])
def test_quiet_steady_state_stops_where_the_remaining_drift_is_below_tolerance(
        scenario_factory: Callable[..., Scenario], monkeypatch: pytest.MonkeyPatch,
        eps: float, tau: float, tolerance: float) -> None:
    """With window P-P = P (1 + eps exp(-t/tau)), simulate stops at the predicted window.

    The P-P it reports is within the tolerance of P itself.  Adjacent windows of a slow
    decay (tau = 2 s) agree to 0.5 % long before that: a detector comparing them would
    stop several per cent early.
    """
    driveline, (_, _, _, c) = _three_coupling_linear_driveline()
    omega = 2.0 * math.pi * 50.0
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (1.0,), (0.0,)), omega)

    def pp(t: float) -> float:
        return 10.0 * (1.0 + eps * math.exp(-t / tau))

    monkeypatch.setattr(simulate_module, 'window_metrics', _fake_windows(pp))
    steady = SteadyState(cycles=5, tolerance=tolerance, decay_s=tau, max_duration_s=60.0)
    window = steady.cycles / 50.0
    expected = _predicted_stop(pp, window, tau, tolerance)
    assert expected * window < steady.max_duration_s
    result = simulate(scenario, steady=steady, options=EngineOptions(sample_rate_hz=2000.0))
    assert result.converged and result.steady_kind == 'quiet'
    assert len(result.windows) == expected
    assert result.simulated_s == pytest.approx(expected * window, rel=1e-12)
    assert result.engaged.pp_acceleration_m_s2 == pytest.approx(10.0, rel=tolerance)
    if tau >= 1.0:  # the adjacent-window test would already have passed, far from P
        adjacent = next(k for k in range(2, expected) if
                        metrics.relative_change(pp(k * window), pp((k - 1) * window))
                        <= tolerance)
        assert metrics.relative_change(pp(adjacent * window), 10.0) > 3 * tolerance


def test_rattling_steady_state_reports_the_mean_and_spread_of_its_windows(
        scenario_factory: Callable[..., Scenario], monkeypatch: pytest.MonkeyPatch) -> None:
    """Windows with impacts settle for one decay time, then report statistics of N windows."""
    driveline, (_, _, _, c) = _three_coupling_linear_driveline()
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (1.0,), (0.0,)),
                                2.0 * math.pi * 50.0)
    rng = np.random.default_rng(7)
    values = {}

    def pp(t: float) -> float:
        return values.setdefault(round(t, 9), float(rng.uniform(900.0, 1100.0)))

    monkeypatch.setattr(simulate_module, 'window_metrics',
                        _fake_windows(pp, metrics.DOUBLE_SIDED))
    steady = SteadyState(cycles=5, decay_s=0.35, statistics_windows=8, max_duration_s=10.0)
    result = simulate(scenario, steady=steady, options=EngineOptions(sample_rate_hz=2000.0))
    assert result.converged and result.steady_kind == 'statistical'
    # windows of 0.1 s: those starting at or after 0.35 s are settled; 8 of them end at 1.2 s
    assert result.simulated_s == pytest.approx(1.2, rel=1e-12)
    last = [values[round(0.1 * k, 9)] for k in range(5, 13)]
    assert result.statistics['windows'] == 8
    assert result.engaged.pp_acceleration_m_s2 == pytest.approx(np.mean(last), rel=1e-12)
    spread = result.statistics['engaged_pp_m_s2']
    assert spread['std'] == pytest.approx(np.std(last, ddof=1), rel=1e-12)
    assert spread['max'] == pytest.approx(max(last), rel=1e-12)
    assert result.engaged.impact == metrics.DOUBLE_SIDED


def _predicted_statistical_stop(pp: Callable[[float], float], window: float, tau: float,
                                n: int, tolerance: float) -> int:
    """Return the window count at which the documented statistical criterion first holds.

    The windows starting at or after tau are settled; of the last n of them, the means of
    the first and the second half may differ by 2 standard errors plus tolerance x mean.
    """
    first = math.ceil(tau / window - 1e-9) + 1  # the first settled window ends here
    k = first + n - 1
    while True:
        values = np.array([pp(i * window) for i in range(k - n + 1, k + 1)])
        a, b = values[:n // 2], values[n - n // 2:]
        error = math.sqrt((a.var(ddof=1) + b.var(ddof=1)) / (n // 2))
        if abs(b.mean() - a.mean()) <= 2.0 * error + tolerance * values.mean():
            return k
        k += 1


def test_a_rattling_trace_still_drifting_is_steady_only_once_its_windows_show_no_trend(
        scenario_factory: Callable[..., Scenario], monkeypatch: pytest.MonkeyPatch) -> None:
    """A rattle regime settling for several decay times is not reported mid-drift.

    Window P-P = 5000 (1 + 1.6 exp(-t / 1 s)) with 2 % scatter, as clutch B's unloaded
    pair in coast falls from 13000 to 5000 m/s^2 over seconds while the linear modes
    decay in 0.35 s: 8 settled windows are in at 1.2 s (P-P still 2.4x its final value),
    but their halves differ by much more than their scatter.
    """
    driveline, (_, _, _, c) = _three_coupling_linear_driveline()
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (1.0,), (0.0,)),
                                2.0 * math.pi * 50.0)
    rng = np.random.default_rng(3)
    values = {}

    def pp(t: float) -> float:
        key = round(t, 9)
        if key not in values:
            values[key] = 5000.0 * (1.0 + 1.6 * math.exp(-t)) * rng.uniform(0.98, 1.02)
        return values[key]

    monkeypatch.setattr(simulate_module, 'window_metrics',
                        _fake_windows(pp, metrics.DOUBLE_SIDED))
    steady = SteadyState(cycles=5, decay_s=0.35, statistics_windows=8, max_duration_s=20.0)
    expected = _predicted_statistical_stop(pp, 0.1, 0.35, 8, steady.tolerance)
    result = simulate(scenario, steady=steady, options=EngineOptions(sample_rate_hz=2000.0))
    assert result.converged and result.steady_kind == 'statistical'
    assert len(result.windows) == expected
    assert result.simulated_s > 2.5  # not at 1.2 s, where 8 settled windows are first in
    # the reported mean lies near the settled level (the trend left is below what the
    # scatter of 8 windows can show), not on the way down to it (2.4x at 1.2 s)
    assert result.engaged.pp_acceleration_m_s2 == pytest.approx(5000.0, rel=0.15)
    assert metrics.stationary([900.0, 1100.0] * 4, 0.005)
    assert not metrics.stationary([1000.0 + 50.0 * i for i in range(8)], 0.005)


def test_steady_state_gives_up_unconverged_at_max_duration(
        scenario_factory: Callable[..., Scenario], monkeypatch: pytest.MonkeyPatch) -> None:
    """A decay too slow for the tolerance stops at max_duration_s, not converged."""
    driveline, (_, _, _, c) = _three_coupling_linear_driveline()
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (1.0,), (0.0,)),
                                2.0 * math.pi * 50.0)
    monkeypatch.setattr(simulate_module, 'window_metrics',
                        _fake_windows(lambda t: 10.0 * (1.0 + math.exp(-t / 50.0))))
    result = simulate(scenario, steady=SteadyState(cycles=5, tolerance=1e-4, decay_s=0.2,
                                                   max_duration_s=0.55),
                      options=EngineOptions(sample_rate_hz=2000.0))
    assert not result.converged and result.steady_kind is None
    assert result.simulated_s == 0.55
    assert len(result.windows) == 5     # five full 0.1 s windows; the last 0.05 s is no window
    assert result.samples[-1, 0] - result.samples[0, 0] == pytest.approx(0.1, abs=1e-3)


def test_fixed_duration_run_lasts_exactly_that_long(
        scenario_factory: Callable[..., Scenario]) -> None:
    """simulate(duration_s=...) reports simulated_s == duration_s, even mid-window."""
    driveline, (_, _, _, c) = _three_coupling_linear_driveline()
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (10.0,), (0.0,)),
                                2.0 * math.pi * 50.0)
    result = simulate(scenario, duration_s=0.13, steady=SteadyState(cycles=2),
                      options=EngineOptions(sample_rate_hz=10000.0))
    assert result.simulated_s == 0.13
    assert result.samples[-1, 0] == pytest.approx(0.13)
    assert len(result.windows) == 3     # 0.04, 0.08 and 0.12 s; the last 0.01 s is no window
    # The metrics cover one full window (0.04 s) ending at 0.13 s, not the 0.01 s remainder.
    assert result.samples[0, 0] == pytest.approx(0.09, abs=2e-4)


def test_fixed_duration_run_of_a_smooth_driveline_completes(
        scenario_factory: Callable[..., Scenario]) -> None:
    """A soft linear driveline (steps on the 1e-4 s cap) runs to duration_s = 0.13 s."""
    driveline, (_, _, _, c) = _three_coupling_linear_driveline(soft=True)
    scenario = scenario_factory(driveline, c, TorqueProfile(0.0, (10.0,), (0.0,)),
                                2.0 * math.pi * 50.0)
    result = simulate(scenario, duration_s=0.13, steady=SteadyState(cycles=2),
                      options=EngineOptions(sample_rate_hz=10000.0))
    assert result.simulated_s == 0.13
