"""Driveline assembly: the SMF and DMF structures, and relative vs absolute equations of motion.

The absolute model is built here by hand from the paper (Eqs. 25-26 for P, §2 for the
inertias, Table 3 and MODEL_NOTES §5 for the drags) and the coupling laws' public force
functions; the relative model (Eq. 28) must equal it projected by P.
"""

import math

import numpy as np
import pytest

from rattle_sim.model.laws import ClutchDamper, GearMesh, LinearShaft
from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.rhs import evaluate, pack_model

I_F, I_H, I_IE, I_OU, I_OG, I_VE2 = 0.138, 5.76e-3, 4.53e-3, 5.23e-4, 7.80e-3, 3.27
R_IE, R_OE, R_IU, R_OU = 35.5e-3, 46.0e-3, 45.9e-3, 35.6e-3
TABLE_3 = {1800.0: (13.3, 10.3, 1.38, 189.0), 3000.0: (26.9, 20.7, 2.8, 189.0)}


def smf_projection() -> np.ndarray:
    """Return P of Eq. 26d, columns [f, h, ie, ou, OG, VE2]."""
    return np.array([
        [1.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, -1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, R_IE, 0.0, R_OE, 0.0],
        [0.0, 0.0, R_IU, R_OU, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0, -1.0],
    ])


def dmf_projection() -> np.ndarray:
    """Return P of the 7-DOF DMF model, columns [fa, fb, h, ie, ou, OG, VE2]."""
    p = np.zeros((6, 7))
    p[0, 0], p[0, 1] = 1.0, -1.0          # DMF spring: theta_fa - theta_fb
    p[1, 1], p[1, 2] = 1.0, -1.0          # clutch k_fc: theta_fb - theta_h
    p[2:, 1:] = smf_projection()[1:]      # the rest as in the SMF model
    return p


def _masses(dual: bool) -> np.ndarray:
    rest = [I_H, I_IE, I_OU, I_OG, I_VE2]
    return np.array(([0.7 * I_F, 0.3 * I_F] if dual else [I_F]) + rest)


def _drags(dual: bool, rpm: float) -> np.ndarray:
    t_di, t_do, t_du, t_dve2 = TABLE_3[rpm]
    tail = [0.0, -t_di, t_du, t_do, t_dve2]   # hub, ie (-), ou (+), OG (+), VE2 (+)
    return np.array(([0.0, 0.0] if dual else [0.0]) + tail)


def _force(law, delta: float, rate: float, damping: float) -> float:
    if isinstance(law, ClutchDamper):
        return float(law.torque(delta, rate)) + damping * rate
    if isinstance(law, GearMesh):
        return float(law.force(delta, rate, damping))
    assert isinstance(law, LinearShaft)
    return law.stiffness * delta + damping * rate


def _engine_torque(scenario, t: float) -> float:
    p = scenario.profile
    return p.mean + sum(a * math.cos(i * scenario.omega * t + ph)
                        for i, (a, ph) in enumerate(zip(p.amplitudes, p.phases), start=1))


def _random_relative_state(rng: np.random.Generator, names: list) -> tuple:
    scale = {'dmf_spring': (0.6, 3.0), 'clutch_damper': (0.45, 3.0), 'input_shaft': (0.03, 2.0),
             'engaged_mesh': (1.5e-4, 0.05), 'unloaded_mesh': (1.5e-4, 0.05),
             'drive_shaft': (0.5, 1.0)}
    delta = np.array([rng.uniform(-scale[n][0], scale[n][0]) for n in names])
    # Rates span the hysteresis smoothing (|rate| ~ 1/sigma_c) and beyond.
    rate = np.array([scale[n][1] * rng.standard_normal() * 10.0 ** rng.uniform(-4, 0)
                     for n in names])
    return delta, rate


def test_smf_projection_is_eq_26d() -> None:
    """The SMF driveline's P is Eq. 26d with the paper's radii."""
    driveline = build_scenario('clutch_a', 'wot', 1800.0).driveline
    assert driveline.inertia_names == ['flywheel', 'hub', 'input_shaft', 'unloaded_gear',
                                       'output_shaft', 'vehicle']
    np.testing.assert_allclose(driveline.projection(), smf_projection(), rtol=1e-14)
    np.testing.assert_allclose(np.diag(driveline.mass_matrix()), _masses(False), rtol=1e-15)


