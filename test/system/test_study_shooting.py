"""Studies solved by shooting: the rows' stability columns, seeded lines, the methods agree.

The rows are checked against references computed apart from the study code: the decay time
from the row's own multiplier and the firing period of a 4-cylinder four-stroke engine
(two firings per revolution), an unseeded shot of each cell, and a simulation to the steady
state of the same cell.
"""

import json
import math
from pathlib import Path
import subprocess
import sys

import pandas as pd

from rattle_sim.bench.study import format_map_bench
from rattle_sim.model.scenario import build_scenario
from rattle_sim.orbits.steady import steady_state
from rattle_sim.studies.cells import line_key, run_cell, run_line
from rattle_sim.studies.expand import expand
from rattle_sim.studies.runner import _lines
from rattle_sim.studies.spec import load_study

RATTLE_SIM = Path(sys.executable).with_name('rattle-sim')

#: Lines of clutch C at WOT (quiet at every speed) and of clutch A at WOT (rattles at 2400
#: and 2700 rpm, quiet at 3000 rpm); on one worker they run as tasks of two seeded cells.
STUDY = ('name: shot\nbase: [clutch_c, clutch_a]\nconditions: [wot]\n'
         'rpm: [2400, 2700, 3000]\n')


def _study(tmp_path: Path, text: str = STUDY) -> Path:
    path = tmp_path / 'shot.yaml'
    path.write_text(text, encoding='utf-8')
    return path


