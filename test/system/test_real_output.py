"""The blocks of real output in the Markdown files still match what their commands print.

``rattle_sim.docs.real_output`` runs each marked block's commands (``make docs`` rewrites
the blocks); here every checked block of every Markdown file of the repository (the
README and ``docs/**``) is run and compared, numbers aside.  The mechanism itself is
tested on small files first.
"""

from pathlib import Path

import pytest

from rattle_sim.docs.real_output import check_file, check_files, find_blocks, masked
from rattle_sim.docs.real_output import regenerate_file
from rattle_sim.errors import InputError

REPO = Path(__file__).resolve().parents[2]
#: Folders that hold no documentation of this repository.
SKIPPED = {'.git', '.venv', 'build', 'install', 'log', 'runs', 'studies', 'calibrations'}


def _markdown_files() -> list:
    return sorted(p for p in REPO.rglob('*.md')
                  if not SKIPPED & set(p.relative_to(REPO).parts[:-1]))


def test_masking_ignores_numbers_and_blank_runs_but_not_words():
    assert masked('simulated 6.000 s in  6.007 s (x1.2e-3, -4)') == \
        masked('simulated 5.999 s in 12.5 s (x7e+8, 0)')
    assert masked('recorded 18613 messages') != masked('recorded 18613 samples')
    assert masked('a\n\nb') == masked('a\nb')


def test_a_marked_block_is_regenerated_and_then_checks_clean(tmp_path):
    doc = tmp_path / 'doc.md'
    doc.write_text('Intro.\n\n<!-- real-output: printf "x y\\n" > data.txt -->\n```text\n'
                   '$ cat data.txt\nstale 1\n$ echo 42; ros2 run rattle_sim rattle-sim '
                   '--version | cut -c1-10\n```\n\n```text\n$ unmarked\nkept\n```\n')
    (block,) = find_blocks(doc)
    assert [c for c, _ in block.commands] == [
        'cat data.txt', 'echo 42; ros2 run rattle_sim rattle-sim --version | cut -c1-10']
    reports = check_file(doc)
    assert len(reports) == 2 and '-stale #' in reports[0] and '+x y' in reports[0]
    assert regenerate_file(doc) == 1
    text = doc.read_text()
    assert '$ cat data.txt\nx y\n$ echo 42' in text and 'rattle-sim' in text.split('42')[1]
    assert '$ unmarked\nkept\n' in text
    assert check_file(doc) == []


def test_an_unchecked_block_is_regenerated_but_not_checked(tmp_path):
    doc = tmp_path / 'doc.md'
    doc.write_text('<!-- real-output unchecked: echo live > out.txt -->\n```text\n'
                   '$ cat out.txt\nstale\n```\n<!-- real-output -->\n```text\n$ echo 1\n2\n```\n')
    first, second = find_blocks(doc)
    assert (first.checked, first.setup, second.checked) == (False, 'echo live > out.txt', True)
    assert check_file(doc) == []  # numbers aside, 1 is 2; the stale block is not compared
    assert regenerate_file(doc, checked_only=True) == 1 and 'stale' in doc.read_text()
    assert regenerate_file(doc) == 2
    assert '$ cat out.txt\nlive\n' in doc.read_text()


def test_a_marker_must_stand_on_a_block_of_commands(tmp_path):
    doc = tmp_path / 'doc.md'
    doc.write_text('<!-- real-output -->\nnot a fence\n')
    with pytest.raises(InputError, match='right above a fence'):
        find_blocks(doc)
    doc.write_text('<!-- real-output -->\n```text\nno prompt\n```\n')
    with pytest.raises(InputError, match='begins with'):
        find_blocks(doc)


def _files_with_checked_blocks() -> list:
    return [f for f in _markdown_files() if any(b.checked for b in find_blocks(f))]


def test_the_docs_hold_checked_blocks_and_only_the_live_demo_is_unchecked():
    files = _markdown_files()
    assert REPO / 'README.md' in files and REPO / 'docs' / 'guides' / 'node.md' in files
    blocks = [b for f in files for b in find_blocks(f)]
    assert sum(b.checked for b in blocks) >= 10
    assert {b.path.relative_to(REPO).as_posix() for b in blocks if not b.checked} == \
        {'README.md'}  # the live demo only


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('path', _files_with_checked_blocks(),
                         ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_real_output_block_of_the_docs_matches_its_commands(path):
    """The checked real-output blocks of a Markdown file are what the code prints now."""
    reports = check_files([path])  # each block in a folder and a ROS domain of its own
    assert not reports, '\n\n'.join(reports) + '\n\n(run `make docs` to regenerate them)'