def test_dmf_preset_assembles_to_seven_dof() -> None:
    """DMF: 7 inertias, I_fa = 0.7 I_f, I_fb = 0.3 I_f, the engine on the primary mass."""
    driveline = build_scenario('dmf', 'coast', 3000.0).driveline
    assert driveline.n_dof == 7
    assert driveline.coupling_names == ['dmf_spring', 'clutch_damper', 'input_shaft',
                                        'engaged_mesh', 'unloaded_mesh', 'drive_shaft']
    inertias = {i.name: i.value for i in driveline.inertias}
    assert inertias['flywheel_primary'] == pytest.approx(0.7 * I_F, rel=1e-15)
    assert inertias['flywheel_secondary'] == pytest.approx(0.3 * I_F, rel=1e-15)
    assert driveline.engine_inertia == 'flywheel_primary'
    e = driveline.engine_vector()
    assert e[driveline.inertia_names.index('flywheel_primary')] == 1.0 and e.sum() == 1.0
    np.testing.assert_allclose(driveline.projection(), dmf_projection(), rtol=1e-14)
    spring = driveline.coupling('dmf_spring').law
    assert isinstance(spring, ClutchDamper)
    assert spring.stiffness == pytest.approx((1.0 * 9.80665 * 180.0 / math.pi,), rel=1e-12)
    assert spring.hysteresis == pytest.approx((2.0 * 9.80665,), rel=1e-12)
    clutch = driveline.coupling('clutch_damper').law
    assert isinstance(clutch, LinearShaft) and clutch.stiffness == 1.0e4


@pytest.mark.parametrize('preset,condition,rpm', [
    ('clutch_a', 'wot', 1800.0), ('clutch_a', 'coast', 3000.0), ('clutch_b', 'wot', 3000.0),
    ('clutch_b', 'coast', 3000.0), ('dmf', 'wot', 1800.0), ('dmf', 'coast', 3000.0)])
def test_relative_equations_equal_the_absolute_equations_projected_by_p(
        preset: str, condition: str, rpm: float) -> None:
    """P theta'' (absolute, by hand) equals the one RHS at (P theta, P theta') (Eqs. 25-28)."""
    scenario = build_scenario(preset, condition, rpm)
    driveline = scenario.driveline
    dual = driveline.n_dof == 7
    p = dmf_projection() if dual else smf_projection()
    m_inv = 1.0 / _masses(dual)
    e_engine = np.zeros(driveline.n_dof)
    e_engine[0] = 1.0
    drags = _drags(dual, rpm)
    laws = [c.law for c in driveline.couplings]
    model = pack_model(scenario.model, scenario.excitation, scenario.drag_accel)
    rigid = np.linalg.svd(p)[2][-1]           # the null vector of P
    p_plus = np.linalg.pinv(p)
    rng = np.random.default_rng(20150101 + len(preset) + int(rpm))
    for _ in range(25):
        delta, rate = _random_relative_state(rng, driveline.coupling_names)
        theta = p_plus @ delta + rng.uniform(-50.0, 50.0) * rigid
        theta_dot = p_plus @ rate + rng.uniform(-300.0, 300.0) * rigid
        t = rng.uniform(0.0, 1.0)
        d_abs, r_abs = p @ theta, p @ theta_dot
        forces = np.array([_force(law, d, r, c) for law, d, r, c in
                           zip(laws, d_abs, r_abs, scenario.damping)])
        theta_ddot = m_inv * (-p.T @ forces + e_engine * _engine_torque(scenario, t) + drags)
        expected = p @ theta_ddot
        y = np.concatenate((d_abs, r_abs))
        got, _ = evaluate(model, t, y)
        np.testing.assert_allclose(got[:driveline.n_couplings], r_abs, rtol=1e-15)
        scale = np.abs(p) @ (m_inv * (np.abs(p.T) @ np.abs(forces) + np.abs(drags)
                                      + np.abs(e_engine) * 1e3))
        np.testing.assert_allclose(got[driveline.n_couplings:], expected, rtol=0.0,
                                   atol=1e-11 * np.max(scale))
