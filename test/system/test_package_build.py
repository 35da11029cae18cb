"""Packaging checks: package.xml's dependencies, and a colcon build into a temporary tree."""

import ast
import os
from pathlib import Path
import re
import subprocess
import sys
from xml.etree import ElementTree

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = 'rattle_sim'
#: The executables, each run as ``ros2 run rattle_sim <name>`` after a colcon build.
EXECUTABLES = ('sim_node', 'rattle-sim', 'rattle-analyze', 'rattle-replay')
#: What each third-party module that the package imports is declared as: its rosdep key,
#: or None where there is none (installed with pip from requirements-ros.txt).
IMPORTS = {
    'rclpy': 'rclpy', 'builtin_interfaces': 'builtin_interfaces',
    'rcl_interfaces': 'rcl_interfaces', 'std_msgs': 'std_msgs', 'sensor_msgs': 'sensor_msgs',
    'diagnostic_msgs': 'diagnostic_msgs', 'rosgraph_msgs': 'rosgraph_msgs',
    'std_srvs': 'std_srvs', 'ament_index_python': 'ament_index_python',
    'pytest': 'python3-pytest',  # the plugin of rattle_sim.testing
    'launch': 'launch', 'launch_ros': 'launch_ros',
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'pydantic': 'python3-pydantic',
    'annotated_types': 'python3-pydantic',  # installed with pydantic, which needs it
    'pandas': 'python3-pandas', 'numba': 'python3-numba',
    'llvmlite': 'python3-numba',  # installed with numba, which needs it
    'rosbags': 'python3-rosbags-pip',
    'mcap': None, 'dask': None, 'distributed': None, 'pyarrow': None,
}
#: Needed without being imported: pandas' parquet engine, which studies/store.py names.
NAMED_ONLY = {'pyarrow'}
#: The pip names of the modules without a rosdep key.
PIP_NAMES = {'mcap': 'mcap', 'dask': 'dask', 'distributed': 'distributed', 'pyarrow': 'pyarrow'}
#: Declared for ``ros2 launch``, which the package's launch file needs.
EXEC_ONLY = ('ros2launch',)
TEST_DEPENDS = ('ament_flake8', 'ament_pep257', 'python3-pytest', 'mcap-ros2-support')
BUILD_TIMEOUT_S = 300.0


def _third_party_imports() -> set:
    """Return the top-level modules that rattle_sim, its scripts and launch file import."""
    found = set()
    files = [*(REPO / PACKAGE).rglob('*.py'), REPO / 'scripts' / 'sim_node',
             *(REPO / 'launch').glob('*.py')]
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                found.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - {PACKAGE}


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
    keys = {key for key in IMPORTS.values() if key}
    assert sorted(exec_depends) == sorted(keys | set(EXEC_ONLY))
    test_depends = [e.text for e in root.findall('test_depend')]
    assert sorted(test_depends) == sorted(TEST_DEPENDS)


