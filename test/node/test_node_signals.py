"""Signals as a terminal and ``ros2 launch`` send them: to the process group, early, twice.

The harness starts ``sim_node`` in a session of its own, so that a signal to its
process group reaches the node and every process it started (the bag writer),
as Ctrl-C in a terminal or a closed terminal (SIGHUP) does.  A parent that
dies (a killed ``ros2 launch``) stops the node too.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState
import yaml

from rattle_sim.ros.bag_reader import BagReader, is_finalized, read_topic_counts
from rattle_sim.ros.session_end import STOPPED
from ros_harness import executable, next_domain_id, NodeProcess, Probe, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The node's summary of its recording.
RECORDED = re.compile(r'recorded (\d+) messages to (\S+) \((\d+) dropped\)')


def _running(params: dict, **kwargs):
    """Start a node and return it (with its probe closed) once it publishes."""
    domain = next_domain_id()
    probe = Probe(domain)
    states = probe.subscribe('/driveline/joint_states', JointState)
    node = NodeProcess(domain, params, **kwargs)
    try:
        assert probe.spin_until(lambda: len(states) >= 5, 60.0), node.output()
    finally:
        probe.close()
    return node


def _clean_exit(node: NodeProcess, code: int) -> str:
    out = node.output()
    assert code == 0, out
    assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out
    assert 'simulated ' in out, out
    return out


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_to_the_process_group_stops_the_node_cleanly(sig):
    node = _running({'preset': 'clutch_b'})
    out = _clean_exit(node, node.stop(sig, group=True))
    assert f'shutting down ({signal.Signals(sig).name})' in out


def test_a_second_sigint_during_shutdown_is_ignored():
    """Ctrl-C, then one more SIGINT (ros2 launch forwards one) while the node shuts down."""
    node = _running({'preset': 'clutch_c'}, env={'RATTLE_SIM_TEST_DELAYS': 'shutdown=2'})
    node.signal_group(signal.SIGINT)
    assert node.wait_for_output('shutting down (SIGINT)', 30.0), node.output()
    node.signal_group(signal.SIGINT)
    node.signal_group(signal.SIGTERM)  # ros2 launch's escalation
    out = _clean_exit(node, node.wait(60.0))
    assert 'SIGINT during shutdown: ignored' in out
    assert 'SIGTERM during shutdown: ignored' in out


@pytest.mark.parametrize('delay_s', [0.3, 0.8, 1.5])
def test_a_signal_during_start_up_stops_the_node_cleanly(delay_s):
    """A Ctrl-C while the node imports, initialises or compiles is a clean stop.

    (The interpreter's own start, the first 0.1 s or so, comes before any of our code.)
    """
    node = NodeProcess(next_domain_id(), {'preset': 'clutch_c'})
    time.sleep(delay_s)  # deliberately early: the point is to signal during start-up
    code = node.stop(signal.SIGINT, group=True)
    out = node.output()
    assert code == 0, out
    assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out


def _assert_summary_counts_the_bag(out: str, bag: Path) -> None:
    """Check that the node's summary says what the bag holds: every message, none dropped."""
    found = RECORDED.search(out)
    assert found, out
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert int(found.group(1)) == meta['message_count'] == sum(read_topic_counts(bag).values())
    assert found.group(3) == '0', out


@pytest.mark.parametrize('times', [1, 2], ids=['once', 'twice'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP],
                         ids=['SIGINT', 'SIGTERM', 'SIGHUP'])
def test_a_signal_to_the_group_while_recording_finalises_the_bag(tmp_path, sig, times):
    """Ctrl-C, kill of the group or a closed terminal, once or twice: exit 0, a whole bag.

    The second signal comes while the node shuts down (slowed by 1 s); the bag writer, in
    the same process group, survives both.
    """
    bag = tmp_path / 'bag'
    node = _running({'preset': 'clutch_c', 'record_path': str(bag)},
                    env={'RATTLE_SIM_TEST_DELAYS': 'shutdown=1'})
    node.signal_group(sig)
    if times == 2:
        assert node.wait_for_output('shutting down (', 30.0), node.output()
        node.signal_group(sig)
    out = _clean_exit(node, node.wait(60.0))
    assert f'shutting down ({signal.Signals(sig).name})' in out
    if times == 2:
        assert f'{signal.Signals(sig).name} during shutdown: ignored' in out
    status = BagReader(bag).status()
    assert status.complete, status.describe()
    assert (status.session.how, status.session.reason) == (STOPPED, signal.Signals(sig).name)
    assert status.counts['/driveline/joint_states'] >= 5
    _assert_summary_counts_the_bag(out, bag)


_PARENT = """
import subprocess, sys
node = subprocess.Popen(sys.argv[1:])  # as ros2 launch starts it: no shell in between
print(node.pid, flush=True)
node.wait()
"""


def _pid_gone(pid: int, timeout: float) -> bool:
    """Wait until ``pid`` has exited (gone, or a zombie that nobody reaped)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError, IndexError):
            return True
        if state in ('Z', 'X'):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


def _orphaned_node(tmp_path: Path, params: dict) -> tuple:
    """Start sim_node from a parent process, SIGKILL the parent; return (node pid, log, bag)."""
    domain = next_domain_id()
    bag = tmp_path / 'bag'
    log = tmp_path / 'node.log'
    command = [executable('sim_node'), '--ros-args']
    for name, value in {'preset': 'clutch_c', 'record_path': bag, **params}.items():
        command += ['-p', f'{name}:={value}']
    probe = Probe(domain)
    states = probe.subscribe('/driveline/joint_states', JointState)
    with open(log, 'wb') as out:
        parent = subprocess.Popen([sys.executable, '-c', _PARENT] + command,
                                  env=ros_env(domain), stdout=subprocess.PIPE, stderr=out,
                                  start_new_session=True)
    pid = int(parent.stdout.readline())
    try:
        assert probe.spin_until(lambda: len(states) >= 5, 60.0), log.read_text()
    finally:
        probe.close()
    parent.kill()  # SIGKILL: the parent cannot pass anything on
    parent.wait(10)
    return pid, log, bag


def test_the_node_stops_and_finalises_its_bag_when_its_parent_is_killed(tmp_path):
    """A SIGKILLed parent (a killed ros2 launch): the node stops within seconds, bag whole."""
    pid, log, bag = _orphaned_node(tmp_path, {})
    killed = time.monotonic()
    try:
        assert _pid_gone(pid, 10.0), log.read_text()
        took = time.monotonic() - killed
    finally:
        if not _pid_gone(pid, 0.0):
            os.kill(pid, signal.SIGKILL)
    out = log.read_text()
    assert took < 5.0, (took, out)
    assert re.search(r'shutting down \(the parent process \d+ ended\)', out), out
    assert 'Traceback' not in out and 'simulated ' in out, out
    status = BagReader(bag).status()
    assert status.complete, status.describe()
    assert status.session.reason.startswith('the parent process ')
    _assert_summary_counts_the_bag(out, bag)


def test_stop_with_parent_false_lets_the_node_run_on_without_its_parent(tmp_path):
    """With stop_with_parent:=false the orphan runs on until it is stopped itself."""
    pid, log, bag = _orphaned_node(tmp_path, {'stop_with_parent': 'false'})
    try:
        assert not _pid_gone(pid, 2.0), log.read_text()
        os.kill(pid, signal.SIGINT)
        assert _pid_gone(pid, 30.0), log.read_text()
    finally:
        if not _pid_gone(pid, 0.0):
            os.kill(pid, signal.SIGKILL)
    assert 'shutting down (SIGINT)' in log.read_text()
    assert is_finalized(bag)


@pytest.mark.parametrize('delay_s', [0.3, 1.5])
def test_a_signal_during_start_up_while_recording_leaves_no_broken_bag(tmp_path, delay_s):
    """Signalled before the bag exists there is none; after, it is finalised."""
    bag = tmp_path / 'bag'
    node = NodeProcess(next_domain_id(), {'preset': 'clutch_c', 'record_path': str(bag)})
    time.sleep(delay_s)
    code = node.stop(signal.SIGINT, group=True)
    assert code == 0, node.output()
    assert not bag.exists() or is_finalized(bag), node.output()


def test_sigints_until_the_very_end_of_the_process_leave_exit_0(tmp_path):
    """A forwarded SIGINT may come at any moment of the exit, even after the summary line.

    SIGINT goes to the group every 20 ms from the first until the process is gone: none
    may end it by the signal (exit -2) or with a traceback.
    """
    bag = tmp_path / 'bag'
    node = _running({'preset': 'clutch_c', 'record_path': str(bag)})
    deadline = time.monotonic() + 60.0
    while node.proc.poll() is None and time.monotonic() < deadline:
        try:
            node.signal_group(signal.SIGINT)
        except ProcessLookupError:  # the whole group is gone
            break
        time.sleep(0.02)
    _clean_exit(node, node.wait(30.0))
    assert is_finalized(bag)
