"""In-process tests of SimNode with its own rclpy Context (tier 2)."""

import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64, Float64MultiArray
import yaml

from rattle_sim.errors import ParameterError
from rattle_sim.model.presets import PRESET_NAMES
from rattle_sim.ros import topics
from rattle_sim.ros.node import SimNode, SPECS
from ros_harness import diagnostics_values, next_domain_id, ROOT

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    """Yield an initialised private rclpy context."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def _node(context, **overrides) -> SimNode:
    params = {'preset': 'clutch_c', 'real_time_factor': 0.5, **overrides}
    return SimNode(context=context,
                   parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


@pytest.fixture
def node(context):
    """Yield a running SimNode (clutch_c at half real time) in a private context."""
    sim = _node(context)
    try:
        yield sim
    finally:
        sim.destroy_node()


def _input(node: SimNode, topic, msg, info: dict) -> None:
    """Hand ``msg`` to the node as its integration loop takes it, then sync the parameters."""
    node._apply_input(topic, serialize_message(msg), info)
    node._sync_parameters()


def _eventually(predicate, timeout: float = 10.0) -> bool:
    """Return whether ``predicate()`` holds within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.005)
    return predicate()


def _seq():
    count = iter(range(1, 1_000_000))
    return lambda: {'publication_sequence_number': next(count)}


def test_an_int_for_a_float_parameter_is_taken_at_start_up(context):
    sim = _node(context, engine_rpm=2000, real_time_factor=2)
    try:
        value = sim.get_parameter('engine_rpm')
        assert value.type_ == Parameter.Type.DOUBLE and value.value == 2000.0
        assert sim.sim.inputs.rpm == 2000.0 and sim.pacer.real_time_factor == 2.0
    finally:
        sim.destroy_node()


@pytest.mark.parametrize('name,value,reason', [
    ('real_time_factor', -1.0, 'greater than or equal to 0'),
    ('engine_rpm', 'fast', 'valid number'),
    ('throttle', float('nan'), 'finite'),
    ('record_rate_hz', 33333.0, 'must divide'),
])
def test_a_bad_start_up_value_is_one_parameter_error(context, name, value, reason):
    with pytest.raises(ParameterError) as info:
        _node(context, **{name: value})
    assert info.value.field == name and reason in info.value.reason


def test_run_time_values_are_validated_and_an_int_is_taken_for_a_float(node):
    for name, value in (('throttle', 1.5), ('throttle', float('nan')),
                        ('real_time_factor', -1.0), ('diagnostics_window_cycles', 0)):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and result.reason, (name, value)
    assert node.get_parameter('throttle').value == 1.0
    assert node.set_parameters([Parameter('engine_rpm', value=2400)])[0].successful
    assert node.get_parameter('engine_rpm').type_ == Parameter.Type.DOUBLE
    assert node.sim.inputs.rpm == 2400.0
    assert node.set_parameters([Parameter('max_catch_up_s', value=1)])[0].successful
    assert _eventually(lambda: node.pacer.max_catch_up_s == 1.0)  # from the next chunk on
    assert node.set_parameters([Parameter('diagnostics_window_cycles', value=5)])[0].successful
    assert node.window.cycles == 5 and node.params.diagnostics_window_cycles == 5


def test_read_only_parameters_cannot_change_at_run_time(node):
    for name, value in (('preset', 'clutch_a'), ('engine', 'dopri5'), ('record_path', '/tmp/x')):
        assert not node.set_parameters([Parameter(name, value=value)])[0].successful
    assert node.sim.preset.name == 'clutch_c'


def test_topic_inputs_keep_their_parameters_current(node):
    """After /throttle 0.0 the throttle parameter says 0.0 (a param dump is never stale)."""
    seq = _seq()
    _input(node, topics.THROTTLE, Float64(data=0.0), seq())
    assert node.sim.inputs.throttle == 0.0 and node.get_parameter('throttle').value == 0.0
    _input(node, topics.ENGINE_SPEED, Float64(data=5000.0), seq())  # clamped
    assert node.sim.inputs.rpm == 3000.0 and node.get_parameter('engine_rpm').value == 3000.0


@pytest.mark.parametrize('value', [float('nan'), float('inf'), -0.1, 1.01])
def test_bad_throttle_messages_are_counted_and_keep_the_last_good_input(node, value):
    seq = _seq()
    _input(node, topics.THROTTLE, Float64(data=0.4), seq())
    _input(node, topics.THROTTLE, Float64(data=value), seq())
    assert node.sim.inputs.throttle == 0.4 and node.get_parameter('throttle').value == 0.4
    counter = node.inputs['throttle']
    assert (counter.received, counter.rejected, counter.lost) == (2, 1, 0)


@pytest.mark.parametrize('data', [[1.0, 2.0], [float('nan')], [100.0, -5.0, 0.0]])
def test_bad_torque_profiles_are_rejected(node, data):
    _input(node, topics.ENGINE_TORQUE_PROFILE, Float64MultiArray(data=data), {})
    assert node.sim.inputs.wot_override is None
    assert node.inputs['engine_torque_profile'].rejected == 1


def test_a_torque_profile_overrides_wot_and_an_empty_one_restores_it(node):
    _input(node, topics.ENGINE_TORQUE_PROFILE, Float64MultiArray(data=[100.0, 50.0, 0.5]), {})
    profile = node.sim.profile()
    assert profile.mean == 100.0 and profile.amplitudes == (50.0,) and profile.phases == (0.5,)
    _input(node, topics.ENGINE_TORQUE_PROFILE, Float64MultiArray(data=[]), {})
    assert node.sim.profile().mean == pytest.approx(168.9)


