"""``rattle-sim calibrate``: parameters recovered from targets the model made, bad files.

The recovery tests generate their targets with the model at known damping (a common
ratio, and a pair of per-coupling ratios given as explicit coefficients
c = 2 zeta sqrt(k m), written out here), then fit from elsewhere through the installed
``rattle-sim calibrate`` on a 1-worker Dask cluster (its scheduler, batches and stores
are those of any cluster; each more worker costs seconds of start-up).  The cells are
quiet ones, run for a fixed 0.5 s (windows of 5 firing cycles) in generation and fit
alike, so that each is a smooth function of the damping and a fit costs seconds (the
per-coupling one, at a tighter integrator tolerance, half a minute).
"""

import json
import math
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from rattle_sim.calibration.objective import impact_margins, impact_violation
from rattle_sim.cli import main
from rattle_sim.errors import EXIT_USAGE
from rattle_sim.model.operating_point import effective_masses
from rattle_sim.model.presets import load_preset
from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.simulate import simulate, SteadyState

RATTLE_SIM = Path(sys.executable).with_name('rattle-sim')

DURATION_S = 0.5
CYCLES = 5

#: Quiet cells whose P-P of both pairs depend smoothly on the damping at 0.5 s.
CELLS = (('clutch_b', 'wot', 3000.0), ('clutch_c', 'coast', 3000.0))

#: Cells for the per-coupling pair: a 10 % change of the clutch damper's ratio moves their
#: P-P by 0.1-1 % (engaged: 1800 rpm; the unloaded mesh's ratio: 3000 rpm), so they run at
#: rtol 1e-8, where the integrator's P-P scatter between neighbouring points is far below.
PAIR_CELLS = (('clutch_b', 'wot', 1800.0), ('clutch_b', 'wot', 3000.0))
PAIR_RTOL = 1e-8


def _generate(damping_ratio: float = None, own: dict = None, cells=CELLS,
              rtol: float = None) -> list:
    """Return the P-P of both pairs of ``cells`` at the given damping, simulated here.

    :param damping_ratio: common damping ratio (None: the preset's)
    :param own: ``{coupling: zeta_j}``, given to the model as explicit coefficients
        c_j = 2 zeta_j sqrt(k_j m_j) at the static point
    :param cells: the operating points
    :param rtol: integrator tolerance (None: the default)
    """
    options = EngineOptions(rtol=rtol) if rtol else EngineOptions()
    targets = []
    for preset, condition, rpm in cells:
        scenario = build_scenario(preset, condition, rpm, damping_ratio=damping_ratio)
        if own:
            names = scenario.driveline.coupling_names
            masses = effective_masses(scenario.model)
            explicit = {name: 2.0 * zeta * math.sqrt(scenario.stiffness[names.index(name)] *
                                                     masses[names.index(name)])
                        for name, zeta in own.items()}
            scenario = build_scenario(preset, condition, rpm, damping_ratio=damping_ratio,
                                      damping=explicit)
        result = simulate(scenario, duration_s=DURATION_S, steady=SteadyState(cycles=CYCLES),
                          options=options)
        targets.append({'preset': preset, 'condition': condition, 'rpm': rpm,
                        'pp_m_s2': {'engaged': result.engaged.pp_acceleration_m_s2,
                                    'unloaded': result.unloaded.pp_acceleration_m_s2},
                        'impact': result.metrics.impact.value})
    return targets


def _run(tmp_path: Path, targets: dict, *extra: str) -> subprocess.CompletedProcess:
    path = tmp_path / 'targets.yaml'
    path.write_text(yaml.safe_dump(targets, sort_keys=False), encoding='utf-8')
    return subprocess.run([str(RATTLE_SIM), 'calibrate', str(path), '--json', '--workers', '1',
                           '--out', str(tmp_path / 'out'), *extra], capture_output=True,
                          text=True, timeout=600)


def _calibrate(tmp_path: Path, targets: dict, *extra: str) -> dict:
    proc = _run(tmp_path, targets, *extra)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def _options() -> dict:
    return {'duration_s': DURATION_S, 'steady': {'cycles': CYCLES}}


