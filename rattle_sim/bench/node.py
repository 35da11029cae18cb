"""``rattle-sim bench --node``: the node as a user runs it, case by case, with its targets.

Every case runs the installed ``sim_node`` (or another executable, to compare two
installs side by side) in a subprocess on a private ROS domain, discovery on
localhost, and reads the node's own end-of-run summary line: the achieved
real-time factor, the chunk lateness (median, 99th percentile, the share of late
chunks), how often it fell behind ``max_catch_up_s``, and the input counts.

CPU is read from ``/proc`` while the node runs: each thread's CPU time between two
samples taken in its steady state (start-up excluded), per simulated second, and
the bag writer's (a child process) the same way.  The node's threads are told
apart by their names (``rattle_loop`` integrates and publishes; the main thread
serves the executor; DDS and the recorder's threads are the rest).

Cases (see :data:`TARGETS` for what each must reach):

* ``real_time``: real time, no recording; ``real_time_recording``: the analysis
  profile; ``real_time_subscribed``: real time with a subscriber (raw, reliable) on the
  three state topics, as a monitor or a controller would be (no target: what a matched
  reader adds to each message);
* ``free_running`` and ``free_running_recording``: ``real_time_factor`` 0;
* ``throttle_1khz`` and ``throttle_10khz``: a controller's ``/throttle`` stream,
  alternating 0 and 1, for :data:`STREAM_S` seconds; sent = received + lost is
  checked against the bench's own count;
* ``throttle_1khz_sweep``: at 1 kHz, the throttle swinging 0 -> 1 -> 0 once a second
  (a new value in every message, so that every chunk takes a new load);
* ``profile_1000``: a 1000-harmonic ``engine_torque_profile`` at real time;
* ``start_up``: the first ``JointState`` that a subscriber waiting before the
  start receives (warm JIT cache), and the simulated time it carries;
* ``engines``: the recording case with each engine.
"""

from dataclasses import dataclass
import math
import os
from pathlib import Path
import re
import statistics
import subprocess
import tempfile
import time
from typing import Callable, Optional

from rattle_sim.bench.node_loop import loop_pieces, PIECES
from rattle_sim.errors import NodeError, RattleSimError
from rattle_sim.ros import domains
from rattle_sim.ros import topics as tp
from rattle_sim.ros.session import ros_environment, Session, sim_node_command

__all__ = ['CASES', 'NodeRun', 'run_node_bench', 'TARGETS']

#: Simulated seconds of the real-time cases (the CPU window leaves out the first 2 s).
REAL_TIME_S = 14.0
#: Simulated seconds of the free-running cases.
FREE_RUNNING_S = 60.0
#: Wall seconds of an input stream.
STREAM_S = 60.0
#: Harmonics of the large profile (the most a profile may have).
PROFILE_HARMONICS = 1000
#: Seconds of the CPU window left out after the first state is published, and at the end.
SETTLE_S, TAIL_S = 1.0, 1.0
#: Repeats of the start-up case.
START_UP_REPEATS = 5

#: Steps of 1 ms in the lock-step case, and repeats of its 1 s step.
LOCKSTEP_STEPS, LONG_STEPS = 2000, 3

#: Every case, in the order they run.
CASES = ('start_up', 'real_time', 'real_time_subscribed', 'real_time_1ms_loop',
         'real_time_recording', 'loop_pieces',
         'free_running', 'free_running_recording', 'throttle_1khz', 'throttle_1khz_sweep',
         'throttle_10khz', 'profile_1000', 'lockstep', 'engines')

#: ``case: (figure, comparison, target, description)``.
TARGETS = {
    'real_time': ('node_cpu_s_per_s', '<=', 0.10, 'CPU s per simulated s, node process'),
    'real_time_recording': ('total_cpu_s_per_s', '<=', 0.20,
                            'CPU s per simulated s, node + writer'),
    'free_running': ('real_time_factor', '>=', 40.0, 'real-time factor, no recording'),
    'throttle_1khz': ('real_time_factor', '>=', 0.999, 'real-time factor'),
    'throttle_1khz_sweep': ('lateness_p99_ms', '<=', 2.0, 'p99 chunk lateness [ms]'),
    'throttle_10khz': ('real_time_factor', '>=', 0.99, 'real-time factor'),
    'profile_1000': ('late_chunks_percent', '<=', 1.0, 'late chunks [%]'),
    'start_up': ('first_received_s_max', '<=', 1.5,
                 's from process start to the first message received'),
    'lockstep': ('steps_per_s', '>=', 500.0, '~/step calls of 1 ms per second'),
    'lockstep_1s': ('real_time_factor', '>=', 30.0, 'real-time factor of one 1 s ~/step'),
}

