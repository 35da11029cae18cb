"""Linear modes at the static point against the paper's LTI model (Eqs. 1-4, §3.1, §4.1)."""

import math

import numpy as np
import pytest
import scipy.linalg

from rattle_sim.model.linear import mobility, modes, stiffness_matrix
from rattle_sim.model.scenario import build_scenario

G = 9.80665
KGFM_PER_DEG = G * 180.0 / math.pi

# §2 of the paper, with the two swapped labels corrected (MODEL_NOTES §2).
I_F, I_H, I_IE, I_OU, I_OG, I_VE2 = 0.138, 5.76e-3, 4.53e-3, 5.23e-4, 7.80e-3, 3.27
K_C = 3.27 * KGFM_PER_DEG
K_I, K_G, K_VE2 = 1.0e4, 2.7e8, 663.0
R_IE, R_OE, R_IU, R_OU = 35.5e-3, 46.0e-3, 45.9e-3, 35.6e-3


def eq4_stiffness(k_c: float) -> np.ndarray:
    """Return the paper's K matrix of Eq. (4), order [f, h, ie, ou, OG, VE2]."""
    return np.array([
        [k_c, -k_c, 0.0, 0.0, 0.0, 0.0],
        [-k_c, k_c + K_I, -K_I, 0.0, 0.0, 0.0],
        [0.0, -K_I, K_I + K_G * (R_IU ** 2 + R_IE ** 2), K_G * R_IU * R_OU, K_G * R_IE * R_OE,
         0.0],
        [0.0, 0.0, K_G * R_IU * R_OU, K_G * R_OU ** 2, 0.0, 0.0],
        [0.0, 0.0, K_G * R_IE * R_OE, 0.0, K_G * R_OE ** 2 + K_VE2, -K_VE2],
        [0.0, 0.0, 0.0, 0.0, -K_VE2, K_VE2],
    ])


def eq4_frequencies(k_c: float, masses: tuple) -> np.ndarray:
    """Return the natural frequencies [Hz] of Eqs. 1-4, ascending."""
    w2 = scipy.linalg.eigh(eq4_stiffness(k_c), np.diag(masses), eigvals_only=True)
    return np.sort(np.sqrt(np.clip(w2, 0.0, None))) / (2.0 * math.pi)


def _clutch_mode_hz(scenario) -> float:
    result = modes(scenario)
    return float(result.frequencies_hz[result.mode_of('clutch_damper')])


def test_clutch_a_wot_clutch_mode_is_60_hz() -> None:
    """With k_c = 3.27 kgf·m/deg the clutch mode is at 60 Hz within 2% (§3.1)."""
    assert _clutch_mode_hz(build_scenario('clutch_a', 'wot', 1800.0)) == pytest.approx(
        60.0, rel=0.02)


def test_clutch_a_coast_stopper_clutch_mode_is_102_hz() -> None:
    """On the coast stopper (4 x k_c) the clutch mode is at 102 Hz within 2% (§4.1)."""
    assert _clutch_mode_hz(build_scenario('clutch_a', 'coast', 3000.0)) == pytest.approx(
        102.0, rel=0.02)


@pytest.mark.parametrize('condition,rpm,paper_hz,printed_hz',
                         [('wot', 1800.0, 60.0, 50.0), ('coast', 3000.0, 102.0, 82.0)])
def test_as_printed_inertia_reading_moves_the_clutch_mode_away_from_the_paper(
        condition: str, rpm: float, paper_hz: float, printed_hz: float) -> None:
    """As printed (labels not swapped) the clutch mode is near 50 / 82 Hz (MODEL_NOTES §2)."""
    scenario = build_scenario('clutch_a', condition, rpm, inertia_reading='as_printed')
    inertias = {i.name: i.value for i in scenario.driveline.inertias}
    assert inertias['unloaded_gear'] == I_OG and inertias['output_shaft'] == I_OU
    f = _clutch_mode_hz(scenario)
    assert abs(f - paper_hz) > 0.02 * paper_hz
    assert f == pytest.approx(printed_hz, rel=0.03)


@pytest.mark.parametrize('condition,rpm,k_c', [('wot', 1800.0, K_C), ('coast', 3000.0, 4 * K_C)])
def test_modes_equal_an_eigen_solve_of_the_paper_eq4_matrices(
        condition: str, rpm: float, k_c: float) -> None:
    """linear.modes frequencies equal eig(K of Eq. 4, M of Eq. 3) built by hand."""
    scenario = build_scenario('clutch_a', condition, rpm)
    np.testing.assert_allclose(stiffness_matrix(scenario), eq4_stiffness(k_c), rtol=1e-12,
                               atol=1e-9)
    expected = eq4_frequencies(k_c, (I_F, I_H, I_IE, I_OU, I_OG, I_VE2))
    got = modes(scenario).frequencies_hz
    assert list(got) == sorted(got)
    np.testing.assert_allclose(got[1:], expected[1:], rtol=1e-9)
    assert got[0] < 1e-3 and expected[0] < 1e-3


def test_as_printed_modes_equal_eq4_with_the_printed_inertias() -> None:
    """The as-printed reading is Eq. 4 with I_ou = 7.80e-3 and I_OG = 5.23e-4."""
    scenario = build_scenario('clutch_a', 'wot', 1800.0, inertia_reading='as_printed')
    expected = eq4_frequencies(K_C, (I_F, I_H, I_IE, I_OG, I_OU, I_VE2))
    np.testing.assert_allclose(modes(scenario).frequencies_hz[1:], expected[1:], rtol=1e-9)


def test_mode_shapes_are_unit_peak_generalized_eigenvectors() -> None:
    """Each shape v solves K v = w^2 M v and has a largest entry of +1."""
    scenario = build_scenario('clutch_a', 'wot', 1800.0)
    result = modes(scenario)
    k = eq4_stiffness(K_C)
    m = np.diag([I_F, I_H, I_IE, I_OU, I_OG, I_VE2])
    for i, f in enumerate(result.frequencies_hz):
        v = result.shapes[:, i]
        assert v[np.argmax(np.abs(v))] == pytest.approx(1.0, rel=1e-12)
        w2 = (2.0 * math.pi * f) ** 2
        np.testing.assert_allclose(k @ v, w2 * (m @ v), rtol=1e-6,
                                   atol=1e-12 * np.linalg.norm(k) * np.linalg.norm(v))
    np.testing.assert_allclose(result.energy_fractions[:, 1:].sum(axis=0), 1.0, rtol=1e-9)


def test_mobility_at_low_frequency_is_the_rigid_body_mobility() -> None:
    """Far below the first flexible mode Y_ou = j w theta_ou / T tends to the rigid body's."""
    scenario = build_scenario('clutch_a', 'wot', 1800.0)
    f = 0.05
    u = np.array([1.0, 1.0, 1.0, -R_IU / R_OU, -R_IE / R_OE, -R_IE / R_OE])
    m_rigid = u @ np.diag([I_F, I_H, I_IE, I_OU, I_OG, I_VE2]) @ u
    # theta = u (u . e_E) T / (-w^2 m_rigid)  =>  j w theta_ou = -j u_ou / (w m_rigid)
    w = 2.0 * math.pi * f
    expected = -1j * u[3] / (w * m_rigid)
    got = mobility(scenario, np.array([f]))[0]
    assert got == pytest.approx(expected, rel=2e-2)
