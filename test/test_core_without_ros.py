"""The numerical core imports, runs and plots without rclpy (STYLE principle 1)."""

import subprocess
import sys

CORE = ['units', 'errors', 'couplings', 'kernels', 'driveline', 'engine', 'presets',
        'operating_point', 'scenario', 'linear', 'dopri', 'simulate', 'reference', 'metrics',
        'reproduce', 'bench', 'live', 'recording', 'bag_reader', 'analyze', 'plots', 'cli',
        'ros_session']


def test_core_modules_do_not_import_rclpy():
    """Importing every core module (and running a short simulation) loads no rclpy."""
    code = ('import sys\n'
            + ''.join(f'import rattle_sim.{m}\n' for m in CORE)
            + 'from rattle_sim.scenario import build_scenario\n'
            'from rattle_sim.simulate import simulate\n'
            "simulate(build_scenario('clutch_c'), duration_s=0.01)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy')\n"
            'assert not bad, bad\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
