"""Bad command-line values of rattle-sim's study, design-check and calibrate: one line, exit 2.

Each case is refused before any Dask cluster starts, so these runs are quick.
"""

import subprocess

import pytest

from rattle_sim.cli.args import cpu_cores
from rattle_sim.cli.common import WORKERS_PER_CORE
from rattle_sim.errors import EXIT_USAGE
from ros_harness import executable


def _refused(args: list, cwd) -> str:
    result = subprocess.run([executable('rattle-sim'), *args], capture_output=True, text=True,
                            timeout=120, cwd=cwd)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == EXIT_USAGE, result.stderr
    assert len(lines) == 1 and 'Traceback' not in result.stderr, result.stderr
    return lines[0]


@pytest.mark.parametrize('command', [['study', 'fig18c_stopper'], ['design-check', 'clutch_a'],
                                     ['calibrate', 'paper']],
                         ids=['study', 'design-check', 'calibrate'])
def test_an_out_that_is_a_file_or_under_one_is_refused(tmp_path, command):
    """--out naming a file, or a folder under a file, names the file."""
    taken = tmp_path / 'results.txt'
    taken.write_text('keep me')
    line = _refused([*command, '--out', str(taken)], tmp_path)
    assert f"'{taken}' is a file, not a folder" in line
    line = _refused([*command, '--out', str(taken / 'sub')], tmp_path)
    assert f"('{taken}' is a file)" in line
    assert taken.read_text() == 'keep me'


@pytest.mark.parametrize('value', ['0', str(WORKERS_PER_CORE * cpu_cores() + 1), '1e9', 'many'])
def test_workers_is_bounded_by_the_cores(tmp_path, value):
    """--workers lies in 1..2 x cores (the help says so); beyond is refused at once."""
    line = _refused(['study', 'fig18c_stopper', '--workers', value, '--out',
                     str(tmp_path / 'out')], tmp_path)
    assert '--workers' in line and value in line
    assert not (tmp_path / 'out').exists()


def test_workers_help_states_the_bound():
    result = subprocess.run([executable('rattle-sim'), 'study', '--help'], capture_output=True,
                            text=True, timeout=60)
    assert f'from 1 to {WORKERS_PER_CORE} per core' in ' '.join(result.stdout.split())


def test_design_check_of_a_folder_or_a_path_without_suffix_is_one_line(tmp_path):
    """A folder is not a preset; a path without a suffix that is no file is unknown."""
    line = _refused(['design-check', str(tmp_path)], tmp_path)
    assert 'is a folder; give a preset name or a preset YAML file' in line
    line = _refused(['design-check', str(tmp_path / 'my_clutch')], tmp_path)
    assert 'unknown preset' in line and 'String should match pattern' not in line