@pytest.mark.slow
def test_a_common_damping_ratio_the_model_made_is_recovered_within_2_percent(
        tmp_path: Path) -> None:
    """Targets simulated at zeta = 0.08; the fit from 0.05 finds 0.08 within 2 %.

    Run again into the same folder it is refused without --resume, and with it every
    cell comes from the first run's stores, to the same result.
    """
    targets = {'name': 'recover_zeta', 'cells': _generate(damping_ratio=0.08),
               'parameters': {'damping.ratio': {'initial': 0.05, 'bounds': [0.03, 0.2]}},
               'options': _options(), 'fit': {'start_samples': 0}}
    report = _calibrate(tmp_path, targets)
    (zeta,) = report['parameters']
    assert zeta['fitted'] == pytest.approx(0.08, rel=0.02)
    assert report['impact_types'] == {'matched': 2, 'measured': 2, 'all_match': True}
    assert report['pp']['rms_log_ratio'] < 0.01
    assert report['cells_computed'] >= 3  # the initial point, a Jacobian, a step at least
    # the calibrated preset carries the fitted ratio and loads as any preset file
    preset = Path(report['out']) / 'presets' / 'clutch_b.yaml'
    assert preset in {Path(f) for f in report['files']}
    assert load_preset(str(preset)).damping_defaults() == pytest.approx(zeta['fitted'],
                                                                        rel=1e-6)
    again = _run(tmp_path, targets)
    assert again.returncode == EXIT_USAGE and 'pass --resume' in again.stderr
    resumed = _calibrate(tmp_path, targets, '--resume')
    assert resumed['cells_computed'] == 0
    assert resumed['cells_reused'] >= report['cells_computed']
    assert resumed['parameters'][0]['fitted'] == zeta['fitted']


@pytest.mark.slow
def test_an_impact_type_the_bounds_cannot_reach_is_reported_and_exits_1(
        tmp_path: Path) -> None:
    """Clutch B in WOT at 3000 rpm never rattles for zeta in [0.1, 0.2]: no match, exit 1."""
    cells = _generate(damping_ratio=0.15)[:1]
    cells[0]['impact'] = 'double-sided'
    proc = _run(tmp_path, {'name': 'unreachable', 'cells': cells,
                           'parameters': {'damping.ratio': {'bounds': [0.1, 0.2]}},
                           'options': _options(),
                           'fit': {'start_samples': 2, 'max_evaluations': 3}})
    assert proc.returncode == 1, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert report['impact_types'] == {'matched': 0, 'measured': 1, 'all_match': False}
    (cell,) = report['cells']
    assert cell['impact'] == {**cell['impact'], 'measured': 'double-sided',
                              'simulated': 'no-impact', 'matches': False}
    assert cell['impact']['violation_backlash'] > 0.01  # the margin, at least


@pytest.mark.slow
def test_per_coupling_damping_ratios_the_model_made_are_recovered_within_2_percent(
        tmp_path: Path) -> None:
    """The clutch damper's and the unloaded mesh's own ratios, 0.08 and 0.016, recovered."""
    truth = {'clutch_damper': 0.08, 'unloaded_mesh': 0.016}
    report = _calibrate(tmp_path, {
        'name': 'recover_pair', 'cells': _generate(own=truth, cells=PAIR_CELLS,
                                                   rtol=PAIR_RTOL),
        'parameters': {'damping.coupling_ratios.clutch_damper': {'initial': 0.05,
                                                                 'bounds': [0.02, 0.2]},
                       'damping.coupling_ratios.unloaded_mesh': {'initial': 0.01,
                                                                 'bounds': [0.004, 0.05]}},
        'options': dict(_options(), rtol=PAIR_RTOL), 'fit': {'start_samples': 0}})
    fitted = {p['path'].rsplit('.', 1)[1]: p['fitted'] for p in report['parameters']}
    for name, value in truth.items():
        assert fitted[name] == pytest.approx(value, rel=0.02), name
    for p in report['parameters']:
        assert p['standard_error'] is not None and p['standard_error'] < 0.02 * p['fitted']


