"""Recording, offline analysis and replay: write-then-read round trips on real bags."""

import json
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
import yaml

from rattle_sim.errors import RecordingError
from rattle_sim.ros.bag_reader import is_finalized, read_state, read_topic_counts
from rattle_sim.ros.recording import BagRecorder, state_batch_cdr, typestore
from rattle_sim.tools.analyze import analyze_bag
from ros_harness import diagnostics_values, executable, next_domain_id, NodeProcess, Probe
from ros_harness import ros_env

RECORDED_TOPICS = {'/driveline/joint_states', '/driveline/mesh_accelerations', '/clock',
                   '/diagnostics', '/driveline/state', '/rattle_sim/description', '/throttle',
                   '/engine_speed', '/engine_torque_profile'}


def test_bag_recorder_round_trip_without_ros(tmp_path):
    """Messages written by BagRecorder read back unchanged, in order (no rclpy)."""
    store = typestore()
    f64 = store.types['std_msgs/msg/Float64']
    bag = tmp_path / 'bag'
    recorder = BagRecorder(bag)
    values = [0.0, 0.25, 1.0]
    for i, v in enumerate(values):
        recorder.write('/throttle', 'std_msgs/msg/Float64', i * 1000,
                       store.serialize_cdr(f64(data=v), 'std_msgs/msg/Float64'))
    rows = np.arange(12.0).reshape(3, 4)
    recorder.write_state(5000, rows, ['t', 'a', 'b', 'c'])
    recorder.close()
    assert is_finalized(bag)
    got, columns = read_state(bag)
    assert columns == ['t', 'a', 'b', 'c'] and np.array_equal(got, rows)
    with AnyReader([bag], default_typestore=store) as reader:
        read = [reader.deserialize(raw, c.msgtype).data
                for c, _, raw in reader.messages() if c.topic == '/throttle']
    assert read == values


def test_bag_recorder_refuses_an_existing_path(tmp_path):
    """An existing path is never overwritten."""
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'keep.txt').write_text('precious')
    with pytest.raises(RecordingError, match='already exists'):
        BagRecorder(tmp_path / 'bag')
    assert (tmp_path / 'bag' / 'keep.txt').read_text() == 'precious'


