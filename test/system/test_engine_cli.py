"""The engine choice on the command line: --engine and --coarse for run, reproduce and bench."""

import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from rattle_sim.cli import main

SCRIPT = Path(sys.executable).with_name('rattle-sim')


def _cli(*args: str) -> subprocess.CompletedProcess:
    """Run the installed console script."""
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ))


@pytest.mark.parametrize('engine', ['exact', 'dopri5'])
def test_run_json_reports_each_engines_solver_and_work(engine: str) -> None:
    """`rattle-sim run --engine E --json`: the solver block names the engine and its work."""
    result = _cli('run', '--preset', 'clutch_c', '--duration', '0.2', '--json', '--quiet',
                  '--engine', engine)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    solver = data['solver']
    assert solver['method'] == engine
    assert solver['sample_rate_hz'] == pytest.approx(100000.0)
    if engine == 'exact':
        assert set(solver['events_per_s']) >= {'stage', 'contact', 'separation', 'stick',
                                               'breakaway', 'reversal', 'hold', 'graze'}
        assert solver['events']['stick'] > 0 and solver['events']['breakaway'] > 0
        assert solver['modes_visited'] == len(solver['modes']) >= 2
        assert solver['matrix_vector_products'] >= solver['steps'] > 0
    else:
        assert solver['nfev'] > 0 and solver['rtol'] == 1e-6
    assert data['unloaded']['impact'] in ('no-impact', 'single-sided', 'double-sided')


def test_the_default_engine_is_exact_and_its_summary_gives_events_per_second(
        capsys: pytest.CaptureFixture) -> None:
    """Without --engine, `run` uses the exact engine; the text summary lists events/s."""
    assert main(['run', '--preset', 'clutch_a', '--duration', '0.1', '--quiet']) == 0
    out = capsys.readouterr().out
    assert 'solver: method exact' in out
    assert 'events/s: ' in out and 'contact' in out


def test_an_unknown_engine_is_a_usage_error() -> None:
    """`--engine rk4` exits with status 2 and names the choices."""
    result = _cli('run', '--preset', 'clutch_c', '--duration', '0.1', '--engine', 'rk4')
    assert result.returncode == 2
    assert "invalid choice: 'rk4'" in result.stderr and 'exact' in result.stderr


def test_run_coarse_reaches_the_same_steady_state(capsys: pytest.CaptureFixture) -> None:
    """`run --coarse` records only the windows the detector needs: same steady state."""
    argv = ['run', '--preset', 'clutch_c', '--condition', 'coast', '--json', '--quiet',
            '--max-duration', '30', '--method', 'simulate']
    assert main(argv) == 0
    dense = json.loads(capsys.readouterr().out)
    assert main(argv + ['--coarse']) == 0
    coarse = json.loads(capsys.readouterr().out)
    assert dense['steady_state']['kind'] == coarse['steady_state']['kind'] == 'quiet'
    assert len(coarse['windows']) < len(dense['windows'])
    for gear in ('engaged', 'unloaded'):
        assert coarse[gear]['pp_acceleration_m_s2'] == pytest.approx(
            dense[gear]['pp_acceleration_m_s2'], rel=0.01)
    assert coarse['solver']['coarse_steps'] > 0