def test_a_gearbox_pairs_own_damping_ratio_is_calibrated(tmp_path: Path) -> None:
    """``damping.coupling_ratios.fifth_mesh`` of five_speed: fitted, and in the preset written.

    A tiny fit (one quiet cell, 0.1 s, three evaluations): the path is accepted, the cells
    run, and the calibrated preset file carries the fitted ratio and loads.
    """
    report = _calibrate(tmp_path, {
        'name': 'fifth', 'cells': [{'preset': 'five_speed', 'condition': 'wot', 'rpm': 3000.0,
                                    'pp_m_s2': {'fifth': 4.5}}],
        'parameters': {'damping.coupling_ratios.fifth_mesh': {'initial': 0.03,
                                                              'bounds': [0.005, 0.2]}},
        'options': {'duration_s': 0.1, 'steady': {'cycles': CYCLES}},
        'fit': {'start_samples': 0, 'max_evaluations': 3}})
    (fitted,) = report['parameters']
    assert fitted['path'] == 'damping.coupling_ratios.fifth_mesh'
    assert fitted['fitted'] != fitted['start']  # the fifth's P-P follows its own ratio
    preset = load_preset(str(Path(report['out']) / 'presets' / 'five_speed.yaml'))
    assert preset.driveline('wot').coupling('fifth_mesh').damping_ratio == pytest.approx(
        fitted['fitted'], rel=1e-6)


def test_a_coupling_ratio_a_gearbox_lacks_names_its_own_couplings(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The paper's ``unloaded_mesh`` is no coupling of five_speed: one line, its couplings."""
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({
        'cells': [{'preset': 'five_speed', 'condition': 'wot', 'rpm': 3000,
                   'pp_m_s2': {'fifth': 4.5}}],
        'parameters': {'damping.coupling_ratios.unloaded_mesh': {'bounds': [0.005, 0.2]}}}),
        encoding='utf-8')
    assert main(['calibrate', str(path), '--out', str(tmp_path / 'out'), '--quiet']) == \
        EXIT_USAGE
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert 'unknown coupling of five_speed' in err and 'fifth_mesh' in err, err


# --- bad targets files -------------------------------------------------------------------

GOOD = {'cells': [{'preset': 'clutch_c', 'condition': 'wot', 'rpm': 1800,
                   'pp_m_s2': {'engaged': 3.68}}],
        'parameters': {'damping.ratio': {'bounds': [0.03, 0.3]}}}


def _bad(**changes) -> dict:
    data = json.loads(json.dumps(GOOD))
    for path, value in changes.items():
        node = data
        parts = path.split('/')
        for part in parts[:-1]:
            node = node[int(part)] if isinstance(node, list) else node[part]
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = value
        elif value is None:
            node.pop(last)
        else:
            node[last] = value
    return data


BAD = [
    (_bad(**{'cells/0/pp_m_s2/engaged': -3.0}), 'cells[0].pp_m_s2.engaged = -3.0',
     'must lie in'),
    (_bad(**{'cells/0/impact': 'triple-sided'}), "cells[0].impact = 'triple-sided'",
     'no-impact'),
    (_bad(**{'cells/0/pp_m_s2': None}), 'cells[0]', 'needs a measured pp_m_s2'),
    (_bad(**{'cells/0/preset': 'clutch_z'}), "cells[0].preset = 'clutch_z'", 'unknown preset'),
    (_bad(**{'cells/0/rpm': 50}), 'cells[0].rpm = 50', 'must lie in [100, 20000] rpm'),
    (_bad(**{'cells/0/band_hz': 60000}), 'cells[0].band_hz = 60000',
     'below the Nyquist frequency'),
    (_bad(**{'cells/0/weight': 0}), 'cells[0].weight = 0', 'must lie in (0, '),
    (_bad(parameters={'damping.ration': {'bounds': [0.03, 0.3]}}),
     "parameters.damping.ration = 'damping.ration'", "no key 'ration' in damping"),
    (_bad(parameters={'damping.ratio': {'bounds': [0.3, 0.03]}}),
     'parameters.damping.ratio', 'bounds must rise'),
    (_bad(parameters={'damping.ratio': {'bounds': [0.03, 1.5]}}),
     'parameters.damping.ratio.bounds[1] = 1.5', 'must lie in [0, 1]'),
    (_bad(parameters={'damping.ratio': {'bounds': [0.03, 0.3], 'initial': 0.5}}),
     'parameters.damping.ratio', 'initial 0.5 lies outside the bounds'),
    (_bad(parameters={'clutch.hysteresis_kgfm': {'bounds': [1, 2]}}),
     "parameters.clutch.hysteresis_kgfm = 'clutch.hysteresis_kgfm'", 'scale: true'),
    (_bad(parameters={'damping.coupling_ratios.flywheel': {'bounds': [0.03, 0.3]}}),
     "parameters.damping.coupling_ratios.flywheel = 'damping.coupling_ratios.flywheel'",
     'unknown coupling of clutch_c'),
    (_bad(parameters={}), 'parameters = {}', 'at least 1 item'),
    (_bad(fits={'start_samples': 2}), 'fits', "did you mean 'fit'?"),
    (_bad(fit={'diff_step': 2}), 'fit.diff_step = 2', 'must lie in'),
]


