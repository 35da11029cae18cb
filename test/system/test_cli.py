"""Command-line smoke tests, run in-process through rattle_sim.cli.main."""

import errno
import json
import os
from pathlib import Path

import pytest

from rattle_sim.cli import main

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
SUBCOMMANDS = ('params', 'modes', 'run', 'reproduce', 'bench', 'demo')


def _json(capsys: pytest.CaptureFixture, argv: list):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_modes_json_lists_sorted_frequencies_with_the_60_hz_clutch_mode(
        capsys: pytest.CaptureFixture) -> None:
    """`modes --preset clutch_a --json` has sorted natural frequencies, one at 60 Hz +- 2%."""
    data = _json(capsys, ['modes', '--preset', 'clutch_a', '--json'])
    freqs = data['natural_frequencies_hz']
    assert freqs == sorted(freqs) and len(freqs) == 6
    assert any(abs(f - 60.0) <= 0.02 * 60.0 for f in freqs)


def test_modes_json_gives_the_mobility_at_each_loose_gear_by_pair(
        capsys: pytest.CaptureFixture) -> None:
    """`modes --json`: the mobility per loose pair, in the gearbox's order (paper: unloaded)."""
    import numpy as np

    from rattle_sim.model.linear import mobility
    from rattle_sim.model.scenario import build_scenario

    data = _json(capsys, ['modes', '--preset', 'five_speed', '--json'])['mobility']
    assert list(data['pairs']) == ['first', 'second', 'fourth', 'fifth']
    freqs = data['frequencies_hz']
    assert freqs[0] == 1.0 and freqs[-1] == pytest.approx(1e4) and freqs == sorted(freqs)
    for pair, entry in data['pairs'].items():
        assert entry['inertia'] == f'{pair}_gear'
        assert len(entry['magnitude_rad_per_s_nm']) == len(entry['phase_deg']) == len(freqs)
    paper = _json(capsys, ['modes', '--preset', 'clutch_a', '--json'])['mobility']
    (entry,) = paper['pairs'].values()
    assert list(paper['pairs']) == ['unloaded'] and entry['inertia'] == 'unloaded_gear'
    expected = mobility(build_scenario('clutch_a', 'wot', 1800.0), np.array(freqs))
    np.testing.assert_allclose(entry['magnitude_rad_per_s_nm'], np.abs(expected), rtol=1e-12)
    np.testing.assert_allclose(entry['phase_deg'], np.degrees(np.angle(expected)), rtol=1e-12)