def test_state_batches_keep_their_column_layout():
    """A state batch carries its row and column layout in the message."""
    store = typestore()
    rows = np.random.default_rng(1).normal(size=(5, 3))
    msg = store.deserialize_cdr(state_batch_cdr(store, rows, ['t', 'x', 'y']),
                                'std_msgs/msg/Float64MultiArray')
    assert [d.label for d in msg.layout.dim] == ['sample', 't,x,y']
    assert np.array_equal(np.asarray(msg.data).reshape(5, 3), rows)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record clutch_a WOT 1800 rpm for 5 s with inputs; return what was sent and seen."""
    domain = next_domain_id()
    bag = tmp_path_factory.mktemp('rec') / 'wot_bag'
    probe = Probe(domain)
    states = probe.subscribe('/driveline/joint_states', JointState)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    node = NodeProcess(domain, {'preset': 'clutch_a', 'engine_rpm': 1800.0, 'duration_s': 5.0,
                                'record_path': str(bag)})
    table = [168.9, 251.5, 106.9, 29.8, 24.2, 18.0, -1.93, -2.58, 2.16, 0.72, -0.09]
    sent = {'/throttle': [1.0, 1.0], '/engine_speed': [1800.0],
            '/engine_torque_profile': [table, []]}  # Table 2 at 1800 rpm, then restore
    try:
        assert probe.spin_until(lambda: len(states) >= 10, 30.0), node.output()
        throttle = probe.publisher('/throttle', Float64)
        speed = probe.publisher('/engine_speed', Float64)
        profile = probe.publisher('/engine_torque_profile', Float64MultiArray)
        probe.spin_until(lambda: throttle.get_subscription_count() > 0 and
                         profile.get_subscription_count() > 0, 10.0)
        for v in sent['/throttle']:
            throttle.publish(Float64(data=v))
        speed.publish(Float64(data=sent['/engine_speed'][0]))
        for data in sent['/engine_torque_profile']:
            profile.publish(Float64MultiArray(data=data))
        probe.spin_until(lambda: node.proc.poll() is not None, 60.0)
        code = node.wait(10.0)
    finally:
        probe.close()
    assert code == 0, node.output()
    return {'bag': bag, 'sent': sent, 'last_diagnostics': diags[-1][1] if diags else None,
            'log': node.output()}


@pytest.mark.ros
@pytest.mark.slow
def test_metadata_is_version_9_with_mcap_storage(recorded):
    """metadata.yaml is rosbag2 version 9, MCAP storage, with every recorded topic."""
    meta = yaml.safe_load((recorded['bag'] / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    topics = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert set(topics) == RECORDED_TOPICS
    assert topics == read_topic_counts(recorded['bag'])
    assert info['message_count'] == sum(topics.values())


@pytest.mark.ros
@pytest.mark.slow
def test_every_recorded_topic_survives_write_then_read(recorded):
    """Every message read with rosbags decodes with rclpy; inputs read back as sent.

    rclpy's own deserializer is the reference: the inputs were serialized by rclpy
    (Fast-CDR pads empty float64 sequences, which rosbags' strict decoder rejects).
    """
    from rclpy.serialization import deserialize_message

    from rattle_sim.ros.replay import message_class
    seen = {}
    with AnyReader([recorded['bag']], default_typestore=typestore()) as reader:
        for connection, _, raw in reader.messages():
            seen.setdefault(connection.topic, []).append(
                deserialize_message(bytes(raw), message_class(connection.msgtype)))
    assert set(seen) == RECORDED_TOPICS
    assert [m.data for m in seen['/throttle']] == recorded['sent']['/throttle']
    assert [m.data for m in seen['/engine_speed']] == recorded['sent']['/engine_speed']
    assert [list(m.data) for m in seen['/engine_torque_profile']] == \
        recorded['sent']['/engine_torque_profile']
    joints = seen['/driveline/joint_states']
    assert list(joints[-1].name)[0] == 'clutch_damper'
    stamps = [j.header.stamp.sec + 1e-9 * j.header.stamp.nanosec for j in joints]
    assert stamps[-1] == pytest.approx(5.0) and np.all(np.diff(stamps) > 0)
    description = json.loads(seen['/rattle_sim/description'][0].data)
    assert description['preset'] == 'clutch_a'


@pytest.mark.ros
@pytest.mark.slow
def test_the_mcap_library_decodes_the_file_as_well(recorded):
    """The mcap reader with its ROS 2 decoder reads the same messages as metadata counts."""
    path = next(recorded['bag'].glob('*.mcap'))
    counts = {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/driveline/joint_states':
                assert len(decoded.name) == 5
    assert counts == read_topic_counts(recorded['bag'])


@pytest.mark.ros
@pytest.mark.slow
def test_offline_pp_equals_the_nodes_own_diagnostics(recorded):
    """The offline analysis of the last window equals the node's last diagnostics (< 1 %)."""
    report = analyze_bag(recorded['bag'])
    (segment,) = report['segments']
    assert segment['condition'] == 'wot'
    values = diagnostics_values(recorded['last_diagnostics'])
    assert float(values['sim_time_s']) == pytest.approx(5.0)
    for pair in ('engaged', 'unloaded'):
        online = float(values[f'{pair}_pp_acceleration_m_s2'])
        assert segment[pair]['pp_acceleration_m_s2'] == pytest.approx(online, rel=0.01)
        assert segment[pair]['impact'] == values[f'{pair}_impact']
    assert segment['unloaded']['impact'] == 'double-sided'


@pytest.mark.ros
@pytest.mark.slow
def test_offline_analysis_agrees_with_rattle_sim_run(recorded):
    """The recorded run's metrics agree with an offline ``rattle-sim run`` within 2 %."""
    from rattle_sim.model.scenario import build_scenario
    from rattle_sim.solve.simulate import simulate, SteadyState
    report = analyze_bag(recorded['bag'], cycles=60)
    (segment,) = report['segments']
    run = simulate(build_scenario('clutch_a', 'wot', 1800.0), duration_s=5.0,
                   steady=SteadyState(cycles=60))
    assert segment['unloaded']['impact'] == run.unloaded.impact
    assert segment['engaged']['pp_acceleration_m_s2'] == pytest.approx(
        run.engaged.pp_acceleration_m_s2, rel=0.02)
    assert segment['unloaded']['pp_acceleration_m_s2'] == pytest.approx(
        run.unloaded.pp_acceleration_m_s2, rel=0.02)


def _record_until(tmp_path, name: str, seconds: int):
    """Start a recording node (clutch_c) and return it once ``seconds`` are simulated."""
    domain = next_domain_id()
    bag = tmp_path / name
    probe = Probe(domain)
    states = probe.subscribe('/driveline/joint_states', JointState)
    node = NodeProcess(domain, {'preset': 'clutch_c', 'record_path': str(bag)})
    try:
        assert probe.spin_until(lambda: len(states) >= 10, 30.0), node.output()
        assert probe.spin_until(lambda: states[-1][1].header.stamp.sec >= seconds, 30.0)
    finally:
        probe.close()
    return node, bag


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_finalises_the_recording(tmp_path, sig):
    """SIGINT and SIGTERM end the node with code 0 and a finalised, complete bag."""
    node, bag = _record_until(tmp_path, f'signalled_{int(sig)}', 1)
    assert node.stop(sig) == 0, node.output()
    assert is_finalized(bag)
    counts = read_topic_counts(bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == sum(counts.values())
    rows, _ = read_state(bag)
    assert rows[-1, 0] >= 1.0
    assert counts['/driveline/joint_states'] >= 1000


@pytest.mark.ros
@pytest.mark.slow
def test_a_bag_is_finalised_when_the_node_is_killed(tmp_path):
    """SIGKILL of the node alone: its writer process notices and finalises the bag."""
    node, bag = _record_until(tmp_path, 'killed_node', 2)
    assert node.stop(signal.SIGKILL) == -signal.SIGKILL
    for _ in range(100):  # the orphaned writer finishes within a flush interval or two
        if is_finalized(bag):
            break
        time.sleep(0.1)
    assert is_finalized(bag)
    rows, _ = read_state(bag)
    assert rows[-1, 0] > 1.0
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == sum(read_topic_counts(bag).values())


@pytest.mark.ros
@pytest.mark.slow
def test_a_bag_is_recovered_after_a_hard_crash(tmp_path):
    """SIGKILL of the node and its writer leaves an MCAP without metadata.yaml that reads."""
    node, bag = _record_until(tmp_path, 'crashed', 2)
    assert node.kill_group() == -signal.SIGKILL
    assert not is_finalized(bag)
    rows, columns = read_state(bag)
    assert rows[-1, 0] > 1.0 and columns[0] == 't'
    assert np.all(np.diff(rows[:, 0]) > 0)
    result = subprocess.run([executable('rattle-analyze'), str(bag), '--json'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report['finalized'] is False
    assert report['segments'][0]['unloaded']['impact'] == 'no-impact'


@pytest.mark.ros
def test_an_existing_record_path_stops_the_node_with_a_clear_error(tmp_path):
    """The node refuses to overwrite a bag and exits with code 2."""
    existing = tmp_path / 'taken'
    existing.mkdir()
    node = NodeProcess(next_domain_id(), {'record_path': str(existing)})
    assert node.wait(30.0) == 2
    assert 'already exists' in node.output()
    assert list(existing.iterdir()) == []


@pytest.mark.ros
@pytest.mark.slow
def test_replay_delivers_every_message_in_order(recorded):
    """A subscriber in another process receives the recorded messages in order, none lost.

    What the protocol guarantees: the replay's publishers and this subscriber are reliable
    with keep-all history, so from the moment they have discovered each other no message
    is dropped on either side, however slowly this process reads.  Messages published
    before that moment (durability volatile: discovery can take over a second on a loaded
    machine) are not delivered.  So what arrives is the recorded sequence from some
    message on, to its end, without a gap.
    """
    with AnyReader([recorded['bag']], default_typestore=typestore()) as reader:
        expected = [reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in
                    reader.messages() if c.topic == '/driveline/joint_states']
    expected = [(t.sec, t.nanosec) for t in expected]
    domain = next_domain_id()
    probe = Probe(domain)
    joints = probe.subscribe('/driveline/joint_states', JointState, keep_all=True)
    throttle = probe.subscribe('/throttle', Float64, keep_all=True)
    replay = subprocess.Popen([executable('rattle-replay'), str(recorded['bag']), '--rate', '2',
                               '--topics', '/driveline/joint_states', '/throttle'],
                              env=ros_env(domain), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        probe.spin_until(lambda: replay.poll() is not None, 60.0)
        probe.spin_for(0.5)
    finally:
        probe.close()
        out = replay.communicate(timeout=30)[0]
    assert replay.returncode == 0, out
    counts = read_topic_counts(recorded['bag'])
    assert f"published {counts['/driveline/joint_states'] + counts['/throttle']} messages" in out
    got = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in joints]
    assert got and got == expected[len(expected) - len(got):], out
    sent = recorded['sent']['/throttle']
    assert [m.data for _, m in throttle] == sent[len(sent) - len(throttle):]
