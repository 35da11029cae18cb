"""The numerical core imports, runs and plots without rclpy (STYLE principle 1)."""

import pkgutil
import subprocess
import sys

import rattle_sim

#: Modules that are the ROS shell (they import rclpy by design).
ROS_SHELL = {'rattle_sim.ros.node', 'rattle_sim.ros.replay', 'rattle_sim.ros.demo',
             'rattle_sim.bench.node', 'rattle_sim.ros.session',
             'rattle_sim.ros.lifecycle', 'rattle_sim.ros.messages', 'rattle_sim.ros.inputs',
             'rattle_sim.ros.wire', 'rattle_sim.ros.logs'}


def core_modules() -> list:
    """Return every module of the package outside the ROS shell."""
    found = pkgutil.walk_packages(rattle_sim.__path__, prefix='rattle_sim.')
    return sorted(m.name for m in found if m.name not in ROS_SHELL)


def _assert_runs(code: str, timeout: float = 120.0) -> None:
    """Run ``code`` in a fresh interpreter (nothing imported yet) and check that it passes."""
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=timeout)
    assert result.returncode == 0, result.stderr


def test_core_modules_do_not_import_rclpy():
    """Importing every core module (and running a short simulation) loads no rclpy."""
    modules = core_modules()
    assert 'rattle_sim.solve.simulate' in modules and 'rattle_sim.ros.bag_reader' in modules
    code = ('import sys\n'
            + ''.join(f'import {m}\n' for m in modules)
            + 'from rattle_sim.model.scenario import build_scenario\n'
            'from rattle_sim.solve.simulate import simulate\n'
            "simulate(build_scenario('clutch_c'), duration_s=0.01)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy')\n"
            'assert not bad, bad\n')
    _assert_runs(code, timeout=600)  # a cold JIT cache compiles first


def test_the_bag_reader_and_replay_import_neither_the_writer_nor_the_node():
    """Reading a bag needs the message format, not the bag writer or the ROS node."""
    code = ('import sys\n'
            'import rattle_sim.ros.bag_reader, rattle_sim.ros.analysis\n'
            "bad = [m for m in ('rattle_sim.ros.recording', 'rattle_sim.ros.node') "
            'if m in sys.modules]\n'
            'assert not bad, bad\n')
    _assert_runs(code)


def test_a_node_that_does_not_record_loads_no_bag_writer():
    """The bag writer's modules (rosbags, mcap, ruamel.yaml) load when a recording starts."""
    code = ('import sys\n'
            'import rattle_sim.ros.node\n'
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rosbags', 'mcap', 'ruamel') or m == 'rattle_sim.ros.recording')\n"
            'assert not bad, bad\n')
    _assert_runs(code)
