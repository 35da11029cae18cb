"""Benchmarks of the node: start-up latency and real-time headroom, recording on and off.

Runs the installed ``sim_node`` in subprocesses on a private ROS domain with
discovery on localhost, and reads the node's own end-of-run summary line.
"""

import random
import re
import statistics
import subprocess
import tempfile
import time

from rattle_sim.tools.ros_session import ros_environment, Session, sim_node_command

_FIRST = re.compile(r'first state published ([\d.]+) s after the process started')
_SUMMARY = re.compile(r'simulated ([\d.]+) s in ([\d.]+) s wall \(real-time factor ([\d.]+)\), '
                      r'missed deadlines (\d+)')


def _node(params: dict, domain: int) -> subprocess.Popen:
    return subprocess.Popen(sim_node_command(params), env=ros_environment(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def startup_latency(repeats: int = 3, preset: str = 'clutch_a') -> list:
    """Return ``(published, received)`` seconds after process start, per repeat.

    *published* is the node's own account of its first JointState; *received*
    adds DDS discovery and delivery to a probe that was waiting for it.
    """
    from sensor_msgs.msg import JointState

    results = []
    for _ in range(repeats):
        domain = random.randint(101, 200)
        session = Session('rattle_bench_probe', domain)
        got = []
        session.node.create_subscription(JointState, '/driveline/joint_states',
                                         lambda m: got.append(time.monotonic()), 10)
        session.spin_once(0.1)
        start = time.monotonic()
        proc = _node({'preset': preset}, domain)
        while not got and time.monotonic() - start < 60.0:
            session.spin_once(0.01)
        deadline = time.monotonic() + 0.5  # let the node log its first-publish line
        while time.monotonic() < deadline:
            session.spin_once(0.05)
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=30)
        match = _FIRST.search(out)
        results.append((float(match.group(1)) if match else float('nan'),
                        got[0] - start if got else float('inf')))
        session.close()
    return results


def run_summary(params: dict) -> dict:
    """Run the node to its ``duration_s`` and return its summary figures."""
    proc = _node(params, random.randint(101, 200))
    out, _ = proc.communicate(timeout=600)
    match = _SUMMARY.search(out)
    if proc.returncode != 0 or match is None:
        raise RuntimeError(f'sim_node failed ({proc.returncode}):\n{out}')
    simulated, wall, factor, missed = match.groups()
    return {'simulated_s': float(simulated), 'wall_s': float(wall),
            'real_time_factor': float(factor), 'missed_deadlines': int(missed)}


def run_node_bench(*, preset: str = 'clutch_a', rpm: float = 1800.0,
                   duration_s: float = 5.0, progress=print) -> dict:
    """Return start-up latency and real-time figures of the node, recording on and off."""
    latency = startup_latency()
    published = [p for p, _ in latency]
    received = [r for _, r in latency]
    progress(f'first JointState published {", ".join(f"{x:.2f}" for x in published)} s after '
             f'process start (warm JIT cache); received by a waiting subscriber after '
             f'{", ".join(f"{x:.2f}" for x in received)} s (DDS discovery included)')
    report = {'first_state_published_s': published, 'first_state_received_s': received,
              'first_state_published_median_s': statistics.median(published),
              'preset': preset, 'rpm': rpm, 'duration_s': duration_s}
    base = {'preset': preset, 'engine_rpm': rpm, 'duration_s': duration_s}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (('free_running', {'real_time_factor': 0.0}),
                             ('free_running_recording', {'real_time_factor': 0.0,
                                                         'record_path': f'{tmp}/free'}),
                             ('real_time_recording', {'real_time_factor': 1.0,
                                                      'record_path': f'{tmp}/rt'})):
            report[label] = run_summary({**base, **extra})
            r = report[label]
            progress(f'{label:24s} achieved real-time factor {r["real_time_factor"]:.2f}, '
                     f'missed deadlines {r["missed_deadlines"]}')
    return report
