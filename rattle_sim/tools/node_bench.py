"""Benchmarks of the node: start-up latency, real-time headroom, and the two engines.

Runs the installed ``sim_node`` in subprocesses on a private ROS domain with
discovery on localhost, and reads the node's own end-of-run summary line.
"""

import os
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


_LATENESS = re.compile(r'chunk lateness median ([\d.]+) ms, p99 ([\d.]+) ms')

#: Simulated seconds of the short and the long run at real time: the CPU rate is their
#: difference over the difference of durations, so start-up cancels.
ENGINE_RUNS_S = (3.0, 13.0)


def _cpu_run(params: dict) -> tuple:
    """Run the node to its duration; return (CPU s of the node and the writer, its log)."""
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(sim_node_command(params),
                                env=ros_environment(random.randint(101, 200)),
                                stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # the node and the writer it waited for
        log.seek(0)
        text = log.read().decode(errors='replace')
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f'sim_node failed:\n{text}')
    return usage.ru_utime + usage.ru_stime, text


def engine_comparison(*, preset: str = 'clutch_a', rpm: float = 1800.0,
                      progress=print) -> dict:
    """Return, per engine, the node at real_time_factor 1 recording: CPU and lateness.

    CPU seconds per simulated second count the node and its bag writer together (the
    difference of a short and a long run); the chunk lateness (median and 99th
    percentile of the recent 1 ms chunks) and the missed deadlines are the long run's.
    """
    report = {}
    short_s, long_s = ENGINE_RUNS_S
    with tempfile.TemporaryDirectory() as tmp:
        for engine in ('exact', 'dopri5'):
            cpu, text = {}, ''
            for duration in ENGINE_RUNS_S:
                params = {'preset': preset, 'engine_rpm': rpm, 'duration_s': duration,
                          'real_time_factor': 1.0, 'engine': engine,
                          'record_path': f'{tmp}/{engine}_{duration:g}'}
                cpu[duration], text = _cpu_run(params)
            summary = _SUMMARY.search(text)
            late = _LATENESS.search(text)
            entry = {'cpu_s_per_simulated_s': (cpu[long_s] - cpu[short_s]) / (long_s - short_s),
                     'real_time_factor': float(summary.group(3)) if summary else None,
                     'missed_deadlines': int(summary.group(4)) if summary else None,
                     'lateness_median_ms': float(late.group(1)) if late else None,
                     'lateness_p99_ms': float(late.group(2)) if late else None}
            report[engine] = entry
            progress(f'engine {engine:6s} at real-time factor 1, recording: node + writer '
                     f"{entry['cpu_s_per_simulated_s']:.3f} CPU s per simulated s, chunk "
                     f"lateness median {entry['lateness_median_ms']} ms, p99 "
                     f"{entry['lateness_p99_ms']} ms, missed deadlines "
                     f"{entry['missed_deadlines']}")
    return report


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
    report['engines'] = engine_comparison(preset=preset, rpm=rpm, progress=progress)
    return report
