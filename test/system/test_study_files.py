"""Study files without a cluster: paths, the schema and its errors, cells, hashes, the store."""

import json
from pathlib import Path
import subprocess
import sys

import pytest

from rattle_sim.cli import main
from rattle_sim.errors import ParameterError
from rattle_sim.model.paths import parse_path, PathError, scaled, set_path
from rattle_sim.model.presets import load_preset
from rattle_sim.model.scenario import build_scenario, describe
from rattle_sim.studies.cells import scenario_hash, scenario_of
from rattle_sim.studies.expand import expand
from rattle_sim.studies.spec import builtin_studies, load_study, parse_study
from rattle_sim.studies.store import ResultStore

RATTLE_SIM = Path(sys.executable).with_name('rattle-sim')

#: Clutch A's stage values as data/clutch_a.yaml writes them (Table 1).
A_STIFFNESS = [0.018, 0.11, 1.06, 3.27]
A_HYSTERESIS = [0.1, 0.2, 2.0, 2.7]


def _study(tmp_path: Path, text: str, name: str = 'study.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def _spec(text: str, tmp_path: Path):
    return load_study(str(_study(tmp_path, text)))


# --- paths -------------------------------------------------------------------------------

def test_a_path_parses_into_keys_and_indices() -> None:
    """``clutch.hysteresis_kgfm[1]`` is the key, the key and index 1; bad syntax is refused."""
    assert parse_path('clutch.hysteresis_kgfm[1]') == ('clutch', 'hysteresis_kgfm', 1)
    assert parse_path('engine.wot.1800.amplitudes[0]') == ('engine', 'wot', '1800',
                                                           'amplitudes', 0)
    for bad in ('', 'a..b', '[1]', 'a[x]', 'a.', 'a[1', 'a b'):
        with pytest.raises(PathError):
            parse_path(bad)


def test_setting_a_path_copies_the_data_and_null_removes_a_key() -> None:
    """set_path leaves its input alone, writes by index, and None removes a mapping key."""
    data = load_preset('clutch_a').data
    changed = set_path(data, parse_path('clutch.hysteresis_kgfm[1]'), 0.4)
    assert changed['clutch']['hysteresis_kgfm'] == [0.1, 0.4, 2.0, 2.7]
    assert data['clutch']['hysteresis_kgfm'] == A_HYSTERESIS
    removed = set_path(data, parse_path('coast_stopper'), None)
    assert 'coast_stopper' not in removed and 'coast_stopper' in data
    engine_key = set_path(data, parse_path('engine.wot.1800.mean'), 150.0)
    assert engine_key['engine']['wot'][1800]['mean'] == 150.0  # YAML's int key found


def test_a_path_must_exist_except_in_an_optional_block() -> None:
    """A misspelt key or an index past the end fails; clutch C may gain a coast stopper."""
    data = load_preset('clutch_a').data
    with pytest.raises(PathError, match='no key'):
        set_path(data, parse_path('clutch.hysterisis_kgfm'), 1.0)
    with pytest.raises(PathError, match='out of range'):
        set_path(data, parse_path('clutch.hysteresis_kgfm[4]'), 1.0)
    c = set_path(load_preset('clutch_c').data, parse_path('coast_stopper.negative_angle_deg'),
                 -30.0)
    assert c['coast_stopper'] == {'negative_angle_deg': -30.0}


def test_scale_multiplies_a_number_or_each_entry_of_a_list() -> None:
    """A scale factor applies to a number and element-wise to a list; a mapping is refused."""
    assert scaled(2.0, 1.5) == 3.0
    assert scaled([1, 2], 0.5) == [0.5, 1.0]
    with pytest.raises(PathError):
        scaled({'a': 1}, 2.0)


# --- the schema and its one-line errors --------------------------------------------------

@pytest.mark.parametrize('body, field, value', [
    ('axes:\n  clutch.hysteresis_kgfm[9]: [0.1]', 'axes.clutch.hysteresis_kgfm[9]', '[0.1]'),
    ('axes:\n  clutch.hysterisis_kgfm[1]: [0.1]', 'axes.clutch.hysterisis_kgfm[1]', '[0.1]'),
    ('axes:\n  clutch.hysteresis_kgfm[1]: [0.1, -0.2]', 'axes.clutch.hysteresis_kgfm[1][1]',
     '-0.2'),
    ('axes:\n  clutch.hysteresis_kgfm[1]: [0.1, abc]', 'axes.clutch.hysteresis_kgfm[1][1]',
     "'abc'"),
    ('axes:\n  clutch.hysteresis_kgfm[1]: []', 'axes.clutch.hysteresis_kgfm[1]', '[]'),
    ('axes:\n  clutch.positive_angles_deg[1]: [30]', 'axes.clutch.positive_angles_deg[1][0]',
     '30'),
    ('axes:\n  clutch.stiffness_kgfm_per_deg: {scale: [1, .nan]}',
     'axes.clutch.stiffness_kgfm_per_deg.scale[1]', 'nan'),
    ('options: {engine: rk4}', 'options.engine', "'rk4'"),
    ('options: {duration_s: -1}', 'options.duration_s', '-1'),
    ('damping_ratio: [0.05, -1]', 'damping_ratio[1]', '-1'),
    ('axez: {}', 'axez', '{}'),
])
def test_a_bad_study_file_fails_in_one_line_naming_the_field(
        tmp_path: Path, capsys: pytest.CaptureFixture, body: str, field: str,
        value: str) -> None:
    """Unknown paths, bad values and empty axes: exit 2, one line naming field and value."""
    path = _study(tmp_path, f'base: clutch_a\nrpm: [1800]\n{body}\n')
    assert main(['study', str(path), '--out', str(tmp_path / 'out'), '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f'{path}: {field} = {value}' in err
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('body, expected', [
    ('base: clutch_z\nrpm: [1800]', "base = 'clutch_z': unknown preset"),
    ('base: clutch_a\nrpm: [4000]', 'rpm = 4000.0: outside the torque and drag tables'),
    ('base: clutch_a\nrpm: {from: 1800, to: 1000, step: 100}', 'rpm = '),
    ('base: clutch_a', 'rpm = None: is required'),
])
def test_an_unknown_preset_or_speed_fails_through_the_installed_script(
        tmp_path: Path, body: str, expected: str) -> None:
    """The console script prints one error line without a traceback and exits 2."""
    path = _study(tmp_path, body + '\n')
    proc = subprocess.run([str(RATTLE_SIM), 'study', str(path), '--out', str(tmp_path / 'o')],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.strip().count('\n') == 0
    assert expected in proc.stderr


def test_study_list_shows_every_built_in_study(capsys: pytest.CaptureFixture) -> None:
    """`study --list` names the Fig. 18 studies, the rattle map and the Table 7 comparison."""
    assert main(['study', '--list']) == 0
    out = capsys.readouterr().out
    for name in ('fig18a_stiffness', 'fig18b_transition', 'fig18b_preload', 'fig18c_stopper',
                 'fig18d_hysteresis', 'rattle_map', 'modified_vs_a', 'symmetry', 'bench_24'):
        assert name in out
    assert set(builtin_studies()) >= {'rattle_map', 'modified_vs_a'}


def test_every_built_in_study_expands_into_valid_cells() -> None:
    """Each shipped study validates; the rattle map covers 5 presets x 2 conditions x 13."""
    sizes = {name: len(expand(load_study(name))) for name in builtin_studies()}
    assert sizes['rattle_map'] == 5 * 2 * 13
    assert sizes['bench_24'] == 24
    assert sizes['fig18c_stopper'] == 7 * 2
    assert sizes['symmetry'] == 2 * 2


# --- cells -------------------------------------------------------------------------------

def test_a_cell_is_the_scenario_built_by_hand_from_the_preset(tmp_path: Path) -> None:
    """An axis value yields the scenario load_preset(overrides=...) gives, hash included."""
    spec = _spec('base: clutch_a\npoints: [{condition: coast, rpm: 2400}]\naxes:\n'
                 '  clutch.hysteresis_kgfm[1]: [0.4]\n'
                 '  clutch.stiffness_kgfm_per_deg: {scale: [0.5]}\n', tmp_path)
    cell, = expand(spec)
    expected = build_scenario(load_preset('clutch_a', overrides={'clutch': {
        'hysteresis_kgfm': [0.1, 0.4, 2.0, 2.7],
        'stiffness_kgfm_per_deg': [k * 0.5 for k in A_STIFFNESS]}}), 'coast', 2400.0)
    built = scenario_of(cell)
    assert {k: v for k, v in describe(built).items() if k != 'preset'} == \
        {k: v for k, v in describe(expected).items() if k != 'preset'}
    assert cell.scenario_hash == scenario_hash(expected)
    assert cell.inputs['clutch.stiffness_kgfm_per_deg'] == [k * 0.5 for k in A_STIFFNESS]
    assert cell.scales == {'clutch.stiffness_kgfm_per_deg': 0.5}


def test_the_factorial_crosses_presets_axes_damping_and_points(tmp_path: Path) -> None:
    """2 presets x 3 values x 2 damping ratios x (2 conditions x 2 speeds) = 48 cells."""
    spec = _spec('base: [clutch_a, clutch_modified]\nconditions: [wot, coast]\n'
                 'rpm: {from: 1800, to: 3000, step: 1200}\ndamping_ratio: [0.05, 0.1]\n'
                 'axes:\n  clutch.hysteresis_kgfm[0]: [0.05, 0.1, 0.2]\n', tmp_path)
    cells = expand(spec)
    assert len(cells) == 48
    assert {(c.base, c.condition, c.rpm) for c in cells} == {
        (b, c, r) for b in ('clutch_a', 'clutch_modified') for c in ('wot', 'coast')
        for r in (1800.0, 3000.0)}
    assert [c.index for c in cells] == list(range(48))
    assert len({c.hash for c in cells}) == 48


def test_explicit_cells_replace_the_factorial_and_may_set_their_point(tmp_path: Path) -> None:
    """A `cells:` list is crossed with the points unless a cell sets its own."""
    spec = _spec('base: clutch_a\npoints: [{condition: wot, rpm: 1800}, '
                 '{condition: coast, rpm: 3000}]\ncells:\n  - {}\n'
                 '  - {coast_stopper: null}\n'
                 '  - {condition: wot, rpm: 2400, damping_ratio: 0.1}\n', tmp_path)
    cells = expand(spec)
    assert [(c.condition, c.rpm) for c in cells] == [('wot', 1800.0), ('coast', 3000.0),
                                                     ('wot', 1800.0), ('coast', 3000.0),
                                                     ('wot', 2400.0)]
    assert cells[4].damping_ratio == 0.1
    no_stopper = scenario_of(cells[3]).driveline.coupling('clutch_damper').law
    assert no_stopper.stopper_stiffness is None
    assert scenario_of(cells[1]).driveline.coupling('clutch_damper').law.stopper_negative > 0


def test_the_scenario_hash_ignores_what_a_condition_does_not_use(tmp_path: Path) -> None:
    """WOT has no stopper: moving it leaves the WOT hash alone and changes the coast one."""
    cells = expand(_spec('base: clutch_a\nconditions: [wot, coast]\nrpm: [3000]\naxes:\n'
                         '  coast_stopper.negative_angle_deg: [-8.51, -12.0]\n', tmp_path))
    wot = {c.scenario_hash for c in cells if c.condition == 'wot'}
    coast = {c.scenario_hash for c in cells if c.condition == 'coast'}
    assert len(wot) == 1 and len(coast) == 2


def test_a_relative_preset_file_is_found_beside_the_study(tmp_path: Path) -> None:
    """`base: my.yaml` names a preset file next to the study file, wherever the CWD is."""
    (tmp_path / 'my.yaml').write_text('flywheel: single_mass\nclutch:\n'
                                      '  stiffness_kgfm_per_deg: [1.0]\n'
                                      '  hysteresis_kgfm: [2.0]\n'
                                      '  positive_angles_deg: [30.0]\n'
                                      '  negative_angles_deg: [-30.0]\n', encoding='utf-8')
    cell, = expand(_spec('base: my.yaml\npoints: [{condition: wot, rpm: 1800}]\n', tmp_path))
    law = scenario_of(cell).driveline.coupling('clutch_damper').law
    assert law.n_stages == 1 and cell.base == 'my.yaml'


def test_an_explicit_cell_names_one_of_the_studys_bases(tmp_path: Path) -> None:
    """A cell's `base` outside the study's bases is an error, not a silently dropped cell."""
    with pytest.raises(ParameterError, match=r"cells\[1\]\.base = 'clutch_c'"):
        expand(_spec('base: [clutch_a, clutch_b]\nrpm: [1800]\ncells:\n  - {base: clutch_b}\n'
                     '  - {base: clutch_c}\n', tmp_path))


@pytest.mark.parametrize('command', ('study', 'design-check'))
def test_help_of_the_study_commands_exits_0(command: str, capsys: pytest.CaptureFixture) -> None:
    """`study --help` and `design-check --help` show the options and exit 0."""
    with pytest.raises(SystemExit) as info:
        main([command, '--help'])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for option in ('--out', '--workers', '--scheduler', '--resume', '--engine', '--json'):
        assert option in out


def test_parse_study_rejects_axes_and_cells_together(tmp_path: Path) -> None:
    """A study gives a factorial (axes) or explicit cells, not both."""
    with pytest.raises(ParameterError, match='not both'):
        parse_study({'base': 'clutch_a', 'rpm': [1800], 'axes': {'clutch.hysteresis_kgfm[0]':
                                                                 [0.1]}, 'cells': [{}]},
                    source='s.yaml')


# --- the store ---------------------------------------------------------------------------

def _record(index: int, hash_: str, error=None) -> dict:
    return {'study': 's', 'index': index, 'hash': hash_, 'preset': 'clutch_a',
            'condition': 'wot', 'rpm': 1800.0, 'impact': 'no-impact', 'error': error,
            'engaged': {'pp_acceleration_m_s2': 1.5 + index, 'impact': 'no-impact'},
            'windows': [{'t_end_s': 0.1}],
            'inputs': {'base': 'clutch_a', 'clutch.negative_angles_deg': [-3.0, -9.0]}}


def test_the_store_journals_each_cell_and_folds_it_into_parquet_and_csv(
        tmp_path: Path) -> None:
    """Records round-trip through the journal and the table; the CSV has flat columns."""
    store = ResultStore(tmp_path / 'out')
    store.start('name: s\n')
    store.add(_record(1, 'h1'))
    store.add(_record(0, 'h0', error='SimulationError: boom'))
    journal = (tmp_path / 'out' / 'journal.jsonl').read_text().splitlines()
    assert [json.loads(line)['hash'] for line in journal] == ['h1', 'h0']
    store.close()
    assert not (tmp_path / 'out' / 'journal.jsonl').exists()
    loaded = ResultStore(tmp_path / 'out').load()
    assert loaded == [_record(0, 'h0', error='SimulationError: boom'), _record(1, 'h1')]
    assert set(ResultStore(tmp_path / 'out').done()) == {'h1'}  # an errored cell is not done
    import pandas as pd
    csv = pd.read_csv(tmp_path / 'out' / 'results.csv')
    assert 'record' not in csv.columns
    assert list(csv['engaged.pp_acceleration_m_s2']) == [1.5, 2.5]
    assert json.loads(csv['inputs.clutch.negative_angles_deg'][0]) == [-3.0, -9.0]


def test_a_torn_journal_line_is_skipped(tmp_path: Path) -> None:
    """A journal whose last line was cut by a kill still yields its complete records."""
    out = tmp_path / 'out'
    out.mkdir()
    line = json.dumps(_record(0, 'h0'))
    (out / 'journal.jsonl').write_text(line + '\n' + line[:25], encoding='utf-8')
    assert [r['hash'] for r in ResultStore(out).load()] == ['h0']


def test_a_study_band_reports_the_band_limited_pp_and_enters_the_hash(tmp_path: Path) -> None:
    """options.band_hz (or --band-hz) reaches every cell: its record and its hash."""
    from rattle_sim.studies.cells import run_cell
    text = ('base: clutch_c\nconditions: [wot]\nrpm: [1800]\n'
            'options: {duration_s: 0.05, steady: {cycles: 2}, band_hz: 1000}\n')
    spec = _spec(text, tmp_path)
    (cell,) = expand(spec)
    assert cell.settings.band_hz == 1000.0
    record = run_cell(cell)
    assert record['band_hz'] == 1000.0
    for gear in ('engaged', 'unloaded'):
        banded = record[gear]['pp_band_limited_m_s2']
        assert 0.0 < banded < record[gear]['pp_acceleration_m_s2']
    (other,) = expand(spec, band_hz=500.0)
    (unbanded,) = expand(_spec(text.replace(', band_hz: 1000', ''), tmp_path))
    assert len({cell.hash, other.hash, unbanded.hash}) == 3
    assert cell.scenario_hash == other.scenario_hash == unbanded.scenario_hash
    with pytest.raises(ParameterError, match='options.band_hz = 60000'):
        load_study(str(_study(tmp_path, text.replace('band_hz: 1000', 'band_hz: 60000'))))