def test_modes_plot_of_a_gearbox_draws_a_curve_per_loose_gear(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`modes --preset five_speed --plot FILE.png` draws the mobility at each loose gear."""
    from rattle_sim.plots import driveline

    drawn, real = [], driveline.plot_modes

    def plot_modes(modes, frequencies_hz, mobilities, path, **kwargs):
        drawn.append(list(mobilities))
        return real(modes, frequencies_hz, mobilities, path, **kwargs)
    monkeypatch.setattr(driveline, 'plot_modes', plot_modes)
    path = tmp_path / 'modes.png'
    for preset in ('five_speed', 'clutch_a'):
        assert main(['modes', '--preset', preset, '--plot', str(path)]) == 0
        assert path.read_bytes()[:8] == PNG_MAGIC
    assert drawn == [['first_gear', 'second_gear', 'fourth_gear', 'fifth_gear'],
                     ['unloaded_gear']]


def test_params_json_gives_each_couplings_damping_and_static_deflection(
        capsys: pytest.CaptureFixture) -> None:
    """`params --format json` reports damping and static deflection of every coupling."""
    data = _json(capsys, ['params', '--preset', 'clutch_b', '--format', 'json'])
    couplings = data['couplings']
    assert list(couplings) == ['clutch_damper', 'input_shaft', 'engaged_mesh', 'unloaded_mesh',
                               'drive_shaft']
    for name, entry in couplings.items():
        assert entry['damping'] > 0.0, name
        unit = 'm' if name.endswith('_mesh') else 'rad'
        assert isinstance(entry[f'static_deflection_{unit}'], float), name
    # WOT: both meshes sit on their drive flank (deflection beyond b/2 = 5e-5 m)
    assert couplings['engaged_mesh']['static_deflection_m'] > 5e-5
    assert couplings['unloaded_mesh']['static_deflection_m'] > 5e-5


def test_params_yaml_is_the_default_format(capsys: pytest.CaptureFixture) -> None:
    """`params` without --format prints YAML naming the preset."""
    import yaml
    assert main(['params', '--preset', 'dmf', '--condition', 'coast']) == 0
    data = yaml.safe_load(capsys.readouterr().out)
    assert data['preset'] == 'dmf' and data['condition'] == 'coast' and data['rpm'] == 3000.0


def test_run_json_has_the_documented_keys(capsys: pytest.CaptureFixture) -> None:
    """`run --duration 0.05 --json` reports P-P, impact types, convergence and timing."""
    data = _json(capsys, ['run', '--preset', 'clutch_c', '--duration', '0.05', '--json',
                          '--quiet'])
    for gear in ('engaged', 'unloaded'):
        assert isinstance(data[gear]['pp_acceleration_m_s2'], float)
        assert data[gear]['impact'] in ('no-impact', 'single-sided', 'double-sided')
    for key in ('converged', 'simulated_s', 'wall_s', 'real_time_factor'):
        assert key in data
    assert data['simulated_s'] == pytest.approx(0.05)
    assert data['real_time_factor'] == pytest.approx(data['simulated_s'] / data['wall_s'])


def test_run_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`run --plot FILE.png` writes a PNG file."""
    path = tmp_path / 'run.png'
    assert main(['run', '--preset', 'clutch_a', '--duration', '0.03', '--quiet',
                 '--plot', str(path)]) == 0
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert str(path) in capsys.readouterr().err


def test_modes_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`modes --plot FILE.png` writes a PNG file."""
    path = tmp_path / 'modes.png'
    assert main(['modes', '--preset', 'clutch_a', '--plot', str(path)]) == 0
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert '60.' in capsys.readouterr().out


@pytest.mark.parametrize('command', (None,) + SUBCOMMANDS)
def test_help_of_every_subcommand_exits_0(command: str, capsys: pytest.CaptureFixture) -> None:
    """`--help` of the program and of each subcommand exits with status 0."""
    argv = ['--help'] if command is None else [command, '--help']
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    assert 'usage:' in capsys.readouterr().out


def test_reproduce_runs_every_paper_cell(capsys: pytest.CaptureFixture) -> None:
    """`reproduce --json` returns 0 with one record per paper cell."""
    records = _json(capsys, ['reproduce', '--json', '--quiet', '--max-duration', '0.2'])
    assert len(records) == 12


@pytest.mark.parametrize('argv', (
    ['run', '--preset', 'clutch_c', '--duration', '0.03', '--quiet'],
    ['modes', '--preset', 'clutch_a'],
    ['continue', '--preset', 'clutch_c', '--param', 'rpm', '--from', '3000', '--to', '2990',
     '--quiet'],
))
def test_a_figure_that_cannot_be_written_is_one_line_after_the_results(
        argv: list, tmp_path: Path, capsys: pytest.CaptureFixture,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A full disk while the figure is written: the results first, then one line, exit 1."""
    from matplotlib.figure import Figure

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Figure, 'savefig', full_disk)
    path = tmp_path / 'figure.png'
    assert main(argv + ['--plot', str(path)]) == 1
    captured = capsys.readouterr()
    assert 'P-P' in captured.out or 'f [Hz]' in captured.out  # the results were printed
    lines = [line for line in captured.err.splitlines() if 'error' in line]
    assert lines == [f"rattle-sim: error: cannot write the figure '{path}': "
                     f'{os.strerror(errno.ENOSPC)}']
    assert 'Traceback' not in captured.err


def test_continue_over_a_key_a_gear_pair_lacks_creates_it(capsys: pytest.CaptureFixture) -> None:
    """`continue --param gearbox.pairs[4].backlash_mm` on five_speed (its 5th has no own)."""
    data = _json(capsys, ['continue', '--preset', 'five_speed', '--param',
                          'gearbox.pairs[4].backlash_mm', '--from', '0.1', '--to', '0.12',
                          '--rpm', '3000', '--max-points', '2', '--no-plot', '--quiet',
                          '--json'])
    assert data['parameter'] == 'gearbox.pairs[4].backlash_mm'
    assert [p['value'] for p in data['points']][0] == pytest.approx(0.1)
    assert len(data['points']) == 2


def test_continue_over_an_empty_range_is_a_one_line_usage_error(
        capsys: pytest.CaptureFixture) -> None:
    """`continue --from X --to X` names --to and exits 2."""
    assert main(['continue', '--preset', 'clutch_a', '--param', 'rpm', '--from', '3000',
                 '--to', '3000']) == 2
    assert capsys.readouterr().err.strip() == (
        'rattle-sim: error: --to = 3000.0: must differ from --from (an empty range)')
