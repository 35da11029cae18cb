"""The node's recording-failure policy, on a real full disk (a 3 MB tmpfs).

Documented policy: the first failure is logged at ERROR when it happens and
turns /diagnostics ERROR; the node goes on simulating and publishing without
recording; it exits with code 1.  What was written stays readable.
"""

import subprocess

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from sensor_msgs.msg import JointState

from rattle_sim.ros import recording
from rattle_sim.ros.bag_reader import read_topic_counts
from rattle_sim.ros.parameters import PARAMETER_SPECS
from ros_harness import diagnostics_values, next_domain_id, NodeProcess, Probe

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The recorder of this tree reports a writer's failure while recording (issue 11.2).
LIVE_ERRORS = hasattr(recording, 'WRITER_IGNORES')


@pytest.fixture
def small_disk(tmp_path):
    """Yield a directory on a 3 MB tmpfs (skip where one cannot be mounted)."""
    target = tmp_path / 'disk'
    target.mkdir()
    result = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=3m', 'tmpfs', str(target)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here (needs root): {result.stderr.strip()}')
    try:
        yield target
    finally:
        subprocess.run(['umount', '-l', str(target)], capture_output=True)


@pytest.mark.skipif(not LIVE_ERRORS, reason='the recorder of this tree reports a writer '
                    'failure only at close (the recorder side of issue 11.2 is not merged yet)')
def test_a_full_disk_is_an_error_at_once_and_the_node_goes_on(small_disk):
    bag = small_disk / 'bag'
    domain = next_domain_id()
    probe = Probe(domain)
    states = probe.subscribe('/driveline/joint_states', JointState)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    params = {'preset': 'clutch_a', 'record_path': str(bag), 'real_time_factor': 0.0}
    if any(spec.name == 'record_profile' for spec in PARAMETER_SPECS):
        params['record_profile'] = 'full'  # the largest messages: the disk fills in a second
    node = NodeProcess(domain, params)

    def failed() -> bool:
        return any('recording_error' in diagnostics_values(m) for _, m in diags)
    try:
        assert probe.spin_until(failed, 120.0), node.output()
        array = next(m for _, m in diags if 'recording_error' in diagnostics_values(m))
        assert array.status[0].level == bytes([2])
        assert array.status[0].message.startswith('recording failed: ')
        assert diagnostics_values(array)['recording_error']
        assert '[ERROR]' in node.output() and f'recording to {bag} failed' in node.output()
        assert 'the simulation goes on without it' in node.output()
        count = len(states)
        assert probe.spin_until(lambda: len(states) > count + 100, 30.0)  # it goes on
    finally:
        probe.close()
        code = node.stop()
    assert code == 1, node.output()
    assert read_topic_counts(bag)  # what was written is readable
