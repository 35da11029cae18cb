"""Coupling laws against the paper's piecewise definitions (Eqs. 5, 8, 12, 13, 20, 21).

Every reference here is written out in the test from the paper (Table 1, Table 7,
MODEL_NOTES §3-§4), in the paper's units, and converted with 1 kgf·m = 9.80665 N·m.
"""

import dataclasses
import math
from typing import Sequence, Union

import numpy as np
import pytest

from rattle_sim.model.laws import ClutchDamper, GearMesh
from rattle_sim.model.presets import load_preset

G = 9.80665
DEG = math.pi / 180.0
KGFM_PER_DEG = G / DEG  # N·m/rad per kgf·m/deg

# Table 1 (clutch types A, B, C and the DMF spring) and Table 7 (modified clutch), paper
# units: stiffness kgf·m/deg, hysteresis kgf·m, stage END angles in degrees (negative side
# printed negative). Coast stoppers from §4.3: 4 x 3.27 kgf·m/deg at -8.51 deg (A) and
# -13.51 deg (B).
TABLE_1 = {
    'clutch_a': {'k': [0.018, 0.11, 1.06, 3.27], 'H': [0.1, 0.2, 2.0, 2.7],
                 'pos': [3.0, 9.0, 17.0, 22.5], 'neg': [-2.0, -3.0, -5.0, -8.5],
                 'stopper': -8.51},
    'clutch_b': {'k': [0.89, 1.52], 'H': [2.0, 2.7], 'pos': [0.0, 13.5], 'neg': [-11.0, -14.0],
                 'stopper': -13.51},
    'clutch_c': {'k': [0.016, 0.05, 0.5, 1.01], 'H': [0.09, 0.1, 2.0, 2.7],
                 'pos': [6.0, 15.0, 15.0, 36.5], 'neg': [-5.0, -5.0, -15.0, -26.5],
                 'stopper': None},
    'clutch_modified': {'k': [0.018, 0.11, 1.06], 'H': [0.1, 0.2, 2.0],
                        'pos': [3.0, 9.0, 27.0], 'neg': [-3.0, -9.0, -27.0], 'stopper': None},
    'dmf': {'k': [1.0], 'H': [2.0], 'pos': [27.0], 'neg': [-27.0], 'stopper': None},
}
STOPPER_KGFM_PER_DEG = 4.0 * 3.27

#: Clutch B preload (Table 1, Eq. 20) [kgf·m] and its angle [deg].
PRELOAD_B = (0.78, -0.17, 0.0)


def _law(preset: str, condition: str = 'wot') -> ClutchDamper:
    driveline = load_preset(preset).driveline(condition)
    name = 'dmf_spring' if preset == 'dmf' else 'clutch_damper'
    return driveline.coupling(name).law


def _si_table(preset: str, condition: str) -> dict:
    """Return Table 1's entry in SI with positive magnitudes and the stopper if engaged."""
    t = TABLE_1[preset]
    stopper = t['stopper'] if condition == 'coast' else None
    return {'k': [k * KGFM_PER_DEG for k in t['k']], 'H': [h * G for h in t['H']],
            'pos': [a * DEG for a in t['pos']], 'neg': [-a * DEG for a in t['neg']],
            'stopper': None if stopper is None else -stopper * DEG}


def _side_bounds(ends: Sequence[float], stopper: Union[float, None]) -> list:
    """Return the upper bound of each stage on one side (plus the stopper stage)."""
    bounds = list(ends[:-1]) + [math.inf if stopper is None else stopper]
    if stopper is not None:
        bounds.append(math.inf)
    return bounds


def piecewise_stiffness_torque(delta: float, slopes: Sequence[float], pos_ends: Sequence[float],
                               neg_ends: Sequence[float], stopper_k: Union[float, None] = None,
                               stopper_pos: Union[float, None] = None,
                               stopper_neg: Union[float, None] = None) -> float:
    """Return the piecewise-linear stiffness torque: stage slopes summed between stage ends.

    Stage i (1-based) spans [end_{i-1}, end_i] on each side (end_0 = 0); the last stage
    continues up to the stopper (or forever), the stopper stage beyond it.
    """
    ends, stop = (pos_ends, stopper_pos) if delta >= 0.0 else (neg_ends, stopper_neg)
    slopes = list(slopes) + ([stopper_k] if stop is not None else [])
    x = abs(delta)
    torque, lo = 0.0, 0.0
    for k, hi in zip(slopes, _side_bounds(ends, stop)):
        if x <= hi:
            torque += k * (x - lo)
            break
        torque += k * (hi - lo)
        lo = hi
    return math.copysign(torque, delta)