_SUMMARY = re.compile(r'simulated ([\d.]+) s(?: in \d+ runs)? in ([\d.]+) s wall \(real-time '
                      r'factor ([\d.]+)\), missed deadlines (\d+)')
_LATENESS = re.compile(r'chunk lateness median ([\d.]+) ms, p99 ([\d.]+) ms(?:, late chunks '
                       r'([\d.]+) %, fell behind (\d+) times \(([\d.]+) s\))?')
_INPUTS = re.compile(r'(\w+) (\d+) received, (\w+) lost, (\d+) rejected')
_FIRST = re.compile(r'first state published ([\d.]+) s after the process started')
_TICKS = os.sysconf('SC_CLK_TCK')


def _threads(pid: int) -> dict:
    """Return ``{tid: (name, CPU s)}`` of a process's threads (empty once it is gone)."""
    threads = {}
    try:
        tids = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return threads
    for tid in tids:
        try:
            with open(f'/proc/{pid}/task/{tid}/stat') as stat:
                text = stat.read()
        except OSError:
            continue
        name = text[text.index('(') + 1:text.rindex(')')]
        fields = text.rsplit(')', 1)[1].split()
        threads[int(tid)] = (name, (int(fields[11]) + int(fields[12])) / _TICKS)
    return threads


def _children(pid: int) -> list:
    try:
        with open(f'/proc/{pid}/task/{pid}/children') as children:
            return [int(c) for c in children.read().split()]
    except OSError:
        return []


def _sample(pid: int) -> dict:
    """Return the CPU seconds of the node's thread groups and of its child processes."""
    groups = {}
    for tid, (name, cpu) in _threads(pid).items():
        group = 'main (executor)' if tid == pid else name if name.startswith('rattle') \
            else 'other threads (DDS, recorder)'
        groups[group] = groups.get(group, 0.0) + cpu
    for child in _children(pid):
        groups['writer process'] = groups.get('writer process', 0.0) + sum(
            cpu for _, cpu in _threads(child).values())
    return groups


@dataclass
class NodeRun:
    """What one run of the node showed: its summary figures and its CPU per thread group.

    :param log: everything it printed
    :param figures: the summary's figures (real-time factor, lateness, inputs, ...)
    :param cpu: ``{thread group: CPU s per simulated s}`` over the steady window
    """

    log: str
    figures: dict
    cpu: dict


def _parse(log: str) -> dict:
    figures = {}
    summary = _SUMMARY.search(log)
    if summary:
        figures.update(simulated_s=float(summary.group(1)), wall_s=float(summary.group(2)),
                       real_time_factor=float(summary.group(3)),
                       missed_deadlines=int(summary.group(4)))
    late = _LATENESS.search(log)
    if late:
        figures.update(lateness_median_ms=float(late.group(1)),
                       lateness_p99_ms=float(late.group(2)))
        if late.group(3) is not None:
            figures.update(late_chunks_percent=float(late.group(3)),
                           fell_behind=int(late.group(4)), fell_behind_s=float(late.group(5)))
    tail = log[log.rfind('simulated '):]
    for name, received, lost, rejected in _INPUTS.findall(tail):
        figures[f'{name}_received'] = int(received)
        figures[f'{name}_lost'] = int(lost) if lost.isdigit() else None
        figures[f'{name}_rejected'] = int(rejected)
    first = _FIRST.search(log)
    if first:
        figures['first_state_published_s'] = float(first.group(1))
    return figures


