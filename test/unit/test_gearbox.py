"""A gearbox of any number of loose gear pairs, against independent references.

The references: M and K assembled by hand; the symmetry of two identical loose pairs;
the free flight of a loose gear inside a huge backlash (its absolute acceleration is its
drag over its inertia); the paper's preset written as a gearbox; the exact engine
against DOPRI5 on the five-speed preset.
"""

import math

import numpy as np
import pytest
import scipy.linalg

from rattle_sim.errors import ParameterError
from rattle_sim.model import units
from rattle_sim.model.linear import loose_gears, mobilities, mobility, modes
from rattle_sim.model.presets import load_preset
from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.engines import EngineOptions, make_stepper
from rattle_sim.solve.simulate import simulate

#: The paper's 3rd gear (the engaged pair) and mesh.
THIRD = {'name': 'third', 'driving_radius_mm': 35.5, 'driven_radius_mm': 46.0}
K_G = 2.7e8

#: Sample rate of the short runs [Hz].
RATE_HZ = 2.0e4


def _loose(name: str, driving: float = 45.9, driven: float = 35.6, inertia: float = 5.23e-4,
           drag=(1.38, 2.8), **extra) -> dict:
    return dict({'name': name, 'driving_radius_mm': driving, 'driven_radius_mm': driven,
                 'inertia_kg_m2': inertia, 'drag_nm': {1800: drag[0], 3000: drag[1]}}, **extra)


def _preset(pairs: list, *, base: str = 'clutch_a', gear: str = 'third', **extra):
    return load_preset(base, overrides={'gearbox': dict({'gear': gear, 'pairs': pairs},
                                                        **extra)})


def _run(scenario, engine: str, duration_s: float = 0.1, **options):
    return simulate(scenario, engine=engine, duration_s=duration_s,
                    options=EngineOptions(sample_rate_hz=RATE_HZ, **options))


# The preset's gearbox -------------------------------------------------------------------------

def test_the_paper_preset_written_as_a_gearbox_gives_the_same_run() -> None:
    """``engaged`` and ``unloaded`` pairs in a gearbox are the paper's preset, to the bit."""
    paper = build_scenario('clutch_a', 'wot', 1800.0)
    pairs = [dict(THIRD, name='engaged'), _loose('unloaded', damping_scale=0.2)]
    box = build_scenario(_preset(pairs, gear='engaged'), 'wot', 1800.0)
    assert box.driveline.coupling_names == paper.driveline.coupling_names
    assert box.driveline.inertia_names == paper.driveline.inertia_names
    for engine in ('exact', 'dopri5'):
        a, b = _run(paper, engine), _run(box, engine)
        np.testing.assert_array_equal(a.samples, b.samples)
        assert a.to_dict()['engaged'] == b.to_dict()['engaged']
        assert 'pairs' not in b.to_dict()


@pytest.mark.parametrize('loose', [0, 1, 3, 6])
@pytest.mark.parametrize('base', ['clutch_a', 'dmf'])
def test_any_number_of_loose_pairs_runs_on_both_engines(loose: int, base: str) -> None:
    """0 to 6 loose pairs, SMF and DMF: each pair has its metrics; the engines agree on quiet."""
    pairs = [THIRD] + [_loose(f'l{i}', driving=40.0 + i, driven=41.5 - i) for i in range(loose)]
    scenario = build_scenario(_preset(pairs, base=base), 'wot', 3000.0)
    d = scenario.driveline
    assert len(d.inertias) == (6 if base == 'dmf' else 5) + loose
    assert d.loose_pairs == [f'l{i}' for i in range(loose)]
    assert d.engaged_pair == 'third'
    records = [_run(scenario, e, 0.05).to_dict() for e in ('exact', 'dopri5')]
    for r in records:
        assert r['gear'] == 'third' and r['loose'] == d.loose_pairs
        assert list(r['pairs']) == ['third'] + d.loose_pairs
        assert r['engaged'] == r['pairs']['third']
    exact, dopri = records
    assert exact['impact'] == dopri['impact'] == 'no-impact'
    for label in exact['pairs']:
        pp = [r['pairs'][label]['pp_acceleration_m_s2'] for r in records]
        assert pp[0] == pytest.approx(pp[1], rel=0.01), label


