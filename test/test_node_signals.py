"""Signals as a terminal and ``ros2 launch`` send them: to the process group, early, twice.

The harness starts ``sim_node`` in a session of its own, so that a signal to its
process group reaches the node and every process it started (the bag writer),
as Ctrl-C in a terminal does.
"""

import signal
import time

import pytest
from sensor_msgs.msg import JointState

from rattle_sim.ros import recording
from rattle_sim.ros.bag_reader import is_finalized, read_topic_counts
from ros_harness import next_domain_id, NodeProcess, Probe

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The bag writer of this tree survives a signal to the process group (issue 11.1).
WRITER_SURVIVES = hasattr(recording, 'WRITER_IGNORES')
needs_writer = pytest.mark.skipif(
    not WRITER_SURVIVES, reason='the bag writer of this tree dies of a SIGINT to the process '
    'group (the recorder side of issue 11.1 is not merged yet)')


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


@needs_writer
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_group_while_recording_finalises_the_bag(tmp_path, sig):
    bag = tmp_path / 'bag'
    node = _running({'preset': 'clutch_c', 'record_path': str(bag)})
    _clean_exit(node, node.stop(sig, group=True))
    assert is_finalized(bag)
    assert read_topic_counts(bag)['/driveline/joint_states'] >= 5


@needs_writer
def test_two_sigints_while_recording_finalise_the_bag(tmp_path):
    bag = tmp_path / 'bag'
    node = _running({'preset': 'clutch_c', 'record_path': str(bag)},
                    env={'RATTLE_SIM_TEST_DELAYS': 'shutdown=1'})
    node.signal_group(signal.SIGINT)
    assert node.wait_for_output('shutting down (SIGINT)', 30.0), node.output()
    node.signal_group(signal.SIGINT)
    _clean_exit(node, node.wait(60.0))
    assert is_finalized(bag)


@needs_writer
@pytest.mark.parametrize('delay_s', [0.3, 1.5])
def test_a_signal_during_start_up_while_recording_leaves_no_broken_bag(tmp_path, delay_s):
    """Signalled before the bag exists there is none; after, it is finalised."""
    bag = tmp_path / 'bag'
    node = NodeProcess(next_domain_id(), {'preset': 'clutch_c', 'record_path': str(bag)})
    time.sleep(delay_s)
    code = node.stop(signal.SIGINT, group=True)
    assert code == 0, node.output()
    assert not bag.exists() or is_finalized(bag), node.output()


@needs_writer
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