def _wait_for_first_state(proc: subprocess.Popen, log_path: str,
                          timeout: float = 300.0) -> float:
    """Wait until the node has published its first state (or exited); return when."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        with open(log_path, 'rb') as log:
            if b'first state published' in log.read():
                break
        time.sleep(0.02)
    return time.monotonic()


def run_node(params: dict, *, executable: Optional[str] = None, domain: Optional[int] = None,
             during: Optional[Callable[[int], None]] = None) -> NodeRun:
    """Run the node to its ``duration_s``; return its summary figures and CPU per thread group.

    :param params: the node's parameters (``duration_s`` among them)
    :param executable: the ``sim_node`` to run (default: the one of this install)
    :param domain: the ROS domain (default: a private one, see :mod:`rattle_sim.ros.domains`)
    :param during: called with the domain once the node runs (an input stream, say); the
        CPU window is the time it takes, or the steady part of the run without it
    """
    claimed = domains.claim(101, 200) if domain is None else None  # held until the return
    domain = claimed.domain_id if domain is None else domain
    command = sim_node_command(params)
    if executable:
        command[0] = executable
    with tempfile.NamedTemporaryFile() as log:
        proc = subprocess.Popen(command, env=ros_environment(domain), stdout=log,
                                stderr=subprocess.STDOUT)
        running = _wait_for_first_state(proc, log.name)
        time.sleep(SETTLE_S)
        before, t0 = _sample(proc.pid), time.monotonic()
        if during is not None:
            during(domain)
        else:
            rtf = float(params.get('real_time_factor', 1.0))
            span = float(params['duration_s']) / rtf - SETTLE_S - TAIL_S if rtf > 0 else 0.0
            time.sleep(max(span - (time.monotonic() - running), 0.0))
        after, t1 = _sample(proc.pid), time.monotonic()
        proc.wait(timeout=900)
        log.seek(0)
        text = log.read().decode(errors='replace')
    if proc.returncode != 0:
        raise NodeError(f'sim_node failed ({proc.returncode}):\n{text[-3000:]}')
    figures = _parse(text)
    rtf = float(params.get('real_time_factor', 1.0)) and figures.get('real_time_factor', 1.0)
    simulated = (t1 - t0) * rtf  # what the node achieved (it may have fallen behind)
    cpu = {group: (after[group] - before.get(group, 0.0)) / simulated
           for group in after} if simulated > 0 else {}
    return NodeRun(text, figures, cpu)


def _stream(rate_hz: float, duration_s: float, counter: dict, *,
            sweep: bool = False) -> Callable[[int], None]:
    """Return a ``during`` that publishes ``/throttle`` at ``rate_hz``, as a controller would.

    The values alternate 0, 1, 0, ...; with ``sweep`` the throttle swings 0 -> 1 -> 0 once
    a second instead (``0.5 - 0.5 cos(2 pi t)``), so that every message carries a new
    value and every chunk of the node takes a new load.
    """
    def value(k: int, period: float) -> float:
        return 0.5 - 0.5 * math.cos(2.0 * math.pi * k * period) if sweep else float(k % 2)

    def publish(domain: int) -> None:
        from std_msgs.msg import Float64

        session = Session('rattle_bench_controller', domain)
        try:
            publisher = session.node.create_publisher(Float64, 'throttle', 100)
            deadline = time.monotonic() + 30.0
            while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.01)
            period, burst = 1.0 / rate_hz, max(1, int(rate_hz / 1000.0))
            start = time.monotonic()
            sent = 0
            while True:
                due = start + sent * period
                now = time.monotonic()
                if now - start >= duration_s:
                    break
                if due > now:
                    time.sleep(due - now)
                for _ in range(burst):
                    publisher.publish(Float64(data=value(sent, period)))
                    sent += 1
            counter['sent'] = sent
            time.sleep(0.5)  # let the last messages arrive before the node stops
        finally:
            session.close()
    return publish


def _subscriber(duration_s: float, counter: dict) -> Callable[[int], None]:
    """Return a ``during`` that subscribes to the state topics and takes them for a while.

    Raw subscriptions (no deserialisation in the bench), reliable, depth 100
    (:func:`_take_states`); the counts of each topic go to ``counter['received']``.
    """
    def subscribe(domain: int) -> None:
        session = Session('rattle_bench_monitor', domain)
        try:
            received, _ = _take_states(session, 100)
            deadline = time.monotonic() + duration_s
            while time.monotonic() < deadline:
                session.spin_once(0.05)
            counter['received'] = received
        finally:
            session.close()
    return subscribe


def _profile(harmonics: int, duration_s: float) -> Callable[[int], None]:
    """Return a ``during`` that sends one profile of ``harmonics`` harmonics, then waits."""
    def send(domain: int) -> None:
        from std_msgs.msg import Float64MultiArray

        session = Session('rattle_bench_profile', domain)
        try:
            publisher = session.node.create_publisher(Float64MultiArray,
                                                      'engine_torque_profile', 10)
            deadline = time.monotonic() + 30.0
            while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.01)
            amplitudes = [200.0 / k for k in range(1, harmonics + 1)]
            phases = [(0.7 * k) % 6.0 for k in range(1, harmonics + 1)]
            publisher.publish(Float64MultiArray(data=[169.0] + amplitudes + phases))
            time.sleep(duration_s)
        finally:
            session.close()
    return send


def start_up(*, preset: str, executable: Optional[str] = None,
             repeats: int = START_UP_REPEATS) -> dict:
    """Return when a subscriber waiting before the start gets its first ``JointState``.

    Per repeat: the node's own account of its first publication, when the probe
    received its first message (both in seconds after the process start) and the
    simulated time that message carries (the states the probe missed).
    """
    from sensor_msgs.msg import JointState

    published, received, missed = [], [], []
    for _ in range(repeats):
        claimed = domains.claim(101, 200)  # held until the next repeat claims its own
        domain = claimed.domain_id
        session = Session('rattle_bench_probe', domain)
        got = []
        session.node.create_subscription(
            JointState, '/driveline/joint_states',
            lambda m: got.append((time.monotonic(), m.header.stamp.sec +
                                  1e-9 * m.header.stamp.nanosec)), 10)
        session.spin_once(0.1)
        command = sim_node_command({'preset': preset})
        if executable:
            command[0] = executable
        start = time.monotonic()
        proc = subprocess.Popen(command, env=ros_environment(domain), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        while not got and time.monotonic() - start < 120.0:
            session.spin_once(0.005)
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            session.spin_once(0.05)
        proc.send_signal(2)
        out, _ = proc.communicate(timeout=60)
        session.close()
        first = _FIRST.search(out)
        published.append(float(first.group(1)) if first else math.nan)
        received.append(got[0][0] - start if got else math.inf)
        missed.append(got[0][1] if got else math.inf)
    return {'first_published_s': published, 'first_received_s': received,
            'first_received_stamp_s': missed, 'first_received_s_max': max(received)}


def _take_states(session, qos) -> tuple:
    """Subscribe ``session`` to the three state topics (raw, reliable); count their messages.

    Each callback takes every message queued behind the one the executor handed over,
    as :class:`~rattle_sim.ros.handle.SimHandle` does.

    :param session: the bench's ROS session
    :param qos: the subscriptions' QoS (a depth, or a profile)
    :return: ``({topic: messages so far}, {topic: subscription})``, keyed by the last
        part of each topic's name (``joint_states``, ``mesh_accelerations``, ``clock``)
    """
    received, subscriptions = {}, {}
    for topic in tp.PUBLISHED_STATE:
        name, msgtype = topic.name.rsplit('/', 1)[-1], tp.message_class(topic.msgtype)
        received[name] = 0

        def take(_, name=name, msgtype=msgtype) -> None:
            handle, count = subscriptions[name].handle, 1
            with handle:
                while handle.take_message(msgtype, True) is not None:
                    count += 1
            received[name] += count
        subscriptions[name] = session.node.create_subscription(
            msgtype, topic.recorded_name, take, qos, raw=True)
    return received, subscriptions


def lockstep(*, preset: str, rpm: float, executable: Optional[str] = None) -> dict:
    """Return how fast an rclpy client steps the paused node: 1 ms steps, then 1 s steps.

    The client calls ``~/step`` and spins until the reply, one call after the other
    (``spin_once``: rclpy's ``spin_until_future_complete`` adds milliseconds per call).
    Then the 1 s steps once more with the client subscribed to the state topics (no
    target): until the reply, and until the step's last message has arrived.
    """
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_srvs.srv import Trigger

    claimed = domains.claim(101, 200)  # held until the return
    domain = claimed.domain_id
    session = Session('rattle_bench_stepper', domain)
    command = sim_node_command({'preset': preset, 'engine_rpm': rpm, 'start_paused': 'true',
                                'step_s': 0.001})
    if executable:
        command[0] = executable
    proc = subprocess.Popen(command, env=ros_environment(domain), stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT)
    try:
        step = session.node.create_client(Trigger, '/rattle_sim/step')
        parameters = session.node.create_client(SetParameters, '/rattle_sim/set_parameters')
        if not parameters.wait_for_service(timeout_sec=300.0):  # a cold start compiles
            raise NodeError('the node did not start')
        if not step.wait_for_service(timeout_sec=300.0 if executable is None else 60.0):
            if executable is not None:  # another install, from before the services
                return {'skipped': 'the node offers no ~/step'}
            raise NodeError('the node did not offer ~/step')

        def call(client, request):
            future = client.call_async(request)
            while not future.done():
                session.spin_once(0.01)
            return future.result()
        call(step, Trigger.Request())  # the first step loads what it needs
        start = time.perf_counter()
        for _ in range(LOCKSTEP_STEPS):
            reply = call(step, Trigger.Request())
        rate = LOCKSTEP_STEPS / (time.perf_counter() - start)
        call(parameters, SetParameters.Request(parameters=[
            Parameter('step_s', value=1.0).to_parameter_msg()]))
        walls = []
        for _ in range(LONG_STEPS):
            start = time.perf_counter()
            reply = call(step, Trigger.Request())
            walls.append(time.perf_counter() - start)
        figures = {'steps_per_s': rate, 'one_s_step_wall_s': walls,
                   'real_time_factor': 1.0 / statistics.median(walls),
                   'simulated_s': float(reply.message)}
        # the same 1 s step with a subscriber on the state topics, as a test has
        received, subscriptions = _take_states(session, QoSProfile(
            depth=1000, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
        deadline = time.monotonic() + 10.0
        while any(s.get_publisher_count() < 1 for s in subscriptions.values()) and \
                time.monotonic() < deadline:
            session.spin_once(0.05)
        replies, arrivals = [], []
        for _ in range(LONG_STEPS):
            before, start = received['joint_states'], time.perf_counter()
            reply = call(step, Trigger.Request())
            replies.append(time.perf_counter() - start)
            while received['joint_states'] < before + 1000 and \
                    time.perf_counter() - start < 60.0:
                session.spin_once(0.01)
            arrivals.append(time.perf_counter() - start)
        figures.update(subscribed_one_s_step_wall_s=replies,
                       subscribed_all_received_s=arrivals)
        return figures
    finally:
        proc.send_signal(2)
        proc.wait(timeout=60)
        session.close()


def _case(name: str, *, preset: str, rpm: float, executable: Optional[str],
          directory: Path) -> dict:
    base = {'preset': preset, 'engine_rpm': rpm}
    bag = {'record_path': str(directory / f'{name}_{time.monotonic_ns()}')}
    if name == 'start_up':
        return start_up(preset=preset, executable=executable)
    if name == 'lockstep':
        return lockstep(preset=preset, rpm=rpm, executable=executable)
    if name == 'loop_pieces':  # in this process: this install's code only
        return {'skipped': 'measured in-process, for this install only'} if executable else (
            loop_pieces(preset=preset, rpm=rpm))
    if name == 'engines':
        return {engine: _report(run_node({**base, 'engine': engine, 'duration_s': REAL_TIME_S,
                                          'record_path': f'{bag["record_path"]}_{engine}'},
                                         executable=executable))
                for engine in ('exact', 'dopri5')}
    counter, during, params = {}, None, {**base, 'duration_s': REAL_TIME_S}
    if name == 'real_time_recording':
        params.update(bag)
    elif name == 'real_time_subscribed':
        during = _subscriber(REAL_TIME_S - 2.0 * (SETTLE_S + TAIL_S), counter)
    elif name == 'real_time_1ms_loop':  # inputs every millisecond: the CPU this costs
        params['loop_period_s'] = 0.001
    elif name.startswith('free_running'):
        params.update(real_time_factor=0.0, duration_s=FREE_RUNNING_S,
                      **(bag if name.endswith('recording') else {}))
    elif name.startswith('throttle_'):
        rate = 10000.0 if name == 'throttle_10khz' else 1000.0
        params['duration_s'] = STREAM_S + 5.0
        during = _stream(rate, STREAM_S, counter, sweep=name.endswith('sweep'))
    elif name == 'profile_1000':
        params['duration_s'] = 35.0
        during = _profile(PROFILE_HARMONICS, 30.0)
    report = _report(run_node(params, executable=executable, during=during))
    if 'received' in counter:
        report['subscriber_received'] = counter['received']
    if 'sent' in counter:
        report['throttle_sent'] = counter['sent']
        lost = report.get('throttle_lost')
        report['sent_is_received_plus_lost'] = (
            lost is not None and report.get('throttle_received', 0) + lost == counter['sent'])
    return report


def _report(run: NodeRun) -> dict:
    report = dict(run.figures)
    report['cpu_s_per_simulated_s'] = run.cpu
    node = sum(v for k, v in run.cpu.items() if k != 'writer process')
    report['node_cpu_s_per_s'] = node
    report['total_cpu_s_per_s'] = node + run.cpu.get('writer process', 0.0)
    return report


def _verdict(case: str, report: dict) -> Optional[bool]:
    if case == 'lockstep':
        return _verdict('lockstep_1s', report) and _met('lockstep', report)
    return _met(case, report) if case in TARGETS else None


def _met(case: str, report: dict) -> bool:
    figure, comparison, target, _ = TARGETS[case]
    value = report.get(figure)
    if value is None:
        return False
    return value <= target if comparison == '<=' else value >= target


def run_node_bench(*, preset: str = 'clutch_a', rpm: float = 1800.0, cases=CASES,
                   executable: Optional[str] = None, progress=print) -> dict:
    """Run the node bench's cases; return ``{case: figures}`` with each target's verdict.

    :param preset: the preset of every case
    :param rpm: its engine speed [rev/min]
    :param cases: which of :data:`CASES` to run
    :param executable: the ``sim_node`` to benchmark (default: this install's)
    :param progress: called with a line per case
    """
    report = {'preset': preset, 'rpm': rpm, 'executable': executable or 'this install',
              'load_average_start': os.getloadavg(), 'cases': {}}
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            started = time.monotonic()
            try:
                figures = _case(case, preset=preset, rpm=rpm, executable=executable,
                                directory=Path(tmp))
            except RattleSimError as exc:  # the case failed: said, and the next one runs
                figures = {'failed': str(exc)}
            figures['verdict'] = _verdict(case, figures)
            report['cases'][case] = figures
            progress(f'{case}: {format_case(case, figures)} '
                     f'[{time.monotonic() - started:.0f} s]')
    report['load_average_end'] = os.getloadavg()
    return report


def format_case(case: str, figures: dict) -> str:
    """Return a one-line account of a case's figures and its target."""
    if 'failed' in figures:
        return f'failed: {figures["failed"]}'
    if case == 'start_up':
        text = ('first JointState received ' +
                ', '.join(f'{x:.2f}' for x in figures['first_received_s']) +
                ' s after the process start (published ' +
                ', '.join(f'{x:.2f}' for x in figures['first_published_s']) +
                ' s; stamps of the first received ' +
                ', '.join(f'{x:.3f}' for x in figures['first_received_stamp_s']) + ' s)')
    elif case == 'lockstep' and 'skipped' in figures:
        return figures['skipped']
    elif case == 'lockstep':
        walls = ', '.join(f'{w * 1e3:.1f}' for w in figures['one_s_step_wall_s'])
        text = (f'{figures["steps_per_s"]:.0f} steps of 1 ms per second from an rclpy client '
                f'(target >= 500: {"met" if _met("lockstep", figures) else "NOT met"}); one '
                f'step of 1 s in {walls} ms, real-time factor {figures["real_time_factor"]:.1f} '
                f'(target >= 30: {"met" if _met("lockstep_1s", figures) else "NOT met"})')
        if 'subscribed_one_s_step_wall_s' in figures:
            text += ('; subscribed to the state topics: the reply after ' + ', '.join(
                f'{w * 1e3:.1f}' for w in figures['subscribed_one_s_step_wall_s']) +
                ' ms, the last message after ' + ', '.join(
                f'{w * 1e3:.1f}' for w in figures['subscribed_all_received_s']) + ' ms')
        return text
    elif case == 'loop_pieces':
        if 'skipped' in figures:
            return figures['skipped']
        return '; '.join(
            f'{label}: ' + ', '.join(f'{piece} {f[piece]:.1f}' for piece in PIECES) +
            f' = {f["total"]:.1f} us per chunk of {f["periods_per_chunk"]} periods, '
            f'{f["per_simulated_s"]:.3f} CPU s per simulated s'
            for label, f in figures.items() if isinstance(f, dict))
    elif case == 'engines':
        return '; '.join(f'{engine}: node + writer {f["total_cpu_s_per_s"]:.3f} CPU s per s, '
                         f'lateness p99 {f.get("lateness_p99_ms")} ms'
                         for engine, f in figures.items() if isinstance(f, dict))
    else:
        parts = [f'real-time factor {figures.get("real_time_factor")}']
        if figures.get('lateness_p99_ms') is not None:
            parts.append(f'lateness median {figures["lateness_median_ms"]} ms, p99 '
                         f'{figures["lateness_p99_ms"]} ms, late chunks '
                         f'{figures.get("late_chunks_percent")} %, fell behind '
                         f'{figures.get("fell_behind")} times')
        cpu = figures.get('cpu_s_per_simulated_s') or {}
        if cpu:
            parts.append(f'node {figures["node_cpu_s_per_s"]:.3f} CPU s per simulated s (' +
                         ', '.join(f'{k} {v:.3f}' for k, v in sorted(cpu.items())) + ')')
        if 'subscriber_received' in figures:
            parts.append('a subscriber received ' + ', '.join(
                f'{count} {topic}' for topic, count in figures['subscriber_received'].items()))
        if 'throttle_sent' in figures:
            parts.append(f'throttle sent {figures["throttle_sent"]}, received '
                         f'{figures.get("throttle_received")}, lost '
                         f'{figures.get("throttle_lost")}')
        text = '; '.join(parts)
    verdict = figures.get('verdict')
    if verdict is not None:
        figure, comparison, target, what = TARGETS[case]
        text += f' -- target {what} {comparison} {target:g}: {"met" if verdict else "NOT met"}'
    return text


def page_lines(report: dict, baseline: Optional[dict] = None) -> list:
    """Return the Markdown body of the node bench's dated page.

    :param report: :func:`run_node_bench`'s report
    :param baseline: the same report of another install, shown beside it
    """
    from rattle_sim.bench.page import markdown_table

    cases = report['cases']
    lines = [f'Preset {report["preset"]} at {report["rpm"]:g} rpm; each case is one run of '
             '`sim_node` (the start-up case: five).', '', '## Targets', '']
    header = ['case', 'figure', 'target', 'measured'] + (['baseline'] if baseline else [])
    rows = []
    for case, (figure, comparison, target, what) in TARGETS.items():
        source = 'lockstep' if case == 'lockstep_1s' else case  # one case, two targets
        if source not in cases:
            continue
        figures = cases[source]
        row = [case, what, f'{comparison} {target:g}',
               f'{_number(figures.get(figure))} ({"met" if _met(case, figures) else "not met"})']
        if baseline:
            row.append(_number((baseline['cases'].get(source) or {}).get(figure)))
        rows.append(row)
    lines += markdown_table(header, rows) + ['', '## Every case', '']
    rows = [[case, format_case(case, figures).replace('|', '/')]
            for case, figures in cases.items()]
    lines += markdown_table(['case', 'figures'], rows)
    for title, source in (('this install', report), ('baseline', baseline)):
        if not source:
            continue
        cpu_cases = [(c, f) for c, f in source['cases'].items()
                     if isinstance(f, dict) and f.get('cpu_s_per_simulated_s')]
        groups = sorted({g for _, f in cpu_cases for g in f['cpu_s_per_simulated_s']})
        where = source['executable']
        lines += ['', '## CPU s per simulated s, by thread (' + (
            title if where == title else f'{title}: {where}') + ')', '']
        lines += markdown_table(['case'] + groups + ['all'], [
            [c] + [f'{f["cpu_s_per_simulated_s"].get(g, 0.0):.3f}' for g in groups] +
            [f'{f["total_cpu_s_per_s"]:.3f}'] for c, f in cpu_cases])
    lines += ['', '## How', '',
              "- CPU: each thread's user + system time from `/proc/<pid>/task/*/stat` at two "
              f'instants, {SETTLE_S:g} s after the first state was published and {TAIL_S:g} s '
              'before the end (or around an input stream), divided by the simulated time '
              "between them; the bag writer is the node's child process.",
              '- Real-time factor, lateness, late chunks, falling behind and input counts: '
              "the node's own summary line at exit.",
              f'- Input streams: `/throttle` alternating 0 and 1 for {STREAM_S:g} s from an '
              'rclpy publisher in the bench process (1 kHz: one message per ms; 10 kHz: ten '
              'per ms); the sweep: 0.5 - 0.5 cos(2 pi t) at 1 kHz, a new value in every '
              'message.',
              f'- Large profile: one `engine_torque_profile` of {PROFILE_HARMONICS} harmonics '
              '(amplitudes 200/k N m) at real time, 30 s.']
    return lines


def _number(value) -> str:
    if value is None:
        return 'n/a'
    return f'{value:.3g}' if isinstance(value, float) else str(value)
