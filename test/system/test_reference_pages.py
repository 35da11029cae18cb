"""The reference pages in docs/reference are what the code makes of its schemas and parsers now.

``python -m rattle_sim.docs.reference`` (``make docs``) writes them; a change to a
parameter, a topic, a service, an option or a preset key that is not regenerated fails
here, naming the page.
"""

from pathlib import Path

from rattle_sim.cli import build_parser
from rattle_sim.docs import reference
from rattle_sim.model.schema import PresetData, StagedDamperData
from rattle_sim.ros.parameters import PARAMETER_SPECS
from rattle_sim.ros.topics import SERVICES, TOPICS

REPO = Path(__file__).resolve().parents[2]


def test_every_reference_page_is_what_the_code_makes_now():
    assert reference.DIRECTORY == REPO / 'docs' / 'reference'
    stale = reference.stale_pages()
    assert not stale, f'{", ".join(stale)} in docs/reference differ from the code: run make docs'


def test_a_page_that_differs_from_the_code_is_named_and_rewritten(tmp_path, capsys):
    assert reference.main(['--directory', str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(reference.PAGES)
    page = tmp_path / 'parameters.md'
    page.write_text(page.read_text().replace('| `engine_rpm` | float | `1800.0` |',
                                             '| `engine_rpm` | float | `2000.0` |'))
    capsys.readouterr()
    assert reference.main(['--check', '--directory', str(tmp_path)]) == 1
    assert 'parameters.md: differs from what the code makes' in capsys.readouterr().out
    assert reference.main(['--directory', str(tmp_path)]) == 0
    assert reference.main(['--check', '--directory', str(tmp_path)]) == 0


def test_the_pages_hold_every_parameter_topic_service_verb_option_and_preset_key():
    pages = reference.pages()
    for spec in PARAMETER_SPECS:
        assert f'| `{spec.name}` | {spec.kind.__name__} |' in pages['parameters.md']
    for topic in TOPICS:
        assert f'| `{topic.name}` | `{topic.msgtype}` |' in pages['topics.md']
    for service in SERVICES:
        assert f'| `{service.name}` | `std_srvs/srv/Trigger` |' in pages['topics.md']
    cli = pages['command-line.md']
    for name, verb in next(a for a in build_parser()._actions if a.choices).choices.items():
        assert f'### `rattle-sim {name}`' in cli
        for action in verb._actions:
            for option in action.option_strings:
                assert f'`{option}' in cli or option in ('-h', '--help')
    assert '## `rattle-analyze`' in cli and '## `rattle-replay`' in cli
    assert 'usage: sim_node' in cli
    for model in (PresetData, StagedDamperData):
        for key in model.model_fields:
            assert f'| `{key}` |' in pages['preset.md']
    assert '| `stiffness_kgfm_per_deg` | a list of 1 to 16 values, each a number in [0, 10000] ' \
        'kgf m/deg | yes |' in pages['preset.md']


def test_no_page_depends_on_the_machine(monkeypatch):
    """No core count and no terminal width reaches a page."""
    first = reference.pages()
    monkeypatch.setenv('COLUMNS', '40')
    monkeypatch.setattr('rattle_sim.cli.args.os.sched_getaffinity', lambda pid: {0, 1, 2, 3, 4})
    assert reference.pages() == first