def test_zero_loose_pairs_is_the_driveline_without_the_unloaded_pair() -> None:
    """The engaged pair alone: five inertias, four couplings, a valid model on both engines."""
    scenario = build_scenario(_preset([THIRD]), 'coast', 3000.0)
    assert scenario.driveline.inertia_names == ['flywheel', 'hub', 'input_shaft',
                                                'output_shaft', 'vehicle']
    assert scenario.driveline.coupling_names == ['clutch_damper', 'input_shaft', 'third_mesh',
                                                 'drive_shaft']
    assert 'unloaded_mesh' not in scenario.driveline.roles
    result = _run(scenario, 'exact')
    assert result.metrics.loose == {} and result.metrics.unloaded is None
    assert result.to_dict()['loose'] == []


def test_a_pair_given_by_its_ratio_divides_the_centre_distance() -> None:
    """A ratio of 3 over 80 mm: radii 20 and 60 mm."""
    pairs = [THIRD, {'name': 'first', 'ratio': 3.0, 'inertia_kg_m2': 5e-3}]
    d = _preset(pairs, centre_distance_mm=80.0).driveline('wot')
    assert dict(d.coupling('first_mesh').row) == pytest.approx(
        {'input_shaft': 0.02, 'first_gear': 0.06})


def test_a_loose_pairs_own_backlash_stiffness_and_damping_scale_are_its_own() -> None:
    """Per-pair keys override gear_mesh's and damping.unloaded_mesh_scale."""
    pairs = [THIRD, _loose('fifth', backlash_mm=0.3, stiffness_n_per_m=1e8, damping_scale=0.5),
             _loose('fourth')]
    d = _preset(pairs).driveline('wot')
    fifth, fourth = d.coupling('fifth_mesh'), d.coupling('fourth_mesh')
    assert (fifth.law.backlash, fifth.law.stiffness, fifth.damping_scale) == \
        pytest.approx((3e-4, 1e8, 0.5))
    assert (fourth.law.backlash, fourth.damping_scale) == pytest.approx((1e-4, 0.2))
    assert d.coupling('third_mesh').damping_scale == 1.0


@pytest.mark.parametrize('gearbox, field, reason', [
    ({'gear': 'thrid', 'pairs': [THIRD]}, 'gearbox.gear', "did you mean 'third'?"),
    ({'gear': 'third', 'pairs': [THIRD, THIRD]}, 'gearbox.pairs[1].name', 'given twice'),
    ({'gear': 'third', 'pairs': [{'name': 'third', 'driving_radius_mm': 35.5}]},
     'gearbox.pairs[0].driven_radius_mm', 'is missing'),
    ({'gear': 'third', 'pairs': [{'name': 'third', 'ratio': 1.3}]},
     'gearbox.pairs[0].ratio', 'centre_distance_mm'),
    ({'gear': 'third', 'pairs': [dict(THIRD, ratio=1.3)], 'centre_distance_mm': 81.5},
     'gearbox.pairs[0].ratio', 'not both'),
    ({'gear': 'third', 'pairs': [THIRD, {'name': 'fifth', 'driving_radius_mm': 45.9,
                                         'driven_radius_mm': 35.6}]},
     'gearbox.pairs[1].inertia_kg_m2', 'is missing'),
    ({'gear': 'third', 'pairs': [THIRD, dict(_loose('fifth'), drag_nm={1800: 1.0})]},
     'gearbox.pairs[1].drag_nm', 'engine speeds of drag_torques'),
    ({'gear': 'third', 'pairs': [dict(THIRD, backlash_mm=9.0)]},
     'gearbox.pairs[0].backlash_mm', 'must lie in [0, 5] mm'),
    ({'gear': 'third', 'pairs': [dict(THIRD, name='Third')]}, 'gearbox.pairs[0].name',
     'lower-case identifier'),
    ({'gear': 'third', 'pairs': [dict(THIRD, radius_mm=3.0)]}, 'gearbox.pairs[0].radius_mm',
     'unknown key'),
    ({'gear': 'third', 'pairs': [THIRD] * 17}, 'gearbox.pairs', 'at most 16'),
])
def test_a_bad_gearbox_is_one_line_naming_the_key(gearbox: dict, field: str,
                                                  reason: str) -> None:
    """Each mistake names its key in the file's terms and why, on one line."""
    with pytest.raises(ParameterError) as info:
        load_preset('clutch_a', overrides={'gearbox': gearbox})
    message = str(info.value)
    assert '\n' not in message
    assert info.value.field == field, message
    assert reason in message