@pytest.mark.parametrize('data,field,reason', BAD, ids=[b[1].split(' =')[0] for b in BAD])
def test_a_bad_targets_file_is_one_line_naming_the_field_and_the_value(
        tmp_path: Path, capsys: pytest.CaptureFixture, data: dict, field: str,
        reason: str) -> None:
    """Every mistake in a targets file stops ``calibrate`` with exit 2 and one line."""
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data), encoding='utf-8')
    code = main(['calibrate', str(path), '--out', str(tmp_path / 'out'), '--quiet'])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE
    assert len(err.strip().splitlines()) == 1, err
    assert f'{path}: {field}' in err and reason in err, err
    assert not (tmp_path / 'out').exists()  # refused before anything ran


def test_the_installed_calibrate_refuses_a_bad_file_in_one_line(tmp_path: Path) -> None:
    """The console script: a malformed YAML file and an unknown key, exit 2, one line each."""
    cases = [('cells: [\n', 'malformed YAML'),
             (yaml.safe_dump(_bad(cels=[])), "cels = []: unknown key; did you mean 'cells'?")]
    for text, expected in cases:
        path = tmp_path / 'bad.yaml'
        path.write_text(text, encoding='utf-8')
        proc = subprocess.run([str(RATTLE_SIM), 'calibrate', str(path)], capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == EXIT_USAGE
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert expected in proc.stderr and proc.stdout == ''


# --- the model's side: per-coupling ratios, impact margins ---------------------------------

def test_a_couplings_own_damping_ratio_gives_2_zeta_sqrt_k_m_and_ignores_the_scale() -> None:
    """damping.coupling_ratios sets zeta_j of that coupling only, unloaded mesh included."""
    own = {'clutch_damper': 0.2, 'unloaded_mesh': 0.03}
    preset = load_preset('clutch_a', overrides={'damping': {'coupling_ratios': own}})
    scenario = build_scenario(preset, 'wot', 1800.0, damping_ratio=0.07)
    names = scenario.driveline.coupling_names
    masses = effective_masses(scenario.model)
    for j, name in enumerate(names):
        zeta = own.get(name, 0.07 * (0.2 if name == 'unloaded_mesh' else 1.0))
        expected = 2.0 * zeta * math.sqrt(scenario.stiffness[j] * masses[j])
        assert scenario.damping[j] == pytest.approx(expected, rel=1e-12), name


@pytest.mark.parametrize('lo,hi,kind', [
    (0.6e-4, 0.7e-4, 'no-impact'),        # always on the drive flank (b/2 = 0.05 mm)
    (0.01e-4, 0.7e-4, 'single-sided'),    # into the gap, back to the drive flank
    (-0.6e-4, 0.7e-4, 'double-sided'),    # both flanks
])
def test_impact_margins_vanish_exactly_where_the_type_changes(
        lo: float, hi: float, kind: str) -> None:
    """The violation of the trace's own type is zero; of the other types it is positive."""
    record = {pair: {'displacement_min_m': lo, 'displacement_max_m': hi}
              for pair in ('engaged', 'unloaded')}
    margins = impact_margins(record, (0.5e-4, 0.5e-4))
    for target in ('no-impact', 'single-sided', 'double-sided'):
        v = impact_violation(target, margins, 0.0)
        assert (v == 0.0) == (target == kind), (target, v)
    # the violation is the distance in backlashes (b = 0.1 mm): into the gap by 0.049 mm
    assert impact_violation('no-impact', impact_margins(
        {p: {'displacement_min_m': 0.01e-4, 'displacement_max_m': 0.7e-4}
         for p in ('engaged', 'unloaded')}, (0.5e-4, 0.5e-4)), 0.0) == pytest.approx(
        2 * 0.49, rel=1e-9)
