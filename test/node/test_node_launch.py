"""The launch file ``launch/sim.launch.py``: installed, parses, and (with ``launch``) builds.

``launch`` and ``launch_ros`` are not on PyPI, so the pinned environment lacks
them; where they can be imported (a ROS 2 install), the description is built
and its node action made.
"""

import ast
from pathlib import Path
import runpy

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / 'launch' / 'sim.launch.py'

#: The arguments issue 11.6 asks for, and the clock remapping.
ARGUMENTS = ('preset', 'params_file', 'record_path', 'namespace', 'use_sim_time', 'clock_topic')


@pytest.fixture(scope='module')
def launch_file() -> dict:
    """Return the launch file's globals (it loads without launch installed)."""
    return runpy.run_path(str(LAUNCH_FILE))


def _defaults(launch_file) -> dict:
    return {name: default for name, (default, _) in launch_file['ARGUMENTS'].items()}


def test_the_launch_file_is_installed_with_the_package():
    """setup.py installs launch/*.launch.py into share/rattle_sim/launch (ros2 launch finds it)."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    data_files = next(kw.value for node in ast.walk(tree) if isinstance(node, ast.Call)
                      for kw in node.keywords if kw.arg == 'data_files')
    entries = [ast.unparse(e) for e in data_files.elts]
    assert "('share/' + package_name + '/launch', glob('launch/*.launch.py'))" in entries


def test_the_launch_file_takes_the_documented_arguments(launch_file):
    assert tuple(launch_file['ARGUMENTS']) == ARGUMENTS
    assert callable(launch_file['generate_launch_description'])


def test_the_arguments_become_parameters_namespace_and_remapping(launch_file):
    value = {**_defaults(launch_file), 'preset': 'clutch_c', 'namespace': 'car2',
             'clock_topic': '/car2/clock', 'use_sim_time': 'true', 'record_path': 'runs/x'}
    options = launch_file['node_options'](value)
    assert (options['package'], options['executable'], options['name']) == \
        ('rattle_sim', 'sim_node', 'rattle_sim')
    assert options['parameters'] == [{'preset': 'clutch_c', 'record_path': 'runs/x',
                                      'use_sim_time': True}]
    assert options['namespace'] == 'car2'
    assert options['remappings'] == [('/clock', '/car2/clock')]
    assert float(options['sigterm_timeout']) >= 10 and float(options['sigkill_timeout']) >= 10


def test_the_defaults_leave_the_preset_to_the_params_file(launch_file):
    value = {**_defaults(launch_file), 'params_file': 'config/dmf.yaml'}
    options = launch_file['node_options'](value)
    assert options['parameters'] == ['config/dmf.yaml', {'use_sim_time': False}]
    assert options['namespace'] == '' and options['remappings'] == [('/clock', '/clock')]


def test_the_launch_description_builds(launch_file):
    try:
        import launch
        from launch_ros.actions import Node
    except ImportError as exc:
        pytest.skip(f'launch / launch_ros cannot be imported here ({exc}); they come with a '
                    'ROS 2 install, not from PyPI')
    description = launch_file['generate_launch_description']()
    declared = [a.name for a in description.entities
                if isinstance(a, launch.actions.DeclareLaunchArgument)]
    assert declared == list(ARGUMENTS)
    context = launch.LaunchContext()
    context.launch_configurations.update(_defaults(launch_file))
    opaque = next(e for e in description.entities
                  if isinstance(e, launch.actions.OpaqueFunction))
    (node,) = opaque.execute(context)
    assert isinstance(node, Node)
    assert (node.node_package, node.node_executable) == ('rattle_sim', 'sim_node')