def test_coupling_ratios_name_the_gearbox_couplings() -> None:
    """damping.coupling_ratios may name <pair>_mesh; the paper's names are then unknown."""
    pairs = [THIRD, _loose('fifth')]
    box = {'gear': 'third', 'pairs': pairs}
    preset = load_preset('clutch_a', overrides={'gearbox': box, 'damping': {
        'coupling_ratios': {'fifth_mesh': 0.05}}})
    assert preset.driveline('wot').coupling('fifth_mesh').damping_ratio == 0.05
    with pytest.raises(ParameterError, match='unknown coupling; choose from'):
        load_preset('clutch_a', overrides={'gearbox': box, 'damping': {
            'coupling_ratios': {'unloaded_mesh': 0.05}}})


# Independent references -----------------------------------------------------------------------

def test_linear_modes_of_three_loose_pairs_are_those_of_the_hand_assembled_m_and_k() -> None:
    """eigh(K, M) with M and K written out, inertia by inertia, coupling by coupling."""
    loose = [('first', 18.3, 63.2, 5.19e-3), ('second', 27.7, 53.8, 2.72e-3),
             ('fifth', 45.9, 35.6, 5.23e-4)]
    pairs = [THIRD] + [_loose(n, a, b, i) for n, a, b, i in loose]
    scenario = build_scenario(_preset(pairs), 'wot', 1800.0)
    # state: flywheel, hub, input shaft, 1st, 2nd, 5th loose gears, output shaft, vehicle
    m = np.diag([0.138, 5.76e-3, 4.53e-3, 5.19e-3, 2.72e-3, 5.23e-4, 7.80e-3, 3.27])
    k_clutch = scenario.stiffness[0]  # the clutch's static stage (Table 1; a test of its own)
    rows = {
        'clutch': ([1, -1, 0, 0, 0, 0, 0, 0], k_clutch),
        'input shaft': ([0, 1, -1, 0, 0, 0, 0, 0], 1.0e4),
        'third': ([0, 0, 0.0355, 0, 0, 0, 0.046, 0], K_G),
        'first': ([0, 0, 0.0183, 0.0632, 0, 0, 0, 0], K_G),
        'second': ([0, 0, 0.0277, 0, 0.0538, 0, 0, 0], K_G),
        'fifth': ([0, 0, 0.0459, 0, 0, 0.0356, 0, 0], K_G),
        'drive shaft': ([0, 0, 0, 0, 0, 0, 1, -1], 663.0),
    }
    k = sum(stiffness * np.outer(row, row) for row, stiffness in rows.values())
    expected = np.sqrt(np.clip(scipy.linalg.eigh(k, m, eigvals_only=True), 0.0, None)) / (
        2.0 * math.pi)
    assert scenario.stiffness[2:6] == pytest.approx([K_G] * 4)  # every mesh in contact
    got = modes(scenario).frequencies_hz
    np.testing.assert_allclose(np.sort(got)[1:], np.sort(expected)[1:], rtol=1e-9)
    assert np.sort(got)[0] == pytest.approx(0.0, abs=1e-3)  # the rigid-body mode


