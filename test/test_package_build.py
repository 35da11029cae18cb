"""Packaging checks: package.xml metadata and a colcon build into a temporary tree."""

import os
from pathlib import Path
import subprocess
import sys
from xml.etree import ElementTree

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'rattle_sim'
EXECUTABLES = ('sim_node', 'rattle-sim', 'rattle-analyze', 'rattle-replay')
EXEC_DEPENDS = (
    'rclpy',
    'std_msgs',
    'sensor_msgs',
    'diagnostic_msgs',
    'rosgraph_msgs',
    'ros2launch',
    'python3-numpy',
    'python3-scipy',
    'python3-yaml',
    'python3-matplotlib',
)
TEST_DEPENDS = ('ament_flake8', 'ament_pep257', 'python3-pytest')
BUILD_TIMEOUT_S = 300.0


def _build_artifacts(root: Path) -> set[str]:
    """
    Return the names of build artifacts at the top level of a source tree.

    :param root: source tree to inspect
    :return: names of ``build``, ``install``, ``log`` and ``*.egg-info`` entries
    """
    return {
        p.name for p in root.iterdir()
        if p.name in ('build', 'install', 'log') or p.name.endswith('.egg-info')
    }


def test_package_xml_declares_format3_ament_python_and_dependencies() -> None:
    root = ElementTree.parse(REPO / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert root.findtext('version') == '0.1.0'
    assert root.findtext('license') == 'Apache-2.0'
    assert root.findtext('export/build_type') == 'ament_python'
    exec_depends = [e.text for e in root.findall('exec_depend')]
    assert sorted(exec_depends) == sorted(EXEC_DEPENDS)
    test_depends = [e.text for e in root.findall('test_depend')]
    assert sorted(test_depends) == sorted(TEST_DEPENDS)


@pytest.mark.slow
def test_colcon_build_installs_executables_index_marker_and_config(tmp_path: Path) -> None:
    colcon = Path(sys.executable).parent / 'colcon'
    assert colcon.is_file(), f'colcon not found next to {sys.executable}'
    artifacts_before = _build_artifacts(REPO)

    # --paths names the package directory itself, so colcon does not crawl the
    # repository (and finds nothing in .venv, build/ or install/ there).
    cmd = [
        str(colcon), '--log-base', str(tmp_path / 'log'),
        'build',
        '--paths', str(REPO),
        '--build-base', str(tmp_path / 'build'),
        '--install-base', str(tmp_path / 'install'),
        '--event-handlers', 'console_direct-',
    ]
    proc = subprocess.run(
        cmd, cwd=tmp_path, env=dict(os.environ), capture_output=True, text=True,
        timeout=BUILD_TIMEOUT_S, check=False)
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout}\n{proc.stderr}'

    install = tmp_path / 'install'
    built = sorted(p.name for p in install.iterdir() if p.is_dir())
    assert built == [PACKAGE]

    prefix = install / PACKAGE
    lib = prefix / 'lib' / PACKAGE
    for name in EXECUTABLES:
        exe = lib / name
        assert exe.is_file(), f'missing executable {exe}'
        assert os.access(exe, os.X_OK), f'not executable: {exe}'
    share = prefix / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (share / PACKAGE / 'package.xml').is_file()
    assert list((share / PACKAGE / 'config').glob('*.yaml'))
    launch_file = share / PACKAGE / 'launch' / 'sim.launch.py'
    assert 'def generate_launch_description' in launch_file.read_text()
    # sim_node is the plain script, which handles signals before any heavy import.
    assert 'sim_node_main' in (lib / 'sim_node').read_text()

    # The installed tree runs on its own: its scripts import the installed package and its
    # presets (what `ros2 run` would start after `source install/setup.bash`).
    site = next(prefix.glob('lib/python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site))
    for args in (['sim_node', '--help'], ['rattle-sim', 'modes', '--preset', 'dmf', '--json']):
        run = subprocess.run([sys.executable, str(lib / args[0])] + args[1:], env=env,
                             capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
    assert 'natural_frequencies_hz' in run.stdout
    probe = subprocess.run([sys.executable, '-c', 'import rattle_sim; print(rattle_sim.__file__)'],
                           env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert probe.stdout.strip().startswith(str(site))

    assert _build_artifacts(REPO) == artifacts_before, 'colcon wrote into the source tree'
