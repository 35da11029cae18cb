"""The simulated world for other packages' topic-level tests: ``sim_node`` in a private domain.

A :class:`SimHandle` starts the installed ``sim_node`` in a process group of its
own on a ROS domain of its own (discovery on localhost), talks to it from an
rclpy node in a private context (spun on a thread of the handle's), and stops it
as a terminal would (SIGINT to the group).  In lock-step (``lockstep=True``, the
default) the node starts paused and advances only in :meth:`SimHandle.step`;
the outputs are then a function of the inputs and the steps alone, whatever the
machine's load.

What a test needs:

* ``step(seconds)``: advance, and return once this handle has received the
  step's last ``JointState`` (so :attr:`joint_states` holds the whole step); a
  lock-step session starts with the initial state at t = 0 received (a reset);
* ``publish('throttle', 0.0)`` (also ``engine_speed``, ``engine_torque_profile``):
  an input, applied from the start of the next step; the handle's participant
  sends it before the step request, and the node takes it before stepping;
* :attr:`joint_states`, :attr:`mesh_accelerations`, :attr:`clock`,
  :attr:`diagnostics`: every message received, and :meth:`latest`;
* :meth:`wait_for` (a predicate with a timeout), :meth:`log` (the node's output);
* :meth:`add_node`: spin a node of the test's (a controller under test) in the
  handle's context, so that its messages share the handle's participant.

A ROS service can lose its first reply while discovery completes (Fast DDS warns that the
client will not receive it): the handle sends a request whose repetition changes nothing
(pause, resume, reset, a parameter) again after :data:`RESEND_S` s without a reply, and
every call fails at once, with the node's log, if the node has exited.

The handle's own participant announces itself every half second (a Fast DDS
profile, unless the environment names one), so that the node, which starts after
it, discovers it within that time instead of the default's up to 3 s.
"""

import atexit
from collections import deque
import contextlib
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Callable, Mapping, Optional, Sequence, Union

from rattle_sim.errors import InputError, NodeError
from rattle_sim.ros import domains

__all__ = ['discovery_profile', 'find_sim_node', 'SimHandle', 'SimNodeError']

#: Fast DDS profile of the handle's participant (package data).
DISCOVERY_PROFILE = Path(__file__).with_name('fast_discovery.xml')

#: Environment variables that name a Fast DDS profile (a user's own is respected).
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

#: Messages kept per topic.
KEEP = 200_000

#: Longest wait for the handle's spinning thread to end at :meth:`SimHandle.stop` [s].
JOIN_TIMEOUT_S = 10.0

#: Wait for a reply before an idempotent request is sent again [s].  A ROS service can lose
#: its first reply: the server answers before its reply writer has discovered the client's
#: reader (Fast DDS then warns "client will not receive response" and drops it).
RESEND_S = 2.0

#: The requests that may be sent twice with the effect of one.
IDEMPOTENT = ('pause', 'resume', 'reset', 'set_parameters')


class SimNodeError(NodeError):
    """The node did not start, did not answer, or ended badly (the message holds its log)."""


def find_sim_node() -> str:
    """Return the ``sim_node`` executable to start.

    ``RATTLE_SIM_NODE`` if set; else the one of a colcon install (the ament index,
    ``lib/rattle_sim/sim_node``); else the one next to this interpreter (a pip or
    venv install); else ``sim_node`` on ``PATH``.

    :raises SimNodeError: if there is none
    """
    given = os.environ.get('RATTLE_SIM_NODE')
    if given:
        return given
    try:
        from ament_index_python.packages import get_package_prefix
        candidate = Path(get_package_prefix('rattle_sim')) / 'lib' / 'rattle_sim' / 'sim_node'
        if candidate.exists():
            return str(candidate)
    except Exception:  # no ament index (a pip install): look elsewhere
        pass
    for candidate in (Path(sys.executable).parent / 'sim_node', shutil.which('sim_node')):
        if candidate and Path(candidate).exists():
            return str(candidate)
    raise SimNodeError('sim_node is not installed (set RATTLE_SIM_NODE to its path)')