def test_mobility_is_given_at_each_loose_gear_by_pair_in_the_gearboxs_order() -> None:
    """five_speed: one mobility per loose pair, each the response at its own loose gear.

    The reference: ``j w theta`` of the hand-assembled ``(K + j w C - w^2 M) theta = e_E``,
    solved here, at the pair's loose gear.
    """
    scenario = build_scenario('five_speed', 'wot', 1800.0)
    freqs = np.array([5.0, 60.0, 300.0, 2000.0])
    got = mobilities(scenario, freqs)
    assert list(got) == ['first', 'second', 'fourth', 'fifth']
    assert loose_gears(scenario.driveline) == {p: f'{p}_gear' for p in got}
    p = scenario.driveline.projection()
    k = p.T @ np.diag(scenario.stiffness) @ p
    c = p.T @ np.diag(scenario.damping) @ p
    m = scenario.driveline.mass_matrix()
    names = scenario.driveline.inertia_names
    for i, f in enumerate(freqs):
        w = 2.0 * math.pi * f
        theta = np.linalg.solve(k + 1j * w * c - w * w * m, scenario.driveline.engine_vector())
        for pair, y in got.items():
            assert y[i] == pytest.approx(1j * w * theta[names.index(f'{pair}_gear')], rel=1e-12)
    assert len({tuple(y) for y in got.values()}) == 4  # four different gears, four curves


def test_two_identical_loose_pairs_have_identical_mobility_and_the_paper_one() -> None:
    """Pairs a and b alike in every value respond alike; the paper's preset has one, as ever."""
    scenario = build_scenario(_preset([THIRD, _loose('a'), _loose('b')]), 'wot', 1800.0)
    freqs = np.logspace(0, 4, 50)
    got = mobilities(scenario, freqs)
    assert list(got) == ['a', 'b']
    np.testing.assert_allclose(got['a'], got['b'], rtol=1e-9, atol=0.0)
    paper = build_scenario('clutch_a', 'wot', 1800.0)
    (label, y), = mobilities(paper, freqs).items()
    assert label == 'unloaded'
    np.testing.assert_array_equal(y, mobility(paper, freqs))
    np.testing.assert_array_equal(y, mobility(paper, freqs, 'unloaded_gear'))
    bare = build_scenario(_preset([THIRD]), 'wot', 1800.0)
    assert mobilities(bare, freqs) == {} and loose_gears(bare.driveline) == {}


@pytest.mark.parametrize('engine', ['exact', 'dopri5'])
@pytest.mark.parametrize('condition, rpm, agree_s', [('wot', 3000.0, 0.1),
                                                     ('wot', 1800.0, 0.02)])
def test_two_identical_loose_pairs_on_one_driving_gear_move_identically(
        engine: str, condition: str, rpm: float, agree_s: float) -> None:
    """Symmetry: pairs a and b, alike in every value, have the same trace and impact type.

    A rattling trace is chaotic: the two pairs' equations sum the same terms in another
    order, and the last bits grow from impact to impact; they agree for the first
    ``agree_s`` and in their impact type.
    """
    scenario = build_scenario(_preset([THIRD, _loose('a'), _loose('b')]), condition, rpm)
    result = _run(scenario, engine)
    layout = result.layout
    early = result.samples[:, 0] <= agree_s
    for quantity in ('delta', 'rate', 'accel', 'force'):
        a = result.samples[early, layout.column('a_mesh', quantity)]
        b = result.samples[early, layout.column('b_mesh', quantity)]
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9 * np.max(np.abs(a)))
    metrics = result.to_dict()['pairs']
    assert metrics['a']['impact'] == metrics['b']['impact']