def test_diagnostics_carry_the_input_counts(context, node):
    seq = _seq()
    for value in (0.5, 0.6):
        _input(node, topics.THROTTLE, Float64(data=value), seq())
    seq()  # a message that never arrived
    _input(node, topics.THROTTLE, Float64(data=2.0), seq())
    probe = rclpy.create_node('probe', context=context)
    got = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not got:
            node._publish_diagnostics()
            executor.spin_once(timeout_sec=0.2)
        values = diagnostics_values(got[-1])
        assert (values['throttle_received'], values['throttle_rejected'],
                values['throttle_lost']) == ('3', '1', '1')
        assert values['recording'] == 'off'
        assert got[-1].status[0].name == 'rattle_sim: driveline'
    finally:
        executor.shutdown()
        probe.destroy_node()


class FakeRecorder:
    """A bag recorder whose writer fails when told to (as with a full disk).

    As the real one, it counts what it is handed after the failure as dropped.
    """

    def __init__(self, path) -> None:
        self.path, self.error, self.written, self.dropped = path, None, 0, 0
        self.closed = False
        self.reason = None

    def write(self, topic, msgtype, stamp, payload) -> None:
        assert not self.closed
        if self.error is not None:
            self.dropped += 1
        else:
            self.written += 1

    def write_many(self, messages) -> None:
        for message in messages:
            self.write(*message)

    def write_state(self, stamp, rows, columns) -> None:
        self.write('/driveline/state', None, stamp, rows)

    def flush(self) -> None:
        pass

    def close(self, reason: str = '') -> None:
        self.closed, self.reason = True, reason


def test_a_failed_recording_is_an_error_at_once_and_the_node_goes_on(context, monkeypatch):
    """The documented policy: log at ERROR, /diagnostics at ERROR, publish on, exit code 1."""
    import rattle_sim.ros.recording as recording  # the node imports its recorder from there
    monkeypatch.setattr(recording, 'BagRecorder', FakeRecorder)
    sim = _node(context, record_path='/nowhere/bag', real_time_factor=0.0)
    try:
        recorder = sim.recorder
        deadline = time.monotonic() + 30.0
        while recorder.written < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        recorder.error = 'No space left on device (ENOSPC)'
        sim._tick()
        assert sim.record_error == recorder.error
        written, t = recorder.written, sim.sim.t
        deadline = time.monotonic() + 30.0
        while sim.sim.t < t + 0.05 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sim.sim.t >= t + 0.05  # the simulation goes on
        assert recorder.written <= written + 1  # nothing more is written by a failed writer
        assert recorder.dropped >= 3 * 50  # every later message is counted: 3 per chunk
        status = []
        monkeypatch.setattr(sim.pubs['/diagnostics'], 'publish', status.append)
        sim._publish_diagnostics()
        assert status[0].status[0].level == bytes([2])
        assert diagnostics_values(status[0])['recording_error'] == recorder.error
        assert sim.finish() == 1 and recorder.closed and recorder.reason == 'shutdown'
    finally:
        sim.destroy_node()


def test_finish_returns_zero_and_stops_the_integration(context):
    sim = _node(context)
    assert sim.finish() == 0
    assert sim.runner.wall_end is not None and sim.stop_request.is_set()
    assert sim.finish() == 0  # again: the same code, nothing done twice
    sim.destroy_node()


@pytest.mark.parametrize('path', sorted((ROOT / 'config').glob('*.yaml')), ids=lambda p: p.name)
def test_config_files_declare_only_known_parameters_in_ros_form(path):
    """Each config file is a /**/rattle_sim ros__parameters file (any namespace) of parameters."""
    params = yaml.safe_load(path.read_text())['/**/rattle_sim']['ros__parameters']
    assert params['preset'] == path.stem
    assert set(params) <= set(SPECS)
    for name, value in params.items():
        assert type(value) is type(SPECS[name].default), name


def test_every_preset_has_a_config_file():
    """config/ holds one parameter file per shipped preset."""
    assert {p.stem for p in (ROOT / 'config').glob('*.yaml')} == set(PRESET_NAMES)


class _Queue:
    """A taken input's queue of ``(cdr bytes, info)``, oldest first."""

    def __init__(self, messages) -> None:
        self.messages = list(messages)

    def take_one(self):
        return self.messages.pop(0) if self.messages else None


def test_inputs_apply_in_the_order_received_across_topics(node, monkeypatch):
    """Speed, throttle, speed as received: applied (and recorded) in that order, not by topic."""
    def message(value: float, received_ns: int) -> tuple:
        info = {'received_timestamp': received_ns, 'publication_sequence_number': 1}
        return serialize_message(Float64(data=value)), info
    applied = []
    monkeypatch.setattr(node, '_apply_input',
                        lambda topic, data, info: applied.append((topic.name, info)))
    monkeypatch.setattr(node, '_taken', [
        (topics.THROTTLE, _Queue([message(0.3, 20)])),
        (topics.ENGINE_SPEED, _Queue([message(2000.0, 10), message(2400.0, 30)]))])
    node._take_inputs()
    assert [(name, info['received_timestamp']) for name, info in applied] == [
        ('engine_speed', 10), ('throttle', 20), ('engine_speed', 30)]