def test_every_import_is_declared_with_its_rosdep_key_or_pinned_for_pip() -> None:
    """Each third-party module imported is in package.xml, or has no key and is pinned.

    A module without a rosdep key is named in package.xml and in the install guide
    (docs/guides/install-ros.md), and pinned in requirements-ros.txt at the version of
    requirements.txt (as every pin there is).
    """
    assert _third_party_imports() | NAMED_ONLY == set(IMPORTS)
    pins = dict(re.findall(r'^([A-Za-z0-9_.-]+)==(\S+)', (REPO / 'requirements.txt').read_text(),
                           re.M))
    ros_pins = dict(re.findall(r'^([A-Za-z0-9_.-]+)==(\S+)',
                               (REPO / 'requirements-ros.txt').read_text(), re.M))
    assert ros_pins and all(pins.get(name) == version for name, version in ros_pins.items())
    comment = ' '.join(c.text for c in ElementTree.parse(
        REPO / 'package.xml', ElementTree.XMLParser(target=ElementTree.TreeBuilder(
            insert_comments=True))).getroot().iter(ElementTree.Comment))
    guide = (REPO / 'docs' / 'guides' / 'install-ros.md').read_text()
    for module, key in IMPORTS.items():
        if key is None:
            assert PIP_NAMES[module] in ros_pins, module
            assert PIP_NAMES[module] in comment, module
            assert f'`{PIP_NAMES[module]}`' in guide, module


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
    script = (lib / 'sim_node').read_text()
    assert script.index('StopRequest().install()') < script.index('import main')

    # The installed tree runs on its own: its scripts import the installed package and its
    # presets (what `ros2 run` would start after `source install/setup.bash`).
    site = next(prefix.glob('lib/python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site))
    # `ros2 run rattle_sim NAME` runs lib/rattle_sim/NAME of the package's prefix: each one
    # starts from there and answers --help.
    for name in EXECUTABLES:
        run = subprocess.run([sys.executable, str(lib / name), '--help'], env=env,
                             capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert run.returncode == 0 and 'usage: ' in run.stdout, (name, run.stderr)
    run = subprocess.run([sys.executable, str(lib / 'rattle-sim'), 'modes', '--preset', 'dmf',
                          '--json'], env=env, capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert 'natural_frequencies_hz' in run.stdout
    probe = subprocess.run([sys.executable, '-c', 'import rattle_sim; print(rattle_sim.__file__)'],
                           env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert probe.stdout.strip().startswith(str(site))

    assert _build_artifacts(REPO) == artifacts_before, 'colcon wrote into the source tree'


@pytest.mark.slow
@pytest.mark.ros
def test_the_example_package_builds_and_its_fixture_test_passes_under_colcon_test(tmp_path):
    """``colcon build`` of rattle_sim and the example, then ``colcon test`` of the example.

    Its test uses the rattle_sim fixture of the install tree (the plugin found through the
    installed entry point).  The node it starts is this environment's (``RATTLE_SIM_NODE``,
    without the install tree's PYTHONPATH): the install tree's would compile the engine
    again, for its sources' new paths.  (The whole example test runs under plain pytest in
    ``make test``; here its quick test.)
    """
    artifacts_before = _build_artifacts(REPO)
    colcon = str(Path(sys.executable).parent / 'colcon')
    base = [colcon, '--log-base', str(tmp_path / 'log')]
    paths = ['--paths', str(REPO), str(REPO / 'examples' / 'tip_out_shaper')]
    trees = ['--build-base', str(tmp_path / 'build'), '--install-base', str(tmp_path / 'install')]
    build = subprocess.run(base + ['build', *paths, *trees, '--event-handlers', 'console_direct-'],
                           cwd=tmp_path, capture_output=True, text=True,
                           timeout=BUILD_TIMEOUT_S, check=False)
    assert build.returncode == 0, f'colcon build failed:\n{build.stdout}\n{build.stderr}'
    assert (tmp_path / 'install' / 'tip_out_shaper' / 'lib' / 'tip_out_shaper' /
            'tip_out_shaper').is_file()
    node = tmp_path / 'sim_node'
    venv_node = Path(sys.executable).parent / 'sim_node'
    node.write_text(f'#!/bin/sh\nunset PYTHONPATH\nexec {venv_node} "$@"\n')
    node.chmod(0o755)
    test = subprocess.run(base + ['test', *paths, *trees, '--packages-select', 'tip_out_shaper',
                                  '--pytest-args', '-k', 'tip_in', '-p', 'no:cacheprovider',
                                  '--event-handlers', 'console_direct-'],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          check=False, env=dict(os.environ, RATTLE_SIM_NODE=str(node)))
    assert test.returncode == 0, f'colcon test failed:\n{test.stdout[-4000:]}\n{test.stderr}'
    result = subprocess.run(base + ['test-result', '--test-result-base', str(tmp_path / 'build'),
                                    '--verbose'], cwd=tmp_path, capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0 and '0 errors, 0 failures' in result.stdout, result.stdout
    assert re.search(r'Summary: [1-9]\d* tests?,', result.stdout), result.stdout
    assert _build_artifacts(REPO) == artifacts_before, 'colcon wrote into the source tree'
