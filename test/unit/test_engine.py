"""Engine torque (Eq. 29), the coast effective torque (Eqs. 30-31, Table 5) and drags (Table 3).

References are the paper's printed tables, written out here.
"""

import cmath
import math

import numpy as np
import pytest

from rattle_sim.model.engine import engine_torque, firing_frequency, TorqueProfile
from rattle_sim.model.presets import load_preset
from rattle_sim.model.scenario import build_scenario

# Table 5, "effective component" column: T_M, T_p1..T_p6 [N·m], phi_p1..phi_p6 [rad].
TABLE_5_MEAN = -170.3
TABLE_5_AMPLITUDES = (548.9, 129.7, 50.7, 24.2, 14.6, 8.6)
TABLE_5_PHASES = (1.45, 0.81, 0.06, -0.85, -1.62, -2.32)

# Table 3 drags [N·m] (second row read as T_Do, MODEL_NOTES §5) and the gear radii [m] of §2.
TABLE_3 = {1800: {'T_Di': 13.3, 'T_Do': 10.3, 'T_Du': 1.38, 'T_DVE2': 189.0},
           3000: {'T_Di': 26.9, 'T_Do': 20.7, 'T_Du': 2.8, 'T_DVE2': 189.0}}
TABLE_2_MEAN = {1800: 168.9, 3000: 192.32}
R_IE, R_OE, R_IU, R_OU = 35.5e-3, 46.0e-3, 45.9e-3, 35.6e-3


def test_coast_effective_torque_reproduces_table_5_to_printed_precision() -> None:
    """EngineMap.coast_profile(3000) is Table 5's effective column within one printed unit."""
    profile = load_preset('clutch_a').engine_map().coast_profile(3000.0)
    assert profile.mean == pytest.approx(TABLE_5_MEAN, abs=0.1)
    assert profile.n_harmonics == 6
    # The paper truncates: amplitude 4 computes to 24.27 but is printed as 24.2, which is
    # still within one unit (0.1) of the last printed digit.
    np.testing.assert_allclose(profile.amplitudes, TABLE_5_AMPLITUDES, rtol=0.0, atol=0.1)
    np.testing.assert_allclose(profile.phases, TABLE_5_PHASES, rtol=0.0, atol=0.01)


def test_first_coast_harmonic_is_the_phasor_difference_of_model_notes_6() -> None:
    """41.5 at -1.90 minus 589.6 at -1.71 is 548.9 at 1.45 (Eq. 31c)."""
    z = cmath.rect(41.5, -1.90) - cmath.rect(589.6, -1.71)
    assert abs(z) == pytest.approx(548.9, abs=0.05)
    assert cmath.phase(z) == pytest.approx(1.45, abs=0.005)
    profile = load_preset('clutch_a').engine_map().coast_profile(3000.0)
    assert profile.amplitudes[0] == pytest.approx(abs(z), rel=1e-12)
    assert profile.phases[0] == pytest.approx(cmath.phase(z), abs=1e-12)


def test_coast_profile_as_a_time_signal_is_idle_minus_wot_3000() -> None:
    """T_Ec(t) = T_E,700(t) - T_E,3000(t) sample by sample (Eqs. 30-31), Eq. 29 by hand."""
    omega = 2.0 * math.pi * 100.0
    idle = (22.0, (41.5, 14.4, 4.3, 2.7, 1.8, 1.0), (-1.90, -2.69, 2.25, 0.64, -0.38, -1.37))
    wot = (192.32, (589.6, 143.3, 53.3, 24.2, 14.1, 8.1), (-1.71, -2.37, 3.14, 2.18, 1.40, 0.72))

    def eq29(t: np.ndarray, mean: float, amps: tuple, phases: tuple) -> np.ndarray:
        return mean + sum(a * np.cos(i * omega * t + p)
                          for i, (a, p) in enumerate(zip(amps, phases), start=1))

    t = np.linspace(0.0, 0.02, 401)
    profile = load_preset('clutch_a').engine_map().coast_profile(3000.0)
    np.testing.assert_allclose(profile.torque(t, omega), eq29(t, *idle) - eq29(t, *wot),
                               rtol=1e-12, atol=1e-9)


def test_packed_excitation_evaluates_eq29() -> None:
    """The packed excitation gives T_M + sum T_pi cos(i Omega t + phi_pi) (Table 2, 1800 rpm)."""
    profile = TorqueProfile(168.9, (251.5, 106.9, 29.8, 24.2, 18.0),
                            (-1.93, -2.58, 2.16, 0.72, -0.09))
    omega = 2.0 * math.pi * 60.0
    packed = profile.excitation(omega)
    for t in np.linspace(0.0, 0.05, 37):
        expected = 168.9 + sum(a * math.cos(i * omega * t + p) for i, (a, p) in
                               enumerate(zip(profile.amplitudes, profile.phases), start=1))
        assert engine_torque(t, packed) == pytest.approx(expected, rel=1e-12, abs=1e-9)