def test_a_loose_gear_in_a_huge_backlash_flies_free_with_its_drag() -> None:
    """Inside 5 mm of backlash, started mid-gap, the loose gear never touches a flank.

    Its mesh carries no force; its absolute acceleration is its drag over its inertia,
    so its relative acceleration is, in closed form,
    ``R_d theta_i'' + R_l T_d / I_l`` with ``I_i theta_i'' = f_is - R_ie f_e - R_u f_u + T_Di``
    (the input shaft's own equation, from the recorded forces).
    """
    free = _loose('free', backlash_mm=5.0, drag=(0.5, 0.5))
    pairs = [THIRD, _loose('fifth'), free]
    scenario = build_scenario(_preset(pairs), 'wot', 1800.0)
    stepper = make_stepper('exact', scenario, EngineOptions(sample_rate_hz=RATE_HZ))
    layout = stepper.layout
    j = layout.names.index('free_mesh')
    y = stepper.y
    y[j], y[layout.n + j] = 0.0, 0.0  # mid-gap, at the input shaft's speed
    stepper.set_state(y)
    rows = stepper.advance(0.008)  # drag alone: 34 m/s^2, 1.1 mm in 8 ms; b/2 = 2.5 mm
    col = {(name, q): layout.column(name, q) for name in layout.names
           for q in ('delta', 'accel', 'force')}
    assert np.all(np.abs(rows[:, col['free_mesh', 'delta']]) < 2.5e-3)
    assert np.all(rows[:, col['free_mesh', 'force']] == 0.0)
    i_input, i_free = 4.53e-3, 5.23e-4
    r = {name: dict(scenario.driveline.coupling(name).row)['input_shaft']
         for name in ('third_mesh', 'fifth_mesh', 'free_mesh')}
    meshes = sum(r[name] * rows[:, col[name, 'force']] for name in ('third_mesh', 'fifth_mesh'))
    theta_i = (rows[:, col['input_shaft', 'force']] - 13.3 - meshes) / i_input
    drag = 0.5 * units.mm_to_m(35.6) / i_free  # +T_d: the loose gear turns against the input
    expected = r['free_mesh'] * theta_i + drag
    np.testing.assert_allclose(rows[:, col['free_mesh', 'accel']], expected, rtol=1e-9,
                               atol=1e-9 * np.max(np.abs(expected)))


@pytest.mark.parametrize('condition, rpm, sigma_c', [
    ('wot', 3000.0, 1.0e3), ('wot', 1800.0, 1.0e4), ('coast', 3000.0, 1.0e4)])
def test_five_speed_exact_agrees_with_dopri5(condition: str, rpm: float,
                                             sigma_c: float) -> None:
    """DOPRI5 at rtol 1e-9: the same impact type per pair; P-P within 1 % where quiet.

    Rattling cells use sigma_c = 1e4, as docs/design/model.md asks of them.
    """
    preset = load_preset('five_speed', overrides={'clutch_smoothing': sigma_c})
    scenario = build_scenario(preset, condition, rpm)
    exact = _run(scenario, 'exact', 0.3).to_dict()['pairs']
    dopri = _run(scenario, 'dopri5', 0.3, rtol=1e-9).to_dict()['pairs']
    assert list(exact) == ['first', 'second', 'third', 'fourth', 'fifth']
    for label in exact:
        assert exact[label]['impact'] == dopri[label]['impact'], label
        if exact[label]['impact'] == 'no-impact' and condition == 'wot' and rpm == 3000.0:
            assert exact[label]['pp_acceleration_m_s2'] == pytest.approx(
                dopri[label]['pp_acceleration_m_s2'], rel=0.01), label
    if rpm == 3000.0 and condition == 'wot':
        assert all(p['impact'] == 'no-impact' for p in exact.values())
    else:
        assert any(p['impact'] != 'no-impact' for p in exact.values())


# Studies --------------------------------------------------------------------------------------

def test_a_study_path_may_give_a_pair_a_key_it_lacks_and_engage_another_gear() -> None:
    """``gearbox.pairs[1].backlash_mm`` creates the key; ``gearbox.gear`` engages another."""
    from rattle_sim.model.paths import parse_path, set_path
    from rattle_sim.model.presets import preset_from_data

    base = load_preset('five_speed').data
    data = set_path(base, parse_path('gearbox.pairs[1].backlash_mm'), 0.3)
    data = set_path(data, parse_path('gearbox.gear'), 'fifth')
    d = preset_from_data('five_speed', data, 'corrected').driveline('wot')
    assert d.coupling('second_mesh').law.backlash == pytest.approx(3e-4)
    assert d.engaged_pair == 'fifth'
    assert d.loose_pairs == ['first', 'second', 'third', 'fourth']
    assert dict(d.coupling('fifth_mesh').row) == pytest.approx(
        {'input_shaft': 0.0459, 'output_shaft': 0.0356})


