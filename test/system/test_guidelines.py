"""The guideline judges and the design check, on hand-made records of real cells."""

import math
from typing import Callable, List, Tuple

from rattle_sim.model.paths import parse_path, set_path
from rattle_sim.model.presets import load_preset
from rattle_sim.studies.cells import Cell
from rattle_sim.studies.clutch import clutch_facts
from rattle_sim.studies.design_check import assess, design_check_spec, format_check
from rattle_sim.studies.expand import expand
from rattle_sim.studies.guidelines import evaluate, format_report
from rattle_sim.studies.spec import load_study


def _record(cell: Cell, pp: float, impact: str, *, twist_deg=(10.0, 12.0),
            stopper: float = 0.0) -> dict:
    return {'study': cell.study, 'index': cell.index, 'inputs': dict(cell.inputs),
            'scales': dict(cell.scales), 'error': None, 'impact': impact,
            'unloaded': {'pp_acceleration_m_s2': pp, 'impact': impact},
            'engaged': {'pp_acceleration_m_s2': pp / 5.0, 'impact': 'no-impact'},
            'clutch': {'deflection_min_rad': math.radians(twist_deg[0]),
                       'deflection_max_rad': math.radians(twist_deg[1]),
                       'stopper_contact_fraction': stopper}}


def _pairs(study: str, make: Callable[[Cell], dict]) -> List[Tuple[Cell, dict]]:
    return [(cell, make(cell)) for cell in expand(load_study(study))]


def _finding(results: dict, number: int):
    return next(f for f in evaluate(results) if f.number == number)


def test_high_hysteresis_is_confirmed_when_it_lowers_pp_and_mixed_when_it_raises_it() -> None:
    """Guideline 4 compares the highest H with the lowest, per operating point."""
    def quieter_wot(cell: Cell) -> dict:
        h = cell.inputs['clutch.hysteresis_kgfm[3]']
        if cell.condition == 'wot':
            return _record(cell, 1000.0 / h, 'double-sided' if h < 5 else 'no-impact')
        return _record(cell, 500.0, 'double-sided')
    finding = _finding({'fig18d_hysteresis': _pairs('fig18d_hysteresis', quieter_wot)}, 4)
    assert finding.verdict == 'confirmed'
    wot, coast = sorted(finding.comparisons, key=lambda c: c.point, reverse=True)
    assert wot.point == 'wot 1800 rpm' and wot.outcome == 'better'
    assert (wot.pp_recommended, wot.pp_other) == (1000.0 / 6.0, 1000.0 / 0.5)
    assert (wot.impact_recommended, wot.impact_other) == ('no-impact', 'double-sided')
    assert coast.outcome == 'no effect'

    def louder_coast(cell: Cell) -> dict:
        record = quieter_wot(cell)
        if cell.condition == 'coast':
            record['unloaded']['pp_acceleration_m_s2'] = 100.0 * cell.inputs[
                'clutch.hysteresis_kgfm[3]']
        return record
    assert _finding({'fig18d_hysteresis': _pairs('fig18d_hysteresis', louder_coast)},
                    4).verdict == 'mixed'


def test_the_stopper_guideline_compares_medians_of_cells_that_touch_it_or_not() -> None:
    """Guideline 3: coast cells touching the stopper against the others; WOT is skipped."""
    def make(cell: Cell) -> dict:
        angle = cell.inputs['coast_stopper.negative_angle_deg']
        touched = cell.condition == 'coast' and angle is not None and angle > -9.6
        return _record(cell, 9000.0 + (angle or 0.0) if touched else 3.0 + cell.index,
                       'double-sided' if touched else 'no-impact',
                       stopper=0.4 if touched else 0.0)
    pairs = _pairs('fig18c_stopper', make)
    finding = _finding({'fig18c_stopper': pairs}, 3)
    assert finding.verdict == 'confirmed'
    comparison, = finding.comparisons
    assert comparison.point == 'coast 3000 rpm'
    free = sorted(r['unloaded']['pp_acceleration_m_s2'] for c, r in pairs
                  if c.condition == 'coast' and r['clutch']['stopper_contact_fraction'] == 0.0)
    touched = sorted(r['unloaded']['pp_acceleration_m_s2'] for c, r in pairs
                     if r['clutch']['stopper_contact_fraction'] > 0.0)
    assert len(free) == 4 and len(touched) == 3  # -10..-14 deg free, -8.51..-9.5 touched
    assert comparison.pp_recommended == (free[1] + free[2]) / 2.0
    assert comparison.pp_other == touched[1]


