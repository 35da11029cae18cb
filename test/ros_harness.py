"""Topic-level test harness: the installed node in a subprocess, probed with rclpy.

Every test gets its own ``ROS_DOMAIN_ID`` and discovery stays on localhost, so
tests neither see each other nor send traffic beyond the loopback interface.
Waiting is done by spinning with a deadline, never by bare sleeps.
"""

from collections import deque
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable, Sequence, Union

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from rattle_sim.ros import domains
from rattle_sim.ros.handle import discovery_profile

#: The domains of the latest tests, held so that no other test process takes them.
_held = deque(maxlen=8)

#: Repository root.
ROOT = Path(__file__).resolve().parents[1]


def next_domain_id() -> int:
    """Return a ROS domain id (1..100) that no other process holds, nor recent tests here.

    The claim (:mod:`rattle_sim.ros.domains`) lasts while the next eight are taken: tests
    in one process run one after the other, and tests in other processes (pytest-xdist
    workers, a second run) skip it.
    """
    _held.append(domains.claim(1, 100))
    return _held[-1].domain_id


def ros_env(domain_id: int) -> dict:
    """Return the environment of a ROS process on ``domain_id``, discovery on localhost."""
    env = dict(os.environ)
    env.update({'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'RCUTILS_LOGGING_BUFFERED_STREAM': '0', 'PYTHONUNBUFFERED': '1'})
    env.setdefault('NUMBA_CACHE_DIR', str(ROOT / '.numba_cache'))
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


def executable(name: str) -> str:
    """Return the path of an installed console script (next to this interpreter)."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise FileNotFoundError(f'{name} is not installed next to {sys.executable}')
    return str(path)


class NodeProcess:
    """The ``sim_node`` executable in a subprocess.

    :param domain_id: ROS domain of the process
    :param params: ROS parameters, passed as ``-p name:=value``
    :param command: the console script to run
    :param params_file: a ROS parameter file, passed as ``--params-file``
    :param ros_args: more ROS arguments, e.g. ``['-r', '__ns:=/car1']``
    :param env: more environment variables (e.g. the test-only delays)
    """

    def __init__(self, domain_id: int, params: Union[dict, None] = None,
                 command: str = 'sim_node', params_file: Union[str, None] = None,
                 ros_args: Sequence[str] = (), env: Union[dict, None] = None) -> None:
        args = [executable(command), '--ros-args'] + list(ros_args)
        if params_file:
            args += ['--params-file', params_file]
        for name, value in (params or {}).items():
            args += ['-p', f'{name}:={value}']
        self.log_path = Path(os.environ.get('TMPDIR', '/tmp')) / \
            f'rattle_node_{domain_id}_{os.getpid()}_{time.monotonic_ns()}.log'
        self._log = open(self.log_path, 'wb')
        self.started = time.monotonic()
        # A session of its own, so that kill_group() reaches the node's child processes.
        self.proc = subprocess.Popen(args, env={**ros_env(domain_id), **(env or {})},
                                     stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def output(self) -> str:
        """Return everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def signal_group(self, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` to the node's process group, as a terminal's Ctrl-C does."""
        os.killpg(self.proc.pid, sig)

    def wait_for_output(self, text: str, timeout: float) -> bool:
        """Wait until the node has printed ``text`` (or exited); return whether it did."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            if text in self.output():
                return True
            time.sleep(0.05)
        return text in self.output()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0, *,
             group: bool = False) -> int:
        """Send ``sig`` to the node (to its process group with ``group``); return the exit code.

        A terminal's Ctrl-C signals the group; ``group=False`` reaches the node alone (its
        bag writer survives a SIGKILL then).  The group is SIGKILLed after ``timeout`` s.
        """
        if self.proc.poll() is None:
            if group:
                self.signal_group(sig)
            else:
                self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill_group()
        self._log.close()
        return self.proc.returncode

    def kill_group(self) -> int:
        """SIGKILL the node and every process it started (a hard crash); return its code."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(20.0)
        self._log.close()
        return self.proc.returncode

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself; return its exit code."""
        try:
            return self.proc.wait(timeout)
        finally:
            self._log.close()


class Probe:
    """An rclpy node in its own context that records what it receives.

    :param domain_id: ROS domain to join
    """

    def __init__(self, domain_id: int) -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        with discovery_profile():  # announced every 0.5 s: a node started later finds it soon
            rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(f'probe_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received = {}

    def subscribe(self, topic: str, msg_type, depth: int = 1000, *,
                  keep_all: bool = False) -> list:
        """Record every ``(receive time, message)`` on ``topic``; return the list.

        :param keep_all: reliable keep-all history: nothing a reliable publisher keeps for
            this subscriber is dropped here (for tests that count every message)
        """
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        qos = QoSProfile(depth=depth, history=HistoryPolicy.KEEP_ALL if keep_all else
                         HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
        box = self.received.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic,
                                      lambda m: box.append((time.monotonic(), m)), qos)
        return box

    def publisher(self, topic: str, msg_type, depth: int = 10):
        """Return a publisher on ``topic``."""
        return self.node.create_publisher(msg_type, topic, depth)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``predicate()`` holds or ``timeout`` seconds pass; return it."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` (collecting messages)."""
        self.spin_until(lambda: False, seconds)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def diagnostics_values(array_msg) -> dict:
    """Return the key/values of the first status of a DiagnosticArray."""
    return {kv.key: kv.value for kv in array_msg.status[0].values}


def error_lines(output: str) -> list:
    """Return the non-empty lines of a process's output."""
    return [line for line in output.splitlines() if line.strip()]
