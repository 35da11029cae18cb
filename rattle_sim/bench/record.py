"""``rattle-sim bench --record``: what recording costs, in bytes, CPU and real-time headroom.

Three measurements, each from real runs:

1. **Size and CPU of the node's recordings.**  The installed ``sim_node`` runs
   free (``real_time_factor`` 0) for a short and a long duration, without
   recording and with each profile, :data:`REPEAT` times (medians reported).
   Bytes per simulated second come from the long run's bag; CPU seconds per
   simulated second are the difference between the long and the short run
   (so start-up cancels), for the node (its own rusage, less the writer's) and
   for the writer (which records its CPU time in ``metadata.yaml``).  Dropped
   messages are read from the bag.
2. **The writer's headroom.**  One second of real samples and the node's
   published messages is fed to a recorder as fast as it takes them (the
   producer waits while the writer's queue is long): the sustained simulated
   seconds per wall second is the largest real-time factor at which the
   writer drops nothing.
3. **Streaming analysis and replay at length.**  A long free-running recording
   (:data:`LONG_S`, a 10-minute session by default) is analysed by ``rattle-analyze``
   and replayed by ``rattle-replay`` (at 1000 times its speed, in a ROS domain of its
   own); the peak resident memory of each is reported.
"""

import json
import os
from pathlib import Path
import re
import subprocess
import tempfile
import time

import numpy as np
import yaml

from rattle_sim.bench.peak_memory import run_measuring_peak
from rattle_sim.errors import NodeError
from rattle_sim.ros.domains import claim

__all__ = ['LONG_S', 'page_lines', 'run_record_bench', 'writer_headroom']

#: Simulated seconds of the short and the long node run (their difference gives the rates).
SHORT_S, LONG_RUN_S = 3.0, 13.0

#: Pairs of node runs per profile; the medians are reported.
REPEAT = 3

#: Simulated seconds of the recording whose analysis and replay memory is measured.
LONG_S = 600.0

_FACTOR = re.compile(r'real-time factor ([\d.]+)')