def piecewise_width(delta: float, widths: Sequence[float], pos_ends: Sequence[float],
                    neg_ends: Sequence[float]) -> float:
    """Return the loop width of the stage that ``delta`` lies in (past the last: H_N)."""
    ends = pos_ends if delta >= 0.0 else neg_ends
    x = abs(delta)
    for h, hi in zip(widths, _side_bounds(ends, None)):
        if x <= hi:
            return h
    return widths[-1]


def _transitions(t: dict) -> list:
    angles = list(t['pos'][:-1]) + [-a for a in t['neg'][:-1]]
    if t['stopper'] is not None:
        angles.append(-t['stopper'])
    return angles


def _grid_away_from(transitions: Sequence[float], margin: float, span: float = 0.7,
                    n: int = 2801) -> np.ndarray:
    grid = np.linspace(-span, span, n)
    keep = np.ones_like(grid, dtype=bool)
    for phi in transitions:
        keep &= np.abs(grid - phi) > margin
    return grid[keep]


def _eq20(delta: np.ndarray, t_pr1: float, t_pr2: float, sigma: float) -> np.ndarray:
    """Eq. 20: T_SPr = 1/2 T_Pr1 [tanh(sigma d) + 1] + 1/2 T_Pr2 [1 - tanh(sigma d)]."""
    th = np.tanh(sigma * np.asarray(delta))
    return 0.5 * t_pr1 * (th + 1.0) + 0.5 * t_pr2 * (1.0 - th)


PRESET_CASES = [('clutch_a', 'wot'), ('clutch_a', 'coast'), ('clutch_b', 'wot'),
                ('clutch_b', 'coast'), ('clutch_c', 'wot'), ('clutch_c', 'coast'),
                ('clutch_modified', 'wot'), ('dmf', 'wot'), ('dmf', 'coast')]