@contextlib.contextmanager
def discovery_profile():
    """Give the participants created inside the block the fast-announcing profile."""
    if any(os.environ.get(name) for name in PROFILE_VARIABLES) or \
            os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        yield
        return
    os.environ[PROFILE_VARIABLES[0]] = str(DISCOVERY_PROFILE)
    try:
        yield
    finally:
        os.environ.pop(PROFILE_VARIABLES[0], None)


class SimHandle:
    """``sim_node`` running for a test, and an rclpy node that talks to it.

    Stop it with :meth:`stop` (or use it as ``with SimHandle(...) as sim:``); one that is
    still running when the interpreter exits is stopped then.

    :param preset: the node's preset (a name or a YAML file)
    :param lockstep: start paused; the simulation advances only in :meth:`step`
    :param parameters: more node parameters, ``{name: value}``
    :param params_file: a ``ros__parameters`` file for the node
    :param record: the directory of a new bag to record, or None
    :param domain_id: the ROS domain (default: a private one)
    :param executable: the ``sim_node`` to run (default: :func:`find_sim_node`)
    :param timeout: how long start-up may take [s] (a first start compiles for a minute)
    """

    def __init__(self, preset: str = 'clutch_a', *, lockstep: bool = True,
                 parameters: Optional[Mapping] = None, params_file: Optional[str] = None,
                 record: Union[str, Path, None] = None, domain_id: Optional[int] = None,
                 executable: Optional[str] = None, timeout: float = 300.0) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._domain = domains.claim(100, 199) if domain_id is None else None
        self.domain_id = self._domain.domain_id if domain_id is None else int(domain_id)
        self.lockstep = bool(lockstep)
        self.bag = Path(record) if record else None
        self.t = 0.0
        self._lock = threading.Lock()
        self._step_s = None
        self.context = Context()
        with discovery_profile():
            rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node(f'rattle_sim_test_{os.getpid()}', context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._subscribe()
        self._clients()
        self._spinner = threading.Thread(target=self._spin, name='rattle_sim_test_spin',
                                         daemon=True)
        self._spinner.start()
        self._log_file = tempfile.NamedTemporaryFile(prefix='sim_node_', suffix='.log',
                                                     delete=False)
        self._final_log = None  # the log once stopped (its file is removed then)
        self.process = subprocess.Popen(
            self._command(preset, parameters, params_file, executable),
            env=self._environment(), stdout=self._log_file, stderr=subprocess.STDOUT,
            start_new_session=True)
        atexit.register(self.stop)  # a script that ends without stop() still stops it
        try:
            self._wait_ready(timeout)
            if self.lockstep:  # the initial state, once: a paused node publishes nothing yet
                self.reset()
                self._wait_stamp(0.0, timeout)
        except BaseException:
            self.stop()
            raise

    # start-up -------------------------------------------------------------------------------

    def _command(self, preset, parameters, params_file, executable) -> list:
        command = [executable or find_sim_node(), '--ros-args']
        if params_file:
            command += ['--params-file', str(params_file)]
        values = {'preset': preset, 'start_paused': self.lockstep, **(parameters or {})}
        if self.bag is not None:
            values['record_path'] = str(self.bag)
        for name, value in values.items():
            text = str(value).lower() if isinstance(value, bool) else str(value)
            command += ['-p', f'{name}:={text}']
        return command

    def _environment(self) -> dict:
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                   RCUTILS_LOGGING_BUFFERED_STREAM='0')
        env.pop('ROS_LOCALHOST_ONLY', None)
        return env

    def _subscribe(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, Float64MultiArray

        every = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                           reliability=ReliabilityPolicy.RELIABLE)
        #: Every ``JointState`` received, oldest first.
        self.joint_states = deque(maxlen=KEEP)
        #: Every ``driveline/mesh_accelerations`` message received.
        self.mesh_accelerations = deque(maxlen=KEEP)
        #: Every ``/clock`` message received.
        self.clock = deque(maxlen=KEEP)
        #: Every ``/diagnostics`` message received.
        self.diagnostics = deque(maxlen=KEEP)
        self._subscriptions = {}
        for name, msgtype, topic in (
                ('joint_states', JointState, 'driveline/joint_states'),
                ('mesh_accelerations', Float64MultiArray, 'driveline/mesh_accelerations'),
                ('clock', Clock, '/clock'), ('diagnostics', DiagnosticArray, '/diagnostics')):
            self._subscriptions[name] = self.node.create_subscription(
                msgtype, topic, self._keeper(name), every)
        inputs = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._publishers = {
            'throttle': self.node.create_publisher(Float64, 'throttle', inputs),
            'engine_speed': self.node.create_publisher(Float64, 'engine_speed', inputs),
            'engine_torque_profile': self.node.create_publisher(
                Float64MultiArray, 'engine_torque_profile', inputs)}
        self._stamped = threading.Condition(self._lock)

    def _keeper(self, name: str) -> Callable:
        """Return the callback of topic ``name``: it keeps the message and every one queued.

        The executor hands over one message per turn of its wait set (about a third of a
        millisecond each); a step's burst is taken from the subscription at once instead.
        """
        box = getattr(self, name)

        def keep(msg) -> None:
            subscription = self._subscriptions[name]
            messages = [msg]
            with subscription.handle:
                while (taken := subscription.handle.take_message(subscription.msg_type,
                                                                 False)) is not None:
                    messages.append(taken[0])
            with self._stamped:
                box.extend(messages)
                self._stamped.notify_all()
        return keep

    def _clients(self) -> None:
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger

        self._trigger = {name: self.node.create_client(Trigger, f'/rattle_sim/{name}')
                         for name in ('pause', 'resume', 'step', 'reset')}
        self._set_parameters = self.node.create_client(SetParameters,
                                                       '/rattle_sim/set_parameters')

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass

    def _wait_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise SimNodeError(f'sim_node exited with {self.process.returncode} during '
                                   f'start-up:\n{self.log()}')
            ready = all(c.service_is_ready() for c in self._trigger.values()) and \
                self._set_parameters.service_is_ready() and \
                all(s.get_publisher_count() > 0 for s in self._subscriptions.values()) and \
                all(p.get_subscription_count() > 0 for p in self._publishers.values())
            if ready:
                return
            time.sleep(0.02)
        raise SimNodeError(f'sim_node did not come up within {timeout:g} s:\n{self.log()}')

    # what a test does -----------------------------------------------------------------------

    def _call(self, client, request, timeout: float = 600.0, *, resend: bool = False):
        """Return the reply to ``request``, or raise as soon as the node has exited.

        :param resend: send the request again after every :data:`RESEND_S` s without a
            reply (only for a request whose repetition changes nothing: :data:`IDEMPOTENT`)
        :raises SimNodeError: if no reply came within ``timeout`` [s], or the node exited
        """
        done, replies = threading.Event(), []

        def send() -> None:
            future = client.call_async(request)
            future.add_done_callback(lambda f: (replies.append(f.result()), done.set()))

        send()
        start = sent = time.monotonic()
        while not done.wait(0.1):
            now = time.monotonic()
            if self.process.poll() is not None:
                raise SimNodeError(f'{client.srv_name}: sim_node exited with '
                                   f'{self.process.returncode} before it replied:\n{self.log()}')
            if now - start > timeout:
                raise SimNodeError(f'{client.srv_name}: no reply within {timeout:g} s:\n'
                                   f'{self.log()}')
            if resend and now - sent > RESEND_S:
                send()
                sent = now
        return replies[0]

    def _control(self, name: str) -> float:
        from std_srvs.srv import Trigger

        reply = self._call(self._trigger[name], Trigger.Request(), resend=name in IDEMPOTENT)
        if not reply.success:
            raise SimNodeError(f'~/{name} refused: {reply.message}')
        return float(reply.message)

    def step(self, seconds: float = 0.0, *, timeout: float = 60.0) -> float:
        """Advance the paused simulation by ``seconds`` (whole publish periods; 0 is one).

        Return the simulated time after the step [s], once this handle has received the
        step's last ``JointState``.
        """
        if seconds != self._step_s:
            self.set_parameters(step_s=float(seconds))
            self._step_s = seconds
        t = self._control('step')
        self._wait_stamp(t, timeout)
        self.t = t
        return t

    def pause(self) -> float:
        """Pause the simulation; return the simulated time where it stopped [s]."""
        self.t = self._control('pause')
        return self.t

    def resume(self) -> float:
        """Run the simulation on in real time; return the simulated time [s]."""
        return self._control('resume')

    def reset(self) -> float:
        """Start again at t = 0 from the static point of the current inputs; return 0.0."""
        self.t = self._control('reset')
        return self.t

    def set_parameters(self, **values) -> None:
        """Set node parameters (``step_s=0.01``, ``engine_rpm=2400`` ...).

        :raises SimNodeError: naming the parameter the node refused, and why
        """
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                                    for name, value in values.items()])
        reply = self._call(self._set_parameters, request, resend=True)
        for name, result in zip(values, reply.results):
            if not result.successful:
                raise SimNodeError(f'parameter {name} refused: {result.reason}')

    def publish(self, topic: str, value: Union[float, Sequence[float]]) -> None:
        """Publish an input; in lock-step it applies from the next step.

        :param topic: ``throttle``, ``engine_speed`` (a float) or ``engine_torque_profile``
            (``[T_M, T_1..T_n, phi_1..phi_n]``)
        """
        from std_msgs.msg import Float64, Float64MultiArray

        if topic not in self._publishers:
            raise InputError(f'unknown input {topic!r}; one of {", ".join(self._publishers)}')
        if topic == 'engine_torque_profile':
            msg = Float64MultiArray(data=[float(v) for v in value])
        else:
            msg = Float64(data=float(value))
        self._publishers[topic].publish(msg)

    def latest(self, topic: str = 'joint_states'):
        """Return the newest message of a topic (None before the first).

        :param topic: ``joint_states``, ``mesh_accelerations``, ``clock`` or ``diagnostics``
        """
        with self._lock:
            box = getattr(self, topic)
            return box[-1] if box else None

    def diagnostics_values(self) -> dict:
        """Return the key/values of the newest ``/diagnostics`` status (empty before one)."""
        latest = self.latest('diagnostics')
        return {kv.key: kv.value for kv in latest.status[0].values} if latest else {}

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Return whether ``predicate()`` holds within ``timeout`` seconds.

        Messages arrive meanwhile, on the handle's thread.
        """
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
        return True

    def _wait_stamp(self, t: float, timeout: float) -> None:
        sec, nanosec = int(t), round((t - int(t)) * 1e9)
        target = (sec, nanosec)

        def arrived() -> bool:
            last = self.joint_states[-1].header.stamp if self.joint_states else None
            return last is not None and (last.sec, last.nanosec) >= target
        with self._stamped:
            if not self._stamped.wait_for(arrived, timeout):
                raise SimNodeError(f'the JointState of t = {t:.9f} s did not arrive within '
                                   f'{timeout:g} s:\n{self.log()}')

    def add_node(self, node) -> None:
        """Spin ``node`` (created in :attr:`context`) on the handle's thread."""
        self._executor.add_node(node)

    def log(self) -> str:
        """Return what the node printed so far (all of it, once stopped)."""
        if self._final_log is not None:
            return self._final_log
        with open(self._log_file.name, errors='replace') as log:
            return log.read()

    # the end --------------------------------------------------------------------------------

    def __enter__(self) -> 'SimHandle':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self, timeout: float = 30.0) -> int:
        """Stop the node as a terminal's Ctrl-C does (SIGINT to its group); return its exit code.

        The group is killed if it has not ended within ``timeout`` seconds.
        """
        import rclpy

        atexit.unregister(self.stop)
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGINT)
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(10.0)
            except ProcessLookupError:
                pass
        if self.context.ok():
            self._executor.shutdown()
            # the spinning thread ends before the node and the context go: a thread left
            # in rcl's wait aborts the interpreter at exit ('terminate called ...')
            self._spinner.join(JOIN_TIMEOUT_S)
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
        if self._final_log is None:  # kept in memory: the file goes
            self._final_log = self.log()
            self._log_file.close()
            with contextlib.suppress(OSError):
                os.unlink(self._log_file.name)
        if self._domain is not None:
            self._domain.release()
        return self.process.returncode