def test_a_study_with_method_auto_reports_the_stability_of_each_cell(tmp_path: Path) -> None:
    """Rows name the method, Newton iterations, residual, largest |mu| and the decay time."""
    out = tmp_path / 'out'
    done = subprocess.run([str(RATTLE_SIM), 'study', str(_study(tmp_path)), '--out', str(out),
                           '--workers', '1', '--no-plots', '--quiet', '--json'],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(out / 'results.csv')
    assert len(table) == 6 and table['error'].isna().all()
    for _, row in table.iterrows():
        quiet = row['preset'] == 'clutch_c' or row['rpm'] == 3000.0
        assert row['steady_state.method'] == ('shooting' if quiet else 'simulate'), row['preset']
        if not quiet:  # clutch A at WOT 2400, 2700 rpm rattles: the orbit is refused, why said
            assert row['orbit.accepted'] in (False, 'False')
            assert isinstance(row['orbit.reason'], str) and row['orbit.reason']
            assert row['impact'] != 'no-impact'
            continue
        assert 1 <= row['orbit.newton_iterations'] <= 20
        assert 0.0 <= row['orbit.residual'] < 1e-6
        mu = row['orbit.max_multiplier']
        assert 0.0 < mu < 1.0
        period = 60.0 / (2.0 * row['rpm'])  # one firing of a 4-cylinder four-stroke [s]
        assert math.isclose(row['orbit.period_s'], period, rel_tol=1e-12)
        assert math.isclose(row['orbit.decay_s'], -period / math.log(mu), rel_tol=1e-9)
        assert row['impact'] == 'no-impact'


def test_a_seeded_line_gives_the_pp_of_unseeded_shooting(tmp_path: Path) -> None:
    """Each cell of a line seeded from its neighbour equals its own shot from the static point.

    The line crosses clutch A's onset of rattle (2400 rpm rattles, 2900 and 3000 are quiet),
    so a seed is dropped and taken up again on the way.
    """
    spec = load_study(str(_study(tmp_path, 'name: line\nbase: clutch_a\nconditions: [wot]\n'
                                 'rpm: [3000, 2400, 2900]\n')))
    cells = expand(spec)
    assert len({line_key(c) for c in cells}) == 1  # one line: they differ only in speed
    records = run_line(cells)
    for cell, record in zip(cells, records):
        assert isinstance(record, dict), record
        alone = steady_state(build_scenario('clutch_a', 'wot', cell.rpm), method='auto')
        assert record['steady_state']['method'] == alone.method
        for gear in ('engaged', 'unloaded'):
            pp = getattr(alone.metrics, gear).pp_acceleration_m_s2
            assert math.isclose(record[gear]['pp_acceleration_m_s2'], pp, rel_tol=1e-6), (
                cell.rpm, gear)
    assert [r['steady_state']['method'] for r in records] == ['shooting', 'simulate', 'shooting']
    for record in records:  # each cell's own work: its events over its own simulated time
        solver = record['solver']
        for kind, count in solver['events'].items():
            assert math.isclose(solver['events_per_s'][kind] * record['simulated_s'], count,
                                rel_tol=1e-6, abs_tol=1e-6), (record['rpm'], kind)


def test_study_method_simulate_agrees_with_shooting_on_a_quiet_cell(tmp_path: Path) -> None:
    """Clutch C at WOT 3000 rpm: --method simulate and shooting within 0.3 % in P-P."""
    spec = load_study(str(_study(tmp_path, 'name: one\nbase: clutch_c\nconditions: [wot]\n'
                                 'rpm: [3000]\n')))
    simulated = run_cell(expand(spec, method='simulate')[0])
    shot = run_cell(expand(spec, method='shooting')[0])
    assert simulated['steady_state']['method'] == 'simulate' and simulated['orbit'] is None
    assert shot['steady_state']['method'] == 'shooting'
    for gear in ('engaged', 'unloaded'):
        a = simulated[gear]['pp_acceleration_m_s2']
        b = shot[gear]['pp_acceleration_m_s2']
        assert abs(a - b) <= 3e-3 * abs(a), (gear, a, b)


def test_an_unknown_method_in_a_study_file_is_a_one_line_error(tmp_path: Path) -> None:
    """options.method outside auto/shooting/simulate: exit 2, one line naming the field."""
    path = _study(tmp_path, STUDY + 'options: {method: newton}\n')
    done = subprocess.run([str(RATTLE_SIM), 'study', str(path), '--out', str(tmp_path / 'o'),
                           '--quiet'], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'options.method' in lines[0] and 'newton' in lines[0], lines


def test_shot_cells_of_one_line_are_tasks_of_neighbours_in_order_of_speed(tmp_path: Path) -> None:
    """Forty speeds on one worker: four tasks of ten, in order; fixed-duration cells alone."""
    text = 'name: many\nbase: clutch_c\nconditions: [wot]\nrpm: {from: 1800, to: 2190, step: 10}\n'
    cells = expand(load_study(str(_study(tmp_path, text))))
    groups = {c.hash: [c] for c in reversed(cells)}
    tasks = _lines(groups, workers=1)
    assert [len(t) for t in tasks] == [10, 10, 10, 10]
    speeds = [groups[d][0].rpm for t in tasks for d in t]
    assert speeds == [1800.0 + 10.0 * i for i in range(40)]
    fixed = expand(load_study(str(_study(tmp_path, text + 'options: {duration_s: 0.1}\n'))))
    assert _lines({c.hash: [c] for c in fixed}, workers=1) == [[c.hash] for c in fixed]


def test_the_map_bench_study_runs_to_steady_state_and_its_summary_judges_the_goals() -> None:
    """bench_map: 3 x 2 x 25 cells, none of fixed duration; goals met or not as the numbers say."""
    cells = expand(load_study('bench_map'))
    assert len(cells) == 3 * 2 * 25 and all(c.settings.shoots for c in cells)
    quiet = [{'cell': 'a', 'auto_method': 'shooting', 'shooting_s': 0.004,
              'simulate_10s_s': 0.06, 'speedup': 15.0},
             {'cell': 'b', 'auto_method': 'simulate', 'shooting_s': 0.5,
              'simulate_10s_s': 0.06, 'speedup': 0.12}]
    report = {'study': 'bench_map', 'workers': 2, 'map_cells': 1000, 'map_goal_s': 30.0,
              'speedup': 9.0, 'runs': [{'method': 'simulate', 'map_s': 270.0},
                                       {'method': 'auto', 'map_s': 30.0}]}
    text = format_map_bench(report, quiet)
    assert 'at most 4.0 ms, at least 15.0x' in text and text.count('NOT met') == 0
    assert '270.0 s' in text and ' 30.0 s' in text and '9.0x' in text
    quiet[0]['shooting_s'] = 0.011  # over the 10-ms goal
    assert 'NOT met' in format_map_bench(report, quiet)


def test_run_json_reports_the_method_and_the_orbits_stability() -> None:
    """Run --json: a quiet cell shot with its stability, a rattling one simulated, why said.

    The shot reports Newton iterations, residual, largest |mu| and the decay time -T/ln|mu|
    (T one firing period); the output is strict JSON.
    """
    for rpm, method in ((3000.0, 'shooting'), (2400.0, 'simulate')):
        done = subprocess.run([str(RATTLE_SIM), 'run', '--preset', 'clutch_a', '--condition',
                               'wot', '--rpm', f'{rpm:g}', '--json', '--quiet'],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr

        def strict(constant):
            raise ValueError(f'not JSON: {constant}')

        data = json.loads(done.stdout, parse_constant=strict)
        orbit = data['orbit']
        assert data['steady_state']['method'] == method
        assert orbit['accepted'] is (method == 'shooting')
        mu = orbit['max_multiplier']
        assert math.isclose(orbit['decay_s'], -60.0 / (2.0 * rpm) / math.log(mu), rel_tol=1e-9)
        if method == 'shooting':
            assert orbit['residual'] < 1e-6 and mu < 1.0 and orbit['newton_iterations'] >= 1
            assert data['impact'] == 'no-impact'
        else:
            assert 'impacts' in orbit['reason'] and data['impact'] != 'no-impact'