def test_bench_runs_both_engines_side_by_side(capsys: pytest.CaptureFixture) -> None:
    """`bench --cells C --no-reference --json`: both engines' figures and the speedup."""
    assert main(['bench', '--cells', 'clutch_c:wot:1800', '--duration', '0.4',
                 '--no-reference', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    (cell,) = report['cells']
    assert (cell['preset'], cell['condition'], cell['rpm']) == ('clutch_c', 'wot', 1800.0)
    for engine in ('exact', 'dopri5', 'coarse'):
        assert cell[engine]['real_time_factor'] > 0.0
        assert cell[engine]['impact'] in ('no-impact', 'single-sided', 'double-sided')
    assert cell['speedup'] == pytest.approx(cell['exact']['real_time_factor']
                                            / cell['dopri5']['real_time_factor'])
    assert cell['exact']['solver']['modes_visited'] >= 2
    assert cell['dopri5']['solver']['nfev'] > 0
    assert report['worst_cell'] == 'clutch_c wot 1800'
    assert report['rtf_goal'] == 100.0 and report['speedup_goal'] == 8.0


def test_bench_repeats_report_the_fastest_run_of_each_kind(
        capsys: pytest.CaptureFixture) -> None:
    """`bench --repeat 2`: two runs of each kind, the fastest one reported."""
    assert main(['bench', '--cells', 'clutch_c:wot:3000', '--duration', '0.2', '--repeat', '2',
                 '--no-reference', '--json']) == 0
    (cell,) = json.loads(capsys.readouterr().out)['cells']
    for kind in ('exact', 'dopri5', 'coarse'):
        factors = cell[kind]['real_time_factors']
        assert len(factors) == 2
        assert cell[kind]['real_time_factor'] == max(factors)


def test_bench_writes_a_dated_page_with_the_machine_the_command_and_the_spread(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`bench --markdown DIR`: DIR/engines-<date>.md holds what the bench printed, and more."""
    import datetime
    assert main(['bench', '--cells', 'clutch_c:wot:3000', '--duration', '0.2', '--repeat', '2',
                 '--no-reference', '--markdown', str(tmp_path / 'pages')]) == 0
    printed = capsys.readouterr().out
    page = tmp_path / 'pages' / f'engines-{datetime.date.today().isoformat()}.md'
    assert f'page: {page}' in printed
    text = page.read_text()
    assert text.startswith('# Engine bench')
    assert 'Command: `rattle-sim bench --cells clutch_c:wot:3000 --duration 0.2 --repeat 2 ' \
        in text
    assert '- Processor: ' in text and 'Load average (1, 5, 15 min) at the start: ' in text
    (row,) = [line for line in text.splitlines() if line.startswith('| clutch_c wot 3000 |')]
    assert row.count('-') >= 3  # the exact, dopri5 and coarse spreads over the two rounds
    summary = [line for line in printed.splitlines() if line.startswith('worst ')]
    assert summary and all(line in text for line in summary)


def test_bench_shorter_than_one_analysis_window_is_a_usage_error() -> None:
    """`bench --duration 0.2` at 1800 rpm (a window is 20 cycles, 0.333 s): one line, exit 2."""
    result = _cli('bench', '--cells', 'clutch_c:wot:1800', '--duration', '0.2',
                  '--no-reference')
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        'rattle-sim: error: --duration = 0.2: is shorter than one analysis window '
        '(20 firing cycles, 0.333 s at the slowest cell chosen)']


def test_bench_with_an_unknown_cell_is_a_usage_error() -> None:
    """`bench --cells nope` exits with status 2 and a one-line message."""
    result = _cli('bench', '--cells', 'clutch_x:wot:1800', '--duration', '0.1',
                  '--no-reference')
    assert result.returncode == 2
    assert result.stderr.strip().startswith('rattle-sim: error:')
    assert 'cells' in result.stderr and 'Traceback' not in result.stderr


def test_reproduce_takes_the_reference_engine(capsys: pytest.CaptureFixture) -> None:
    """`reproduce --engine dopri5` runs every cell with DOPRI5."""
    assert main(['reproduce', '--json', '--quiet', '--max-duration', '0.1',
                 '--engine', 'dopri5']) == 0
    records = json.loads(capsys.readouterr().out)
    assert len(records) == 12
    assert {r['simulated']['solver']['method'] for r in records} == {'dopri5'}


def test_bench_line_says_how_far_a_rattling_mean_lies_outside_the_spread() -> None:
    """A mean outside DOPRI5's spread is reported with its distance from the nearer edge."""
    from rattle_sim.bench.engines import _cell_line
    run = {'real_time_factor': 40.0, 'cpu_real_time_factor': 40.0, 'impact': 'double-sided'}
    spread = {'exact_mean': 5202.0, 'low': 5199.0, 'high': 5200.0, 'within': False}
    check = {'clutch_smoothing': 1e4, 'unloaded': {'dopri5_mean': 5201.7, 'gap': 2e-5,
                                                   'gap_at_preset_smoothing': 5e-4}}
    entry = {'preset': 'clutch_a', 'condition': 'wot', 'rpm': 1800.0, 'speedup': 10.0,
             'exact': run, 'dopri5': run, 'coarse': run,
             'accuracy': {'no_impact': False, 'exact': {'impact_agrees': True},
                          'rattling_spread': {'unloaded': spread}, 'smoothing_check': check}}
    assert 'NO (0.04 % outside)' in _cell_line(entry)  # 2 / 5200
    spread.update(exact_mean=5190.0)
    assert 'NO (0.17 % outside)' in _cell_line(entry)  # 9 / 5199
    spread.update(exact_mean=5199.5, within=True)
    assert _cell_line(entry).endswith(
        'in [5199, 5200]: yes; dopri5 at sigma_c 10000 5202 (gap 0.002 %, 0.050 % at the '
        "preset's)  impact double-sided (same)")


def test_bench_on_a_rattling_cell_runs_the_smoothing_check(capsys: pytest.CaptureFixture
                                                           ) -> None:
    """One window of clutch_a WOT 1800: dopri5 at 10 sigma_c lies nearer the exact mean."""
    assert main(['bench', '--cells', 'clutch_a:wot:1800', '--duration', '0.4', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    (cell,) = report['cells']
    check = cell['accuracy']['smoothing_check']
    assert (check['clutch_smoothing'], check['rtol']) == (1e4, 1e-8)
    unloaded = check['unloaded']
    assert unloaded['gap'] < unloaded['gap_at_preset_smoothing']
    exact = cell['accuracy']['rattling_spread']['unloaded']['exact_mean']
    assert unloaded['gap'] == pytest.approx(abs(exact - unloaded['dopri5_mean']) / exact,
                                            rel=1e-3)
    assert report['smoothing_check']['worst_gap'] == max(check['engaged']['gap'],
                                                         unloaded['gap'])
    assert main(['bench', '--cells', 'clutch_a:wot:1800', '--duration', '0.4']) == 0
    assert 'smoothing check on rattling cells: dopri5 with sigma_c x 10' in \
        capsys.readouterr().out


def test_sharper_clutch_multiplies_only_the_clutch_smoothing() -> None:
    """The smoothing check's scenario: sigma_c times 10 in the clutch law, the rest kept."""
    from rattle_sim.model.scenario import build_scenario
    from rattle_sim.bench.engines import sharper_clutch
    scenario = build_scenario('clutch_b', 'coast', 3000.0)
    sharper = sharper_clutch(scenario, 10.0)
    law, near = (s.driveline.coupling('clutch_damper').law for s in (scenario, sharper))
    assert scenario.preset.data['clutch_smoothing'] == 1e3
    assert (law.sigma, near.sigma) == (1e3, 1e4)
    assert (sharper.condition, sharper.rpm, sharper.throttle, sharper.damping_ratio) == (
        'coast', 3000.0, 0.0, scenario.damping_ratio)
    np.testing.assert_array_equal(sharper.static_deflections.shape,
                                  scenario.static_deflections.shape)
    np.testing.assert_allclose(sharper.model.mobility, scenario.model.mobility)