def test_a_continuation_over_a_key_a_pair_lacks_starts_from_its_default() -> None:
    """``gearbox.pairs[4].backlash_mm``: created along the family; its default is gear_mesh's."""
    from rattle_sim.model.paths import effective_value, parse_path
    from rattle_sim.orbits.bifurcation import family

    preset = load_preset('five_speed')
    parts = parse_path('gearbox.pairs[4].backlash_mm')
    assert 'backlash_mm' not in preset.data['gearbox']['pairs'][4]
    assert effective_value(preset.data, parts) == preset.data['gear_mesh']['backlash_mm']
    own = load_preset('clutch_a', overrides={'gearbox': {'gear': 'third', 'pairs': [
        THIRD, _loose('fifth', backlash_mm=0.3)]}})
    assert effective_value(own.data, parse_path('gearbox.pairs[1].backlash_mm')) == 0.3
    assert effective_value(own.data, parse_path('gearbox.pairs[1].damping_scale')) == \
        own.data['damping']['unloaded_mesh_scale']
    assert effective_value(own.data, parse_path('gearbox.pairs[1].inertia_kg_m2')) == 5.23e-4
    assert effective_value(own.data, parse_path('gearbox.pairs[0].inertia_kg_m2')) is None
    scenarios = family(preset, 'wot', 'gearbox.pairs[4].backlash_mm', start=0.1, stop=0.3)
    law = scenarios(0.3).driveline.coupling('fifth_mesh').law
    assert law.backlash == pytest.approx(3e-4)
    assert scenarios(0.3).driveline.coupling('fourth_mesh').law.backlash == pytest.approx(
        units.mm_to_m(preset.data['gear_mesh']['backlash_mm']))


def test_a_scale_axis_and_a_calibration_over_a_key_a_pair_lacks_use_its_default() -> None:
    """``{scale: [...]}`` on ``gearbox.pairs[4].backlash_mm``: factors of gear_mesh's value."""
    from rattle_sim.calibration.evaluator import initial_point
    from rattle_sim.calibration.targets import parse_targets
    from rattle_sim.studies.expand import expand
    from rattle_sim.studies.spec import parse_study

    default = load_preset('five_speed').data['gear_mesh']['backlash_mm']
    spec = parse_study({'name': 'fifth_backlash', 'base': 'five_speed', 'conditions': ['wot'],
                        'rpm': [1800], 'axes': {'gearbox.pairs[4].backlash_mm':
                                                {'scale': [0.5, 2.0]}}}, source='test')
    cells = expand(spec)
    assert [c.inputs['gearbox.pairs[4].backlash_mm'] for c in cells] == pytest.approx(
        [0.5 * default, 2.0 * default])
    targets = parse_targets({'name': 'fifth', 'parameters': {
        'gearbox.pairs[4].backlash_mm': {'bounds': [0.5, 2.0], 'scale': True}},
        'cells': [{'preset': 'five_speed', 'condition': 'wot', 'rpm': 1800,
                   'pp_m_s2': {'fifth_mesh': 100.0}}]}, source='test')
    assert initial_point(targets) == pytest.approx([1.0])


def test_the_five_speed_study_engages_each_gear_at_each_speed_and_condition() -> None:
    """The built-in study: 5 gears x 5 speeds x 2 conditions."""
    from rattle_sim.studies.expand import expand
    from rattle_sim.studies.spec import load_study

    cells = expand(load_study('five_speed_gears'))
    assert len(cells) == 50
    assert {c.inputs['gearbox.gear'] for c in cells} == {'first', 'second', 'third', 'fourth',
                                                         'fifth'}


def test_a_gearbox_study_draws_a_rattle_map_per_pair(tmp_path) -> None:
    """Records with pairs: one rattle map per pair, named after it."""
    from rattle_sim.plots.study import plot_study

    def record(condition, rpm, gear, impact):
        pairs = {label: {'pp_acceleration_m_s2': 10.0 + rpm / 100.0,
                         'impact': impact if label != gear else 'no-impact'}
                 for label in ('third', 'fifth')}
        return {'inputs': {'condition': condition, 'rpm': rpm, 'gearbox.gear': gear},
                'pairs': pairs, 'gear': gear, 'impact': impact, 'error': None}
    records = [record(c, rpm, g, 'double-sided' if rpm < 2500 else 'no-impact')
               for c in ('wot', 'coast') for rpm in (1800.0, 3000.0) for g in ('third', 'fifth')]
    paths = plot_study(records, tmp_path, name='box')
    assert [p.name for p in paths] == ['rattle_map_third.png', 'rattle_map_fifth.png']
    assert all(p.stat().st_size > 0 for p in paths)