@pytest.mark.parametrize('n', [1, 6, 60, 200])
def test_engine_torque_is_eq29_for_any_number_of_harmonics(n: int) -> None:
    """T_E matches Eq. 29 summed directly (math.cos per term) to 1e-12 of its amplitude sum.

    T_E is periodic in Omega t, so one firing period covers every phase (and keeps the
    reference's own argument rounding, i Omega t, below 2e-13 rad).  A power-basis form
    of the same sum (Chebyshev polynomials in cos Omega t) loses ~1e6 N m at 60
    harmonics; the rotation recurrence stays at rounding level.
    """
    rng = np.random.default_rng(n)
    amplitudes = rng.uniform(0.0, 600.0, n)
    phases = rng.uniform(-math.pi, math.pi, n)
    profile = TorqueProfile(150.0, tuple(amplitudes), tuple(phases))
    omega = 2.0 * math.pi * 100.0
    times = rng.uniform(0.0, 2.0 * math.pi / omega, 400)
    got = engine_torque(times, profile.excitation(omega))
    expected = [150.0 + math.fsum(a * math.cos(i * (omega * t) + p) for i, (a, p) in
                                  enumerate(zip(amplitudes, phases), start=1)) for t in times]
    scale = 150.0 + amplitudes.sum()
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12 * scale)


@pytest.mark.parametrize('rpm,hz', [(1800.0, 60.0), (3000.0, 100.0), (700.0, 700.0 / 30.0)])
def test_firing_frequency_of_a_four_cylinder_four_stroke_engine(rpm: float, hz: float) -> None:
    """Omega_p = 2 pi * 2 * rpm / 60: 60 Hz at 1800 rpm, 100 Hz at 3000 rpm."""
    assert firing_frequency(rpm) / (2.0 * math.pi) == pytest.approx(hz, rel=1e-12)
    condition = 'coast' if rpm == 3000.0 else 'wot'
    if rpm != 700.0:
        scenario = build_scenario('clutch_a', condition, rpm)
        assert scenario.firing_hz == pytest.approx(hz, rel=1e-12)


@pytest.mark.parametrize('rpm', [1800, 3000])
def test_drag_torques_of_table_3_balance_the_mean_engine_torque(rpm: int) -> None:
    """T_Di + (R_ie/R_oe)(T_Do + T_DVE2) + (R_iu/R_ou) T_Du = T_M (MODEL_NOTES §5)."""
    d = TABLE_3[rpm]
    balance = d['T_Di'] + R_IE / R_OE * (d['T_Do'] + d['T_DVE2']) + R_IU / R_OU * d['T_Du']
    assert balance == pytest.approx(TABLE_2_MEAN[rpm], abs=0.05)
    preset_drags = load_preset('clutch_a').drag_table().at(float(rpm))
    assert preset_drags == pytest.approx({'input_shaft': d['T_Di'], 'output_shaft': d['T_Do'],
                                          'unloaded_gear': d['T_Du'], 'vehicle': d['T_DVE2']})


def _rigid_body_vector() -> np.ndarray:
    """Null vector of Eq. 26d's P: theta_f = theta_h = theta_i = 1, output side reversed."""
    return np.array([1.0, 1.0, 1.0, -R_IU / R_OU, -R_IE / R_OE, -R_IE / R_OE])


@pytest.mark.parametrize('preset,rpm', [('clutch_a', 1800.0), ('clutch_b', 3000.0),
                                        ('clutch_c', 1800.0)])
def test_wot_mean_loads_do_no_work_on_the_rigid_body_mode(preset: str, rpm: float) -> None:
    """At the WOT static point the net generalized force on the rigid-body mode is ~0."""
    scenario = build_scenario(preset, 'wot', rpm)
    driveline = scenario.driveline
    u = _rigid_body_vector()
    np.testing.assert_allclose(driveline.projection() @ u, 0.0, atol=1e-15)
    mean = scenario.profile.mean
    load = driveline.engine_vector() * mean + scenario.drag_torques
    assert abs(u @ load) < 1e-3 * mean


@pytest.mark.parametrize('preset,rpm', [('clutch_a', 1800.0), ('clutch_c', 3000.0)])
def test_wot_static_clutch_torque_equals_the_mean_engine_torque(preset: str, rpm: float) -> None:
    """The clutch carries T_M less the flywheel's share of the (tiny) rigid-body acceleration."""
    scenario = build_scenario(preset, 'wot', rpm)
    driveline = scenario.driveline
    mean = scenario.profile.mean
    u = _rigid_body_vector()
    m = driveline.mass_matrix()
    load = driveline.engine_vector() * mean + scenario.drag_torques
    rigid_accel = (u @ load) / (u @ m @ u)
    clutch = scenario.static_forces[driveline.index('clutch_damper')]
    assert clutch == pytest.approx(mean - m[0, 0] * rigid_accel, rel=1e-9)
    assert clutch == pytest.approx(mean, rel=1e-4)