def test_a_transition_inside_the_twist_range_is_found_in_degrees() -> None:
    """Guideline 2 splits cells by whether a transition lies inside their twist range."""
    def make(cell: Cell) -> dict:
        if cell.condition == 'wot':  # the twist range sits on 17-19 deg for every cell
            return _record(cell, 50.0, 'single-sided', twist_deg=(17.5, 19.5))
        return _record(cell, 50.0, 'single-sided', twist_deg=(-9.4, -7.1))
    finding = _finding({'fig18b_transition': _pairs('fig18b_transition', make)}, 2)
    comparison, = finding.comparisons  # coast cells all lie inside one stage: no comparison
    assert comparison.point == 'wot 1800 rpm'
    # Of the stage 3/4 angles 11..21 deg only 19 lies in 17.5-19.5 deg.
    assert comparison.recommended == 'no transition in range (5 cells, 5 rattle, median)'
    assert comparison.other == 'a transition in range (1 cell, 1 rattles)'
    assert finding.verdict == 'not confirmed' and comparison.outcome == 'no effect'


def test_a_guideline_whose_studies_did_not_run_is_reported_as_not_run() -> None:
    """Without results every guideline is 'not run', and the report says which to run."""
    findings = evaluate({})
    assert [f.verdict for f in findings] == ['not run'] * 5
    assert 'rattle-sim study fig18a_stiffness --guidelines' in format_report(findings)


def test_clutch_facts_read_the_preset_in_degrees_shifted_by_the_preload_angle() -> None:
    """Transitions are the stage ends but the last, in physical twist (Eq. 21 shift)."""
    a = clutch_facts(load_preset('clutch_a').data)
    assert [t for t, _ in a.transitions()] == [-5.0, -3.0, -2.0, 3.0, 9.0, 17.0]
    assert 'drive-side stages end at [3, 9, 17, 22.5] deg' in a.asymmetry()
    assert clutch_facts(load_preset('clutch_modified').data).asymmetry() is None
    shifted = set_path(load_preset('clutch_b').data, parse_path('clutch.preload.angle_deg'),
                       2.0)
    b = clutch_facts(shifted)
    # -11 + 2 on the coast side; B's drive side starts in stage 2 (phi_p1 = 0) at 0 + 2,
    # where the preload's transition lies too.
    assert [t for t, _ in b.transitions()] == [-9.0, 2.0, 2.0]
    assert b.stage_at(-10.0) == 1 and b.stage_at(1.0) == 0


def _check_pairs(preset: str, make: Callable[[Cell], dict]):
    return [(cell, make(cell)) for cell in expand(design_check_spec(preset))]


def test_a_quiet_symmetric_clutch_passes_the_design_check() -> None:
    """The modified clutch with quiet cells inside its wide stage: rattle-free, no violation."""
    pairs = _check_pairs('clutch_modified', lambda c: _record(
        c, 2.0, 'no-impact', twist_deg=(15.0, 20.0) if c.condition == 'wot' else (-20.0, -15.0)))
    check = assess(pairs, preset='clutch_modified')
    assert check.rattle_free and check.cells == 26 and not check.violations
    assert {(r['inputs']['condition'], r['inputs']['rpm']) for r in check.standard} == \
        {('wot', 1800.0), ('coast', 3000.0)}
    assert 'rattle-free' in format_check(check)


def test_the_design_check_says_where_a_clutch_rattles_and_what_it_violates() -> None:
    """Clutch A: rattle ranges by condition, and guidelines 2, 3, 4 and 5 from its cells."""
    def make(cell: Cell) -> dict:
        if cell.condition == 'wot' and cell.rpm == 1800.0:
            return _record(cell, 9000.0, 'double-sided', twist_deg=(16.0, 22.0))
        if cell.condition == 'wot' and cell.rpm == 2500.0:
            return _record(cell, 5.0, 'no-impact', twist_deg=(5.0, 7.0))  # stage 2, H 0.2
        if cell.condition == 'coast' and 2000.0 <= cell.rpm <= 2200.0:
            return _record(cell, 800.0, 'single-sided', twist_deg=(-9.0, -7.5), stopper=0.2)
        return _record(cell, 4.0, 'no-impact', twist_deg=(18.0, 21.0) if cell.condition == 'wot'
                       else (-8.4, -7.5))
    check = assess(_check_pairs('clutch_a', make), preset='clutch_a')
    assert not check.rattle_free
    assert check.where() == ['wot 1800 rpm (double-sided)', 'coast 2000-2200 rpm (single-sided)']
    texts = {v.guideline: v.text for v in check.violations}
    assert sorted(texts) == [2, 3, 4, 5]
    assert 'drive-side stage 3/4 transition at 17 deg' in texts[2] and 'wot 1800 rpm' in texts[2]
    assert 'coast 2000-2200 rpm' in texts[3] and '20 %' in texts[3]
    assert 'stage 2 has 0.2 kgf m' in texts[4] and 'wot 2500 rpm' in texts[4]
    assert 'asymmetric' in texts[5]