def _node_run(params: dict, domain: int) -> dict:
    """Run ``sim_node`` to its duration; return its CPU time, wall time and log."""
    from rattle_sim.ros.session import ros_environment, sim_node_command

    start = time.monotonic()
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(sim_node_command(params), env=ros_environment(domain),
                                stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # the node, and the writer it waited for
        proc.returncode = os.waitstatus_to_exitcode(status)
        log.seek(0)
        text = log.read().decode(errors='replace')
    if proc.returncode != 0:
        msg = f'sim_node failed ({proc.returncode}):\n{text}'
        raise NodeError(msg)
    factor = _FACTOR.search(text)
    return {'cpu_s': usage.ru_utime + usage.ru_stime, 'wall_s': time.monotonic() - start,
            'real_time_factor': float(factor.group(1)) if factor else None, 'log': text}


def _bag_figures(bag: Path) -> dict:
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    custom = info.get('custom_data') or {}
    return {'bytes': sum(f.stat().st_size for f in bag.iterdir()),
            'writer_cpu_s': float(custom.get('rattle_sim.writer_cpu_s', 'nan')),
            'dropped': int(custom.get('rattle_sim.dropped_messages', 0)),
            'messages': int(info['message_count'])}


def node_recording(*, preset: str, rpm: float, directory: Path, repeat: int = REPEAT,
                   progress=print) -> dict:
    """Return bytes and CPU per simulated second of the node's recordings, per profile.

    Each figure is the median over ``repeat`` pairs of a short and a long run.
    """
    domain = 101 + os.getpid() % 100
    base = {'preset': preset, 'engine_rpm': rpm, 'real_time_factor': 0.0}
    span = LONG_RUN_S - SHORT_S
    rates = {}
    for k in range(repeat):
        for label, extra in (('none', {}), ('analysis', {'record_profile': 'analysis'}),
                             ('full', {'record_profile': 'full'})):
            runs = []
            for duration in (SHORT_S, LONG_RUN_S):
                params = dict(base, duration_s=duration, **extra)
                if extra:
                    params['record_path'] = directory / f'{label}_{duration:g}_{k}'
                run = _node_run(params, domain)
                run.update(_bag_figures(params['record_path']) if extra else
                           {'bytes': 0, 'writer_cpu_s': 0.0, 'dropped': 0})
                runs.append(run)
            short, long = runs
            rates.setdefault(label, []).append({
                'mb_per_s': long['bytes'] / LONG_RUN_S / 1e6,
                'node_cpu_s_per_s': ((long['cpu_s'] - long['writer_cpu_s']) -
                                     (short['cpu_s'] - short['writer_cpu_s'])) / span,
                'writer_cpu_s_per_s': (long['writer_cpu_s'] - short['writer_cpu_s']) / span,
                'real_time_factor': long['real_time_factor'],
                'dropped': short['dropped'] + long['dropped']})
    report = {'short_s': SHORT_S, 'long_s': LONG_RUN_S, 'repeat': repeat}
    for label, entries in rates.items():
        entry = {key: float(np.median([e[key] for e in entries]))
                 for key in ('mb_per_s', 'node_cpu_s_per_s', 'writer_cpu_s_per_s',
                             'real_time_factor')}
        entry['dropped'] = sum(e['dropped'] for e in entries)
        entry['node_cpu_s_per_s_range'] = [min(e['node_cpu_s_per_s'] for e in entries),
                                           max(e['node_cpu_s_per_s'] for e in entries)]
        report[label] = entry
        what = 'no recording' if label == 'none' else f'{label:8s} {entry["mb_per_s"]:6.2f} MB ' \
            'per simulated s;'
        progress(f'node, {what} node {entry["node_cpu_s_per_s"]:.3f} (runs '
                 f'{entry["node_cpu_s_per_s_range"][0]:.3f}-'
                 f'{entry["node_cpu_s_per_s_range"][1]:.3f}), writer '
                 f'{entry["writer_cpu_s_per_s"]:.3f} CPU s per simulated s; free-running '
                 f'real-time factor {entry["real_time_factor"]:.2f}; dropped {entry["dropped"]}')
    return report


def _one_second(preset: str, rpm: float) -> tuple:
    """Return 1 s of chunks (rows) from a live simulation and CDR of the node's messages."""
    from rattle_sim.live.simulation import LiveSimulation
    from rattle_sim.ros.state_recorder import typestore

    sim = LiveSimulation(preset, rpm=rpm)
    store = typestore()
    types = store.types
    names = list(sim.scenario.driveline.coupling_names)
    chunks = []
    while sim.t < 1.0 - 1e-12:
        rows = sim.advance(sim.t + 1e-3)
        stamp = types['builtin_interfaces/msg/Time'](sec=0, nanosec=int(sim.t * 1e9))
        n = len(names)
        joints = types['sensor_msgs/msg/JointState'](
            header=types['std_msgs/msg/Header'](stamp=stamp, frame_id=''), name=names,
            position=sim.stepper.y[:n].copy(), velocity=sim.stepper.y[n:].copy(),
            effort=rows[-1, 1 + 3 * n:].copy())
        accel = types['std_msgs/msg/Float64MultiArray'](
            layout=types['std_msgs/msg/MultiArrayLayout'](dim=[
                types['std_msgs/msg/MultiArrayDimension'](label='engaged_mesh,unloaded_mesh',
                                                          size=2, stride=2)], data_offset=0),
            data=np.zeros(2))
        clock = types['rosgraph_msgs/msg/Clock'](clock=stamp)
        chunks.append((rows, [
            ('/driveline/joint_states', 'sensor_msgs/msg/JointState',
             bytes(store.serialize_cdr(joints, 'sensor_msgs/msg/JointState'))),
            ('/driveline/mesh_accelerations', 'std_msgs/msg/Float64MultiArray',
             bytes(store.serialize_cdr(accel, 'std_msgs/msg/Float64MultiArray'))),
            ('/clock', 'rosgraph_msgs/msg/Clock',
             bytes(store.serialize_cdr(clock, 'rosgraph_msgs/msg/Clock')))]))
    return sim.stepper.layout, chunks, sim.firing_hz


def writer_headroom(*, preset: str = 'clutch_a', rpm: float = 1800.0, seconds: float = 20.0,
                    profile: str = 'analysis', directory: Path) -> dict:
    """Feed ``seconds`` of the node's recording load to a recorder as fast as it takes it.

    :return: the sustained simulated seconds per wall second, the producer's CPU
        seconds per simulated second (what recording adds to the node) and the drops
    """
    from rattle_sim.ros.recording import BagRecorder
    from rattle_sim.ros.state_recorder import StateRecorder

    layout, chunks, firing = _one_second(preset, rpm)
    recorder = BagRecorder(directory / f'headroom_{profile}')
    state = StateRecorder(recorder, layout, profile=profile)
    recorder.wait_ready()
    samples = sum(len(r) for r, _ in chunks)
    wall, cpu = time.monotonic(), time.process_time()
    for loop in range(int(seconds)):
        shift = loop * samples / layout_rate(chunks)
        for rows, messages in chunks:
            shifted = rows.copy()
            shifted[:, 0] += shift
            stamp = int(round(shifted[-1, 0] * 1e9))
            state.add(shifted, 1.0, rpm, firing)
            for topic, msgtype, data in messages:
                recorder.write(topic, msgtype, stamp, data)
            while recorder.backlog() > 20:  # the writer's pace, not the queue's depth
                time.sleep(0.001)
    state.flush()
    recorder.close()
    wall = time.monotonic() - wall
    cpu = time.process_time() - cpu
    return {'profile': profile, 'simulated_s': float(int(seconds)),
            'real_time_factor': int(seconds) / wall,
            'producer_cpu_s_per_s': cpu / int(seconds), 'dropped': recorder.dropped,
            'writer_cpu_s': recorder.writer_cpu_s, 'error': recorder.error}


def layout_rate(chunks: list) -> float:
    """Return the sample rate of the chunks' rows [Hz]."""
    rows = chunks[0][0]
    return 1.0 / (rows[1, 0] - rows[0, 0])


def analysis_memory(*, preset: str, rpm: float, duration_s: float, directory: Path) -> dict:
    """Record ``duration_s`` with the node (free-running), analyse it; return the peak RSS."""
    bag = directory / 'long'
    node = _node_run({'preset': preset, 'engine_rpm': rpm, 'real_time_factor': 0.0,
                      'duration_s': duration_s, 'record_path': bag}, 101 + os.getpid() % 100)
    start = time.monotonic()
    proc, peak_kb = run_measuring_peak('rattle_sim.cli.analyze', [str(bag), '--json'])
    analysed = time.monotonic()
    report = json.loads(proc.stdout or '{}')
    segments = report.get('segments') or [{}]
    with claim(101, 200) as domain_id:
        replay, replay_kb = run_measuring_peak(
            'rattle_sim.cli.replay', [str(bag), '--rate', '1000', '--delay', '0'],
            env={'ROS_DOMAIN_ID': str(domain_id)})
    return {'simulated_s': duration_s, 'bag_mb': _bag_figures(bag)['bytes'] / 1e6,
            'record_real_time_factor': node['real_time_factor'],
            'analyze_exit_code': proc.returncode,
            'analyze_peak_rss_mb': peak_kb / 1024.0,
            'analyze_wall_s': analysed - start,
            'replay_exit_code': replay.returncode,
            'replay_peak_rss_mb': replay_kb / 1024.0,
            'replay_wall_s': time.monotonic() - analysed,
            'unloaded_pp_m_s2': segments[-1].get('unloaded', {}).get('pp_acceleration_m_s2')}


def run_record_bench(*, preset: str = 'clutch_a', rpm: float = 1800.0,
                     long_s: float = LONG_S, progress=print) -> dict:
    """Run the recording benchmark; return its figures (see the module docstring)."""
    with tempfile.TemporaryDirectory(prefix='rattle_record_bench_') as tmp:
        directory = Path(tmp)
        report = {'preset': preset, 'rpm': rpm}
        report['node'] = node_recording(preset=preset, rpm=rpm, directory=directory,
                                        progress=progress)
        report['writer'] = {}
        for profile in ('analysis', 'full'):
            head = writer_headroom(preset=preset, rpm=rpm, profile=profile,
                                   directory=directory)
            report['writer'][profile] = head
            progress(f'writer, {profile:8s}: sustains {head["real_time_factor"]:.1f}x real '
                     f'time with nothing dropped ({head["dropped"]} dropped); the recording '
                     f'costs the node {head["producer_cpu_s_per_s"]:.3f} CPU s per simulated s')
        memory = analysis_memory(preset=preset, rpm=rpm, duration_s=long_s, directory=directory)
        report['analysis'] = memory
        progress(f'rattle-analyze on a {long_s:g}-s recording ({memory["bag_mb"]:.0f} MB): peak '
                 f'RSS {memory["analyze_peak_rss_mb"]:.0f} MB in {memory["analyze_wall_s"]:.1f} '
                 f's (exit code {memory["analyze_exit_code"]}); rattle-replay at rate 1000: '
                 f'peak RSS {memory["replay_peak_rss_mb"]:.0f} MB in '
                 f'{memory["replay_wall_s"]:.1f} s (exit code {memory["replay_exit_code"]})')
    return report


def page_lines(report: dict) -> list:
    """Return the Markdown body of the record bench's dated page.

    :param report: :func:`run_record_bench`'s report
    """
    from rattle_sim.bench.page import markdown_table

    node = report['node']
    lines = [f"Preset {report['preset']} at {report['rpm']:g} rpm. The installed `sim_node` "
             f"runs free (`real_time_factor` 0) for {node['short_s']:g} s and "
             f"{node['long_s']:g} s simulated, without recording and with each profile, "
             f"{node['repeat']} times; each figure is the median, and the spread is the range "
             "of the node's CPU over the repeats. CPU seconds per simulated second are the "
             "difference between the long and the short run (start-up cancels): the node's "
             "own (its rusage less the writer's) and the writer's (which it records in "
             '`metadata.yaml`).', '', "## The node's recordings", '']
    rows = []
    for label in ('none', 'analysis', 'full'):
        entry = node[label]
        lo, hi = entry['node_cpu_s_per_s_range']
        rows.append([label if label != 'none' else 'no recording',
                     '-' if label == 'none' else f"{entry['mb_per_s']:.2f}",
                     f"{entry['node_cpu_s_per_s']:.3f}", f'{lo:.3f}-{hi:.3f}',
                     f"{entry['writer_cpu_s_per_s']:.3f}", f"{entry['real_time_factor']:.2f}",
                     entry['dropped']])
    lines += markdown_table(['profile', 'MB per simulated s', 'node CPU s per simulated s',
                             'node, spread', 'writer CPU s per simulated s',
                             'free-running real-time factor', 'dropped'], rows)
    lines += ['', "## The writer's headroom", '',
              "Real samples and the node's messages fed to a recorder as fast as its writer "
              'takes them: the sustained simulated seconds per wall second is the largest '
              'real-time factor at which it drops nothing (one run per profile).', '']
    rows = [[profile, f"{head['simulated_s']:g}", f"{head['real_time_factor']:.1f}",
             f"{head['producer_cpu_s_per_s']:.3f}", head['dropped']]
            for profile, head in report['writer'].items()]
    lines += markdown_table(['profile', 'simulated s fed', 'sustained real-time factor',
                             "the node's CPU s per simulated s", 'dropped'], rows)
    memory = report['analysis']
    lines += ['', '## Streaming analysis and replay', '',
              f"A {memory['simulated_s']:g}-s free-running recording "
              f"({memory['bag_mb']:.0f} MB), one run each:", '',
              '- `rattle-analyze`: peak resident memory '
              f"{memory['analyze_peak_rss_mb']:.0f} MB in {memory['analyze_wall_s']:.1f} s "
              f"(exit code {memory['analyze_exit_code']});",
              '- `rattle-replay --rate 1000 --delay 0`: peak resident memory '
              f"{memory['replay_peak_rss_mb']:.0f} MB in {memory['replay_wall_s']:.1f} s "
              f"(exit code {memory['replay_exit_code']})."]
    return lines
