"""Start-up of the installed ``sim_node``: bad values are one line and exit code 2."""

import subprocess

import pytest

from rattle_sim.ros.parameters import PARAMETER_SPECS
from ros_harness import error_lines, executable, next_domain_id, NodeProcess, ROOT

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _fails_with_one_line(node: NodeProcess, *needles: str) -> str:
    assert node.wait(60.0) == 2, node.output()
    lines = error_lines(node.output())
    assert len(lines) == 1, node.output()
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize('params,needles', [
    ({'real_time_factor': -1.0}, ('real_time_factor = -1.0', 'greater than or equal to 0')),
    ({'engine_rpm': 5000}, ('engine_rpm = 5000', 'less than or equal to 3000')),
    ({'engine_rpm': 'fast'}, ('engine_rpm', 'valid number')),
    ({'throttle': '.nan'}, ('throttle = nan', 'finite')),
    ({'record_rate_hz': 33333.0}, ('record_rate_hz', 'must divide')),
    ({'engine': 'euler'}, ('engine', 'unknown engine')),
    ({'preset': 'no_such_clutch'}, ('no_such_clutch', 'unknown; choose one of')),
    ({'use_sim_time': 3}, ('use_sim_time',)),
])
def test_a_bad_value_on_the_command_line_is_one_line_and_exit_2(params, needles):
    _fails_with_one_line(NodeProcess(next_domain_id(), params), *needles)


@pytest.mark.parametrize('body,needles', [
    ('engine_rpm: fast', ('engine_rpm', 'valid number')),
    ('engine_rpm: .nan', ('engine_rpm = nan', 'finite')),
    ('duration_s: -2.0', ('duration_s = -2.0', 'greater than or equal to 0')),
    ('preset: [clutch_a, clutch_b]', ('preset', 'string')),
    ('diagnostics_window_cycles: 2.5', ('diagnostics_window_cycles', 'integer')),
])
def test_a_bad_value_in_a_params_file_is_one_line_and_exit_2(tmp_path, body, needles):
    path = tmp_path / 'params.yaml'
    path.write_text(f'/rattle_sim:\n  ros__parameters:\n    {body}\n')
    _fails_with_one_line(NodeProcess(next_domain_id(), None, params_file=str(path)), *needles)


def test_a_malformed_params_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/rattle_sim:\n  ros__parameters:\n    preset: [clutch_a\n')
    _fails_with_one_line(NodeProcess(next_domain_id(), None, params_file=str(bad)),
                         "Couldn't parse params file")


def test_a_malformed_preset_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / 'mine.yaml'
    bad.write_text('clutch:\n  stiffness_kgfm_per_deg: [0.1, 0.2\n')
    _fails_with_one_line(NodeProcess(next_domain_id(), {'preset': str(bad)}),
                         'mine.yaml', 'malformed YAML')


def test_an_existing_record_path_is_one_line_and_exit_2(tmp_path):
    existing = tmp_path / 'taken'
    existing.mkdir()
    _fails_with_one_line(NodeProcess(next_domain_id(), {'record_path': str(existing)}),
                         'already exists')
    assert list(existing.iterdir()) == []


def test_a_domain_fast_dds_cannot_take_is_one_line_and_exit_2():
    """ROS_DOMAIN_ID 233: said before rclpy starts, not Fast DDS's lines and exit 1."""
    node = NodeProcess(233)
    _fails_with_one_line(node, 'ROS_DOMAIN_ID', '0 to 232')
    assert 'RTPS' not in node.output(), node.output()


def test_help_lists_every_parameter_and_topic_and_exits():
    result = subprocess.run([executable('sim_node'), '--help'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0
    for spec in PARAMETER_SPECS:
        assert f'  {spec.name} (default' in result.stdout
    assert 'driveline/joint_states' in result.stdout and '  throttle (' in result.stdout


def test_an_unknown_parameter_is_named_in_a_warning(tmp_path):
    """A typo in a params file does not pass silently."""
    path = tmp_path / 'typo.yaml'
    path.write_text('/rattle_sim:\n  ros__parameters:\n    engine_rmp: 2000.0\n'
                    '    duration_s: 0.01\n    real_time_factor: 0.0\n')
    node = NodeProcess(next_domain_id(), None, params_file=str(path))
    assert node.wait(60.0) == 0, node.output()
    assert 'ignoring unknown parameters: engine_rmp' in node.output()


def test_every_config_file_starts_the_node(tmp_path):
    """The shipped params files pass the schema (run for 10 ms each, free-running)."""
    for path in sorted((ROOT / 'config').glob('*.yaml')):
        node = NodeProcess(next_domain_id(), {'duration_s': 0.01, 'real_time_factor': 0.0},
                           params_file=str(path))
        assert node.wait(60.0) == 0, node.output()
        assert f'{path.stem} at ' in node.output()