def test_two_stage_stiffness_torque_matches_piecewise_eq5_away_from_transitions() -> None:
    """A sharp (sigma = 1e6) two-stage damper equals Eq. 5 for asymmetric angles."""
    k1, k2 = 120.0, 900.0
    phi_p1, phi_n1 = 4.0 * DEG, 2.5 * DEG
    law = ClutchDamper((k1, k2), (0.0, 0.0), (phi_p1, 0.5), (phi_n1, 0.5), sigma=1e6)

    def eq5(d: float) -> float:
        if d > phi_p1:
            return k1 * phi_p1 + k2 * (d - phi_p1)
        if d < -phi_n1:
            return -k1 * phi_n1 + k2 * (d + phi_n1)
        return k1 * d

    grid = _grid_away_from([phi_p1, -phi_n1], 1e-3, span=0.3)
    expected = np.array([eq5(d) for d in grid])
    np.testing.assert_allclose(law.stiffness_torque(grid), expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(law.elastic(grid), expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(law.torque(grid, 0.0), expected, rtol=1e-12, atol=1e-9)


def test_three_stage_stiffness_torque_matches_piecewise_eq8_away_from_transitions() -> None:
    """A sharp three-stage damper equals Eq. 8 (with its middle condition read phi_p1 < d)."""
    k1, k2, k3 = 50.0, 400.0, 2500.0
    phi_p1, phi_p2 = 3.0 * DEG, 11.0 * DEG
    phi_n1, phi_n2 = 1.5 * DEG, 7.0 * DEG
    law = ClutchDamper((k1, k2, k3), (0.0, 0.0, 0.0), (phi_p1, phi_p2, 0.6),
                       (phi_n1, phi_n2, 0.6), sigma=1e6)

    def eq8(d: float) -> float:
        if d > phi_p2:
            return k1 * phi_p1 + k2 * (phi_p2 - phi_p1) + k3 * (d - phi_p2)
        if d > phi_p1:
            return k1 * phi_p1 + k2 * (d - phi_p1)
        if d > -phi_n1:
            return k1 * d
        if d > -phi_n2:
            return -k1 * phi_n1 + k2 * (d + phi_n1)
        return -k1 * phi_n1 - k2 * (phi_n2 - phi_n1) + k3 * (d + phi_n2)

    grid = _grid_away_from([phi_p1, phi_p2, -phi_n1, -phi_n2], 1e-3, span=0.4)
    expected = np.array([eq8(d) for d in grid])
    np.testing.assert_allclose(law.stiffness_torque(grid), expected, rtol=1e-12, atol=1e-9)


def test_smoothed_clutch_stiffness_matches_eq12_everywhere_including_transitions() -> None:
    """T_S of clutch A equals Eq. 12a-c with sigma_c = 1e3, transitions included."""
    t = _si_table('clutch_a', 'wot')
    law = _law('clutch_a')
    sigma = 1e3
    grid = np.linspace(-0.45, 0.45, 1801)
    grid = np.concatenate([grid, t['pos'][:-1], [-a for a in t['neg'][:-1]]])
    k = t['k']
    expected = k[0] * grid
    for i in range(1, len(k)):
        xp = grid - t['pos'][i - 1]
        xn = grid + t['neg'][i - 1]
        t_sp = xp * (np.tanh(sigma * xp) + 1.0)
        t_sn = xn * (np.tanh(sigma * xn) - 1.0)
        expected = expected + 0.5 * (k[i] - k[i - 1]) * (t_sp - t_sn)
    np.testing.assert_allclose(law.stiffness_torque(grid), expected, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize('preset,condition', PRESET_CASES)
def test_preset_clutch_stiffness_matches_piecewise_linear_table_1(preset: str,
                                                                  condition: str) -> None:
    """Each preset's damper, sharpened to sigma 1e6, is Table 1's piecewise-linear curve."""
    t = _si_table(preset, condition)
    law = dataclasses.replace(_law(preset, condition), sigma=1e6)
    stopper_k = STOPPER_KGFM_PER_DEG * KGFM_PER_DEG if t['stopper'] is not None else None
    grid = _grid_away_from(_transitions(t), 1e-3)
    expected = [piecewise_stiffness_torque(d, t['k'], t['pos'], t['neg'], stopper_k, None,
                                           t['stopper']) for d in grid]
    np.testing.assert_allclose(law.stiffness_torque(grid), expected, rtol=1e-11, atol=1e-8)


@pytest.mark.parametrize('preset,condition', PRESET_CASES)
def test_preset_clutch_stiffness_at_default_sigma_matches_piecewise_away_from_transitions(
        preset: str, condition: str) -> None:
    """With the paper's sigma_c = 1e3 the curve is piecewise linear 0.02 rad from transitions."""
    t = _si_table(preset, condition)
    law = _law(preset, condition)
    assert law.sigma == 1e3
    stopper_k = STOPPER_KGFM_PER_DEG * KGFM_PER_DEG if t['stopper'] is not None else None
    grid = _grid_away_from(_transitions(t), 0.02)
    expected = [piecewise_stiffness_torque(d, t['k'], t['pos'], t['neg'], stopper_k, None,
                                           t['stopper']) for d in grid]
    np.testing.assert_allclose(law.stiffness_torque(grid), expected, rtol=1e-11, atol=1e-8)


def test_clutch_c_zero_width_stages_jump_two_slopes_at_the_repeated_angle() -> None:
    """Clutch C: stage 3 (+15 deg, +15 deg) and stage 2 (-5, -5 deg) have zero width."""
    law = dataclasses.replace(_law('clutch_c'), sigma=1e6)
    k = [v * KGFM_PER_DEG for v in TABLE_1['clutch_c']['k']]
    h = 1e-3

    def slope(d: float) -> float:
        return float(law.stiffness_torque(d + h) - law.stiffness_torque(d - h)) / (2 * h)

    assert slope(14.0 * DEG) == pytest.approx(k[1], rel=1e-9)   # stage 2 below +15 deg
    assert slope(16.0 * DEG) == pytest.approx(k[3], rel=1e-9)   # straight into stage 4
    assert slope(-4.0 * DEG) == pytest.approx(k[0], rel=1e-9)   # stage 1 above -5 deg
    assert slope(-6.0 * DEG) == pytest.approx(k[2], rel=1e-9)   # straight into stage 3
    assert law.stage_stiffness(16.0 * DEG) == pytest.approx(k[3], rel=1e-12)
    assert law.stage_stiffness(-6.0 * DEG) == pytest.approx(k[2], rel=1e-12)


def test_clutch_b_with_phi_p1_zero_starts_the_positive_side_in_stage_2() -> None:
    """Clutch B: phi_p1 = 0, so any positive twist is on k_C2 and any negative one on k_C1."""
    law = dataclasses.replace(_law('clutch_b'), sigma=1e6)
    k1, k2 = (v * KGFM_PER_DEG for v in TABLE_1['clutch_b']['k'])
    for d in (0.01, 0.1, 13.0 * DEG):
        assert float(law.stiffness_torque(d)) == pytest.approx(k2 * d, rel=1e-12)
        assert law.stage_stiffness(d) == pytest.approx(k2, rel=1e-12)
    for d in (-0.01, -0.1, -10.0 * DEG):
        assert float(law.stiffness_torque(d)) == pytest.approx(k1 * d, rel=1e-12)
        assert law.stage_stiffness(d) == pytest.approx(k1, rel=1e-12)


@pytest.mark.parametrize('preset,condition', PRESET_CASES)
def test_hysteresis_loop_width_in_each_stage_is_h_i(preset: str, condition: str) -> None:
    """torque(d, +rate) - torque(d, -rate) is H_i in stage i and H_N on the stopper."""
    t = _si_table(preset, condition)
    law = _law(preset, condition)
    checked = 0
    for side, sign in (('pos', 1.0), ('neg', -1.0)):
        bounds = [0.0] + list(t[side][:-1]) + [t[side][-1] + 0.1]
        for i, h_i in enumerate(t['H']):
            lo, hi = bounds[i], bounds[i + 1]
            if t['stopper'] is not None and side == 'neg' and i == len(t['H']) - 1:
                hi = t['stopper']
            if hi - lo < 1e-3:
                continue  # a zero-width stage has no inside
            d = sign * 0.5 * (lo + hi)
            width = float(law.torque(d, 10.0) - law.torque(d, -10.0))
            assert width == pytest.approx(h_i, abs=1e-5), f'{side} stage {i + 1} at {d} rad'
            assert float(law.hysteresis_width(d)) == pytest.approx(h_i, abs=1e-5)
            checked += 1
    if t['stopper'] is not None:
        d = -(t['stopper'] + 0.05)
        width = float(law.torque(d, 10.0) - law.torque(d, -10.0))
        assert width == pytest.approx(t['H'][-1], abs=1e-5)
        checked += 1
    assert checked >= len(t['H'])


def test_one_stage_hysteresis_reduces_to_eq13() -> None:
    """A single stage: T_C - k d = H_1/2 tanh(sigma_c rate) (Eq. 13) at every rate."""
    k1, h1, sigma = 600.0, 19.6133, 1e3
    law = ClutchDamper((k1,), (h1,), (0.5,), (0.5,), sigma=sigma)
    rates = np.linspace(-5e-3, 5e-3, 201)
    for d in (-0.2, 0.0, 0.13):
        got = law.torque(np.full_like(rates, d), rates) - k1 * d
        np.testing.assert_allclose(got, 0.5 * h1 * np.tanh(sigma * rates), rtol=1e-12,
                                   atol=1e-12)


def test_clutch_b_preload_matches_eq20() -> None:
    """Clutch B's preload is Eq. 20: +0.78 kgf·m above phi_Pr = 0, -0.17 kgf·m below."""
    law = _law('clutch_b')
    t_pr1, t_pr2, phi_pr = (PRELOAD_B[0] * G, PRELOAD_B[1] * G, PRELOAD_B[2] * DEG)
    assert law.preload_angle == pytest.approx(phi_pr, abs=0.0)
    grid = np.linspace(-0.3, 0.3, 1201)
    np.testing.assert_allclose(law.preload_torque(grid), _eq20(grid, t_pr1, t_pr2, law.sigma),
                               rtol=1e-12, atol=1e-12)
    assert float(law.preload_torque(0.05)) == pytest.approx(0.78 * G, rel=1e-12)
    assert float(law.preload_torque(-0.05)) == pytest.approx(-0.17 * G, rel=1e-12)
    assert float(law.preload_torque(0.0)) == pytest.approx(0.5 * (0.78 - 0.17) * G, rel=1e-12)


def test_preload_angle_shifts_the_whole_clutch_curve_eq21() -> None:
    """With phi_Pr != 0 the stiffness, preload and hysteresis all act on d - phi_Pr."""
    phi_pr = 0.05
    k = (300.0, 1500.0, 4000.0)
    hh = (2.0, 5.0, 12.0)
    pos, neg = (0.06, 0.2, 0.4), (0.04, 0.15, 0.4)
    t_pr1, t_pr2 = 7.6, -1.7
    law = ClutchDamper(k, hh, pos, neg, preload_positive=t_pr1, preload_negative=t_pr2,
                       preload_angle=phi_pr, sigma=1e6)
    grid = _grid_away_from([phi_pr + a for a in (0.0, 0.06, 0.2, -0.04, -0.15)], 1e-3,
                           span=0.35)
    shifted = grid - phi_pr
    stiff = np.array([piecewise_stiffness_torque(d, k, pos, neg) for d in shifted])
    preload = np.where(shifted > 0.0, t_pr1, t_pr2)
    widths = np.array([piecewise_width(d, hh, pos, neg) for d in shifted])
    np.testing.assert_allclose(law.stiffness_torque(grid), stiff, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(law.preload_torque(grid), preload, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law.elastic(grid), stiff + preload, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(law.torque(grid, 1.0) - law.torque(grid, -1.0), widths,
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(law.torque(grid, 1.0), stiff + preload + 0.5 * widths,
                               rtol=1e-12, atol=1e-9)


def _mesh_piecewise(d: np.ndarray, k: float, half_b: float) -> np.ndarray:
    return np.where(d > half_b, k * (d - half_b), np.where(d < -half_b, k * (d + half_b), 0.0))


def test_gear_mesh_force_matches_piecewise_backlash_law_away_from_the_edges() -> None:
    """F = k(d - b/2) on the drive flank, 0 in the gap, k(d + b/2) on the coast flank."""
    k, b = 2.7e8, 1e-4
    mesh = GearMesh(k, b)  # sigma_g = 1e10 by default
    grid = np.linspace(-3e-4, 3e-4, 6001)
    grid = grid[(np.abs(grid - b / 2) > 1e-8) & (np.abs(grid + b / 2) > 1e-8)]
    np.testing.assert_allclose(mesh.force(grid, 0.0), _mesh_piecewise(grid, k, b / 2),
                               rtol=1e-12, atol=1e-9)
    assert mesh.stage_stiffness(0.0) == 0.0
    assert mesh.stage_stiffness(1e-4) == k
    assert mesh.stage_stiffness(-1e-4) == k


def test_gear_mesh_damping_acts_only_in_contact() -> None:
    """In the gap the force is zero at any rate; in contact the damper adds c * rate."""
    k, b, c = 2.7e8, 1e-4, 750.0
    mesh = GearMesh(k, b)
    rates = np.array([-50.0, -1.0, -1e-3, 0.0, 1e-3, 1.0, 50.0])
    for d in (-4.9e-5, -2e-5, 0.0, 3e-5, 4.9e-5):
        assert np.all(mesh.force(np.full_like(rates, d), rates, c) == 0.0)
    for d in (5.2e-5, 1.5e-4, -5.2e-5, -2e-4):
        elastic = float(_mesh_piecewise(np.array(d), k, b / 2))
        np.testing.assert_allclose(mesh.force(np.full_like(rates, d), rates, c),
                                   elastic + c * rates, rtol=1e-12, atol=1e-9)


def test_clutch_a_coast_stopper_is_four_times_k_c4_beyond_minus_8_51_deg() -> None:
    """Coast adds 4 x 3.27 kgf·m/deg beyond -8.51 deg with no extra hysteresis (§4.3)."""
    law = _law('clutch_a', 'coast')
    k_stop = 4.0 * 3.27 * KGFM_PER_DEG
    assert law.stopper_stiffness == pytest.approx(k_stop, rel=1e-12)
    assert law.stopper_negative == pytest.approx(8.51 * DEG, rel=1e-12)
    assert law.stopper_positive is None
    d1, d2 = -10.0 * DEG, -12.0 * DEG
    slope = float(law.elastic(d2) - law.elastic(d1)) / (d2 - d1)
    assert slope == pytest.approx(k_stop, rel=1e-9)
    assert law.stage_stiffness(-10.0 * DEG) == pytest.approx(k_stop, rel=1e-12)
    # Between the stage-4 end (-8.5 deg) and the stopper the slope is still k_C4.
    assert law.stage_stiffness(-8.505 * DEG) == pytest.approx(3.27 * KGFM_PER_DEG, rel=1e-12)
    # The positive side keeps stage 4 without a stopper.
    slope_pos = float(law.elastic(30.0 * DEG) - law.elastic(25.0 * DEG)) / (
        5.0 * DEG)
    assert slope_pos == pytest.approx(3.27 * KGFM_PER_DEG, rel=1e-9)
    for d in (-9.0 * DEG, -15.0 * DEG):
        width = float(law.torque(d, 5.0) - law.torque(d, -5.0))
        assert width == pytest.approx(2.7 * G, rel=1e-12)


def test_clutch_b_coast_stopper_begins_at_minus_13_51_deg() -> None:
    """Clutch B's coast stopper (4 x 3.27 kgf·m/deg) begins at -13.51 deg."""
    law = _law('clutch_b', 'coast')
    assert law.stopper_negative == pytest.approx(13.51 * DEG, rel=1e-12)
    assert law.stage_stiffness(-13.6 * DEG) == pytest.approx(4.0 * 3.27 * KGFM_PER_DEG,
                                                             rel=1e-12)
    assert law.stage_stiffness(-13.4 * DEG) == pytest.approx(1.52 * KGFM_PER_DEG, rel=1e-12)


@pytest.mark.parametrize('preset', ['clutch_a', 'clutch_b', 'clutch_c', 'clutch_modified'])
def test_wot_driveline_has_no_stopper(preset: str) -> None:
    """Under WOT the last stage continues past its end: no stopper stiffness."""
    law = _law(preset, 'wot')
    assert law.stopper_stiffness is None
    k_last = TABLE_1[preset]['k'][-1] * KGFM_PER_DEG
    far = -(abs(TABLE_1[preset]['neg'][-1]) + 5.0) * DEG
    slope = float(law.elastic(far - 0.02) - law.elastic(far)) / -0.02
    assert slope == pytest.approx(k_last, rel=1e-9)


# --- the non-smooth limit (pieces) against the same piecewise definitions --------------------

def _preload(delta, preset: str) -> np.ndarray:
    """Eq. 20 in the limit sigma -> inf: T_Pr1 above phi_Pr = 0, T_Pr2 below (clutch B only)."""
    if preset != 'clutch_b':
        return np.zeros_like(np.asarray(delta, dtype=float))
    return np.where(np.asarray(delta) >= 0.0, PRELOAD_B[0] * G, PRELOAD_B[1] * G)


@pytest.mark.parametrize('preset,condition', PRESET_CASES)
def test_pieces_are_table_1s_piecewise_linear_law(preset: str, condition: str) -> None:
    """Breakpoints at the stage transitions (and the stopper), Table 1's curve, ½H per stage."""
    t = _si_table(preset, condition)
    pieces = _law(preset, condition).pieces()
    transitions = sorted(set(_transitions(t)))   # a zero-width stage adds no breakpoint
    np.testing.assert_allclose(pieces.breakpoints, transitions, rtol=1e-14, atol=1e-15)
    stopper_k = STOPPER_KGFM_PER_DEG * KGFM_PER_DEG if t['stopper'] is not None else None
    grid = _grid_away_from(transitions + [0.0], 1e-6)
    expected = np.array([piecewise_stiffness_torque(d, t['k'], t['pos'], t['neg'], stopper_k,
                                                    None, t['stopper']) for d in grid])
    np.testing.assert_allclose(pieces.elastic(grid), expected + _preload(grid, preset),
                               rtol=1e-12, atol=1e-9)
    edges = [-1.0] + transitions + [1.0]
    for p in range(pieces.n_pieces):
        middle = 0.5 * (edges[p] + edges[p + 1])
        assert pieces.piece(middle) == p
        assert pieces.friction[p] == pytest.approx(
            0.5 * piecewise_width(middle, t['H'], t['pos'], t['neg']), rel=1e-12)
    assert all(pieces.gated)


def test_clutch_b_pieces_start_the_positive_side_in_stage_2_with_the_preload_step() -> None:
    """phi_p1 = 0: a breakpoint at 0 where the slope goes k1 -> k2 and the force steps up."""
    pieces = _law('clutch_b').pieces()
    k1, k2 = (v * KGFM_PER_DEG for v in TABLE_1['clutch_b']['k'])
    h1, h2 = (v * G for v in TABLE_1['clutch_b']['H'])
    assert pieces.breakpoints == pytest.approx((math.radians(-11.0), 0.0), rel=1e-14)
    assert pieces.stiffness == pytest.approx((k2, k1, k2), rel=1e-12)
    # the elastic force just below and at/above zero: T_Pr2 = -0.17 and T_Pr1 = +0.78 kgf m
    assert pieces.offset[1:] == pytest.approx((PRELOAD_B[1] * G, PRELOAD_B[0] * G), rel=1e-12)
    assert float(pieces.elastic(-1e-12)) == pytest.approx(-0.17 * G, rel=1e-9)
    assert float(pieces.elastic(0.0)) == pytest.approx(0.78 * G, rel=1e-12)
    assert pieces.friction == pytest.approx((0.5 * h2, 0.5 * h1, 0.5 * h2), rel=1e-12)
    # the step is the static deflection for any load inside it
    assert pieces.deflection(0.3 * G) == 0.0


def test_clutch_c_pieces_skip_its_zero_width_stages() -> None:
    """Stages 3 (+15..+15 deg) and 2 (-5..-5 deg) vanish: four breakpoints, k4 k3 k1 k2 k4."""
    pieces = _law('clutch_c').pieces()
    k = [v * KGFM_PER_DEG for v in TABLE_1['clutch_c']['k']]
    h = [v * G for v in TABLE_1['clutch_c']['H']]
    np.testing.assert_allclose(pieces.breakpoints, np.radians([-15.0, -5.0, 6.0, 15.0]),
                               rtol=1e-14)
    assert pieces.stiffness == pytest.approx((k[3], k[2], k[0], k[1], k[3]), rel=1e-12)
    widths = (h[3], h[2], h[0], h[1], h[3])
    assert pieces.friction == pytest.approx(tuple(0.5 * x for x in widths), rel=1e-12)
    # continuous at every breakpoint (no preload)
    for p, b in enumerate(pieces.breakpoints):
        below = pieces.stiffness[p] * b + pieces.offset[p]
        above = pieces.stiffness[p + 1] * b + pieces.offset[p + 1]
        assert above == pytest.approx(below, rel=1e-12, abs=1e-12)


def test_coast_stopper_pieces_end_clutch_a_at_minus_8_51_deg() -> None:
    """Beyond -8.51 deg the slope is 4 x 3.27 kgf m/deg and the friction stays ½H_4."""
    pieces = _law('clutch_a', 'coast').pieces()
    assert pieces.breakpoints[0] == pytest.approx(math.radians(-8.51), rel=1e-14)
    assert pieces.breakpoints[1] == pytest.approx(math.radians(-5.0), rel=1e-14)
    assert pieces.stiffness[0] == pytest.approx(STOPPER_KGFM_PER_DEG * KGFM_PER_DEG, rel=1e-12)
    assert pieces.stiffness[1] == pytest.approx(3.27 * KGFM_PER_DEG, rel=1e-12)
    assert pieces.friction[0] == pieces.friction[1] == pytest.approx(0.5 * 2.7 * G, rel=1e-12)
    assert len(_law('clutch_a', 'wot').pieces().breakpoints) == 6


def test_mesh_pieces_are_coast_contact_gap_drive_contact_with_gated_damping() -> None:
    """The mesh: k (d + b/2), then 0 in the gap, then k (d - b/2); damped only in contact."""
    k, b = 2.7e8, 1e-4
    pieces = GearMesh(k, b).pieces()
    assert pieces.breakpoints == pytest.approx((-b / 2, b / 2), rel=1e-15)
    assert pieces.gated == (True, False, True)
    assert pieces.friction == (0.0, 0.0, 0.0)
    grid = np.linspace(-3e-4, 3e-4, 601)
    np.testing.assert_allclose(pieces.elastic(grid), _mesh_piecewise(grid, k, b / 2),
                               rtol=1e-12, atol=1e-9)
    assert GearMesh(k, 0.0).pieces().breakpoints == ()