def test_the_design_check_of_a_gearbox_names_every_loose_pair_that_rattles() -> None:
    """Rattle-free only if every loose pair is quiet; the rattling pairs are named."""
    from rattle_sim.studies.design_check import assess, design_check_spec, format_check
    from rattle_sim.studies.expand import expand

    def make(cell, loud):
        impacts = {'first': 'no-impact', 'third': 'no-impact', 'fifth': 'no-impact'}
        if cell.condition == 'coast' and cell.rpm == 3000.0:
            impacts.update(loud)
        pairs = {label: {'pp_acceleration_m_s2': 500.0 if i != 'no-impact' else 5.0,
                         'impact': i} for label, i in impacts.items()}
        worst = 'double-sided' if 'double-sided' in impacts.values() else (
            'single-sided' if 'single-sided' in impacts.values() else 'no-impact')
        return {'inputs': {'condition': cell.condition, 'rpm': cell.rpm}, 'impact': worst,
                'engaged': pairs['third'], 'gear': 'third', 'loose': ['first', 'fifth'],
                'pairs': pairs, 'clutch': {}, 'error': None}
    cells = expand(design_check_spec('five_speed'))
    quiet = assess([(c, make(c, {})) for c in cells], preset='five_speed')
    assert quiet.rattle_free
    loud = assess([(c, make(c, {'fifth': 'double-sided', 'first': 'single-sided'}))
                   for c in cells], preset='five_speed')
    assert not loud.rattle_free
    assert loud.where() == ['coast 3000 rpm (first single-sided, fifth double-sided)']
    assert 'P-P first 500, third 5, fifth 500 m/s^2' in format_check(loud)


def test_calibration_reads_a_gearbox_records_pp_and_margins_by_pair_name() -> None:
    """pp_m_s2 by pair name; impact margins over every pair of the record."""
    from rattle_sim.calibration.objective import _simulated_pp, impact_margins
    from rattle_sim.calibration.targets import parse_targets

    targets = parse_targets({'cells': [{'preset': 'five_speed', 'condition': 'wot',
                                        'rpm': 1800, 'pp_m_s2': {'fifth': 7000.0}}],
                             'parameters': {'damping.ratio': {'bounds': [0.05, 0.2]}}},
                            source='t.yaml')
    assert targets.cells[0].pp_m_s2 == {'fifth': 7000.0}
    metrics = {'pp_acceleration_m_s2': 6000.0, 'displacement_min_m': -1e-4,
               'displacement_max_m': 1e-4}
    record = {'engaged': dict(metrics), 'pairs': {'third': dict(metrics),
                                                  'fifth': dict(metrics)}}
    assert _simulated_pp(record, 'fifth', None) == 6000.0
    margins = impact_margins(record, {'third': 0.5e-4, 'fifth': 0.5e-4})
    assert list(margins) == ['third', 'fifth']
    assert margins['fifth']['drive'] == pytest.approx(0.5)
    with pytest.raises(ParameterError, match='no such gear pair'):
        _simulated_pp(record, 'sixth', None)


@pytest.mark.parametrize('name, loose', [('gearbox_1', 1), ('gearbox_2', 2), ('gearbox_4', 4)])
def test_the_bench_gearbox_cells_have_their_loose_pairs(name: str, loose: int) -> None:
    """The bench's gearbox cells: five_speed in 3rd with 1, 2 or 4 loose pairs."""
    from rattle_sim.bench.engines import gearbox_scenario

    d = gearbox_scenario(name, 'wot', 1800.0).driveline
    assert d.engaged_pair == 'third' and len(d.loose_pairs) == loose
