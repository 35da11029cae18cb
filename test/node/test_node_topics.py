"""Topic-level tests of the installed ``sim_node`` executable (subprocess + rclpy probe)."""

import json
import math

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, String

from rattle_sim.live.runner import periods_per_chunk
from ros_harness import diagnostics_values, next_domain_id, NodeProcess, Probe, ROOT

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NAMES_SMF = ['clutch_damper', 'input_shaft', 'engaged_mesh', 'unloaded_mesh', 'drive_shaft']


@pytest.fixture
def domain() -> int:
    """Return a fresh ROS domain id for this test."""
    return next_domain_id()


@pytest.fixture
def probe(domain):
    """Yield an rclpy probe on the test's domain."""
    p = Probe(domain)
    yield p
    p.close()


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def test_joint_states_have_documented_names_and_sizes(domain, probe):
    """The JointState carries one entry per coupling, with position, velocity and effort."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    accel = probe.subscribe('/driveline/mesh_accelerations', Float64MultiArray)
    node = NodeProcess(domain, {'preset': 'clutch_a'})
    try:
        assert probe.spin_until(lambda: len(states) >= 20 and len(accel) >= 20, 30.0), \
            node.output()
        msg = states[-1][1]
        assert list(msg.name) == NAMES_SMF
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == len(NAMES_SMF)
        assert all(math.isfinite(v) for v in list(msg.position) + list(msg.effort))
        assert len(accel[-1][1].data) == 2
        stamps = [_stamp(m) for _, m in states]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
    finally:
        assert node.stop() == 0


def test_the_node_joins_the_domain_early_and_leaves_only_itself_in_the_graph(domain, probe):
    """The hidden node that joins before the imports is gone once the node publishes."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    node = NodeProcess(domain, {'preset': 'clutch_c'})
    try:
        assert probe.spin_until(lambda: len(states) >= 5, 30.0), node.output()

        def theirs() -> list:
            return sorted(name for name, _ in probe.node.get_node_names_and_namespaces()
                          if not name.startswith('probe_'))
        assert probe.spin_until(lambda: theirs() == ['rattle_sim'], 5.0), theirs()
    finally:
        assert node.stop() == 0


def test_dmf_joint_states_include_the_dmf_spring(domain, probe):
    """The 7-DOF DMF preset publishes dmf_spring in front of the SMF couplings."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    node = NodeProcess(domain, {'preset': 'dmf'})
    try:
        assert probe.spin_until(lambda: len(states) >= 5, 30.0), node.output()
        assert list(states[-1][1].name) == ['dmf_spring'] + NAMES_SMF
    finally:
        node.stop()


def test_clock_advances_at_the_real_time_factor(domain, probe):
    """/clock advances at about real_time_factor simulated seconds per wall second."""
    clock = probe.subscribe('/clock', Clock)
    node = NodeProcess(domain, {'preset': 'clutch_c', 'real_time_factor': 0.5})
    try:
        assert probe.spin_until(lambda: len(clock) >= 10, 30.0), node.output()
        start = len(clock)
        probe.spin_for(3.0)
        (w0, c0), (w1, c1) = clock[start], clock[-1]
        sim = lambda m: m.clock.sec + 1e-9 * m.clock.nanosec  # noqa: E731
        rate = (sim(c1) - sim(c0)) / (w1 - w0)
        assert rate == pytest.approx(0.5, rel=0.15)
    finally:
        node.stop()


def test_tip_out_makes_the_clutch_torque_negative_and_reports_coast(domain, probe):
    """A tip-out on /throttle reverses the mean clutch torque.

    The node reports coast in /diagnostics at simulated time t_c, so the tip-out applied
    at or before t_c.  The clutch torque then swings about its coast mean at the drive
    shaft mode (about 7 Hz, decaying over a second or so): its mean over 0.27 s (two
    periods) from t_c + 30 ms is negative.  (The first cycles after a tip-out at a known
    time are pinned ROS-free, in test_live.py.)
    """
    states = probe.subscribe('/driveline/joint_states', JointState, keep_all=True)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    throttle = probe.publisher('/throttle', Float64)
    node = NodeProcess(domain, {'preset': 'clutch_a', 'engine_rpm': 3000.0})
    try:
        assert probe.spin_until(lambda: len(states) >= 200, 30.0), node.output()
        wot = [m.effort[0] for _, m in states[-100:]]
        assert sum(wot) / len(wot) > 0.0
        probe.spin_until(lambda: throttle.get_subscription_count() > 0, 10.0)
        throttle.publish(Float64(data=0.0))
        assert probe.spin_until(
            lambda: diags and diagnostics_values(diags[-1][1])['condition'] == 'coast', 20.0)
        t_c = float(diagnostics_values(diags[-1][1])['sim_time_s'])
        assert probe.spin_until(lambda: _stamp(states[-1][1]) > t_c + 0.3, 30.0)
        window = [m.effort[0] for _, m in states if t_c + 0.03 < _stamp(m) <= t_c + 0.3]
        assert window and sum(window) / len(window) < 0.0
    finally:
        node.stop()


def test_a_gearbox_publishes_each_pair_labelled_and_its_diagnostics(domain, probe):
    """five_speed: a JointState entry per coupling, mesh accelerations per pair, labelled."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    accel = probe.subscribe('/driveline/mesh_accelerations', Float64MultiArray)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    node = NodeProcess(domain, {'preset': 'five_speed', 'real_time_factor': 2.0})
    meshes = [f'{p}_mesh' for p in ('first', 'second', 'third', 'fourth', 'fifth')]

    def ready():
        return len(states) >= 5 and len(accel) >= 5 and any(
            float(diagnostics_values(m)['sim_time_s']) > 0.5 for _, m in diags)
    try:
        assert probe.spin_until(ready, 40.0), node.output()
        assert list(states[-1][1].name) == ['clutch_damper', 'input_shaft'] + meshes + [
            'drive_shaft']
        msg = accel[-1][1]
        assert len(msg.data) == 5 and all(math.isfinite(v) for v in msg.data)
        assert msg.layout.dim[0].label == ','.join(meshes)
        values = diagnostics_values(diags[-1][1])
        for pair in ('first', 'second', 'third', 'fourth', 'fifth'):
            assert values[f'{pair}_impact'] in ('no-impact', 'single-sided', 'double-sided')
            assert float(values[f'{pair}_pp_acceleration_m_s2']) > 0.0
    finally:
        assert node.stop() == 0


@pytest.mark.parametrize('preset,expected_level,expected_impact', [
    ('clutch_a', 1, 'double-sided'),
    ('clutch_c', 0, 'no-impact'),
])
def test_diagnostics_report_the_papers_wot_1800_impact_types(domain, probe, preset,
                                                             expected_level, expected_impact):
    """clutch_a rattles double-sided (WARN) at 1800 rpm WOT; clutch_c has no impact (OK)."""
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    node = NodeProcess(domain, {'preset': preset, 'engine_rpm': 1800.0,
                                'real_time_factor': 2.0})

    def settled():
        return any(float(diagnostics_values(m)['sim_time_s']) > 2.0 for _, m in diags)
    try:
        assert probe.spin_until(settled, 40.0), node.output()
        last = diags[-1][1]
        values = diagnostics_values(last)
        assert values['unloaded_impact'] == expected_impact
        assert last.status[0].level == bytes([expected_level])
        assert float(values['unloaded_pp_acceleration_m_s2']) > 0.0
    finally:
        node.stop()


def test_nan_throttle_is_rejected_and_the_node_keeps_publishing(domain, probe):
    """A NaN on /throttle is refused with a warning; the simulation goes on in WOT."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    throttle = probe.publisher('/throttle', Float64)
    node = NodeProcess(domain, {'preset': 'clutch_c'})
    try:
        assert probe.spin_until(lambda: len(states) >= 10, 30.0), node.output()
        probe.spin_until(lambda: throttle.get_subscription_count() > 0, 10.0)
        throttle.publish(Float64(data=float('nan')))
        throttle.publish(Float64(data=7.0))
        count = len(states)
        assert probe.spin_until(lambda: len(states) >= count + 500, 20.0)
        n_diag = len(diags)
        assert probe.spin_until(lambda: len(diags) > n_diag, 5.0)
        assert diagnostics_values(diags[-1][1])['condition'] == 'wot'
        assert probe.spin_until(lambda: 'throttle' in node.output() and
                                'nan' in node.output().lower(), 5.0), node.output()
    finally:
        assert node.stop() == 0


def _call(probe, service, name: str, request):
    client = probe.node.create_client(service, name)
    assert client.wait_for_service(timeout_sec=20.0)
    future = client.call_async(request)
    assert probe.spin_until(future.done, 20.0)
    return future.result()


def _set_parameter(probe, name: str, value, node: str = '/rattle_sim'):
    """Set a parameter as ``ros2 param set`` does: an int as an INTEGER, a float as a DOUBLE."""
    if isinstance(value, int):
        pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
    return _call(probe, SetParameters, f'{node}/set_parameters', request).results[0]


def _get_parameter(probe, name: str, node: str = '/rattle_sim') -> ParameterValue:
    result = _call(probe, GetParameters, f'{node}/get_parameters',
                   GetParameters.Request(names=[name]))
    return result.values[0]


def test_an_invalid_parameter_is_refused_with_a_reason(domain, probe):
    """Out-of-range and NaN parameters are refused; a valid one is accepted."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    node = NodeProcess(domain, {'preset': 'clutch_c'})
    try:
        assert probe.spin_until(lambda: len(states) >= 5, 30.0), node.output()
        refused = _set_parameter(probe, 'throttle', 2.0)
        assert not refused.successful and refused.reason
        nan = _set_parameter(probe, 'real_time_factor', float('nan'))
        assert not nan.successful and nan.reason
        accepted = _set_parameter(probe, 'throttle', 0.5)
        assert accepted.successful
        count = len(states)
        assert probe.spin_until(lambda: len(states) > count + 50, 10.0)
    finally:
        node.stop()


def test_a_params_file_configures_the_node(domain, probe):
    """--params-file config/dmf.yaml starts the 7-DOF DMF driveline."""
    box = []
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_subscription(String, '/rattle_sim/description', box.append, latched)
    node = NodeProcess(domain, None, params_file=str(ROOT / 'config' / 'dmf.yaml'))
    try:
        assert probe.spin_until(lambda: box, 30.0), node.output()
        assert json.loads(box[0].data)['preset'] == 'dmf'
    finally:
        assert node.stop() == 0


def test_an_int_is_taken_for_a_float_and_topics_keep_parameters_current(domain, probe):
    """``-p engine_rpm:=2000`` and ``ros2 param set ... engine_rpm 2400`` are ints: accepted.

    After ``/throttle`` 0.0 the throttle parameter reads 0.0 (issue 11.5).
    """
    states = probe.subscribe('/driveline/joint_states', JointState)
    throttle = probe.publisher('/throttle', Float64)
    node = NodeProcess(domain, {'preset': 'clutch_c', 'engine_rpm': 2000})
    try:
        assert probe.spin_until(lambda: len(states) >= 5, 60.0), node.output()
        start = _get_parameter(probe, 'engine_rpm')
        assert (start.type, start.double_value) == (ParameterType.PARAMETER_DOUBLE, 2000.0)
        assert _set_parameter(probe, 'engine_rpm', 2400).successful
        value = _get_parameter(probe, 'engine_rpm')
        assert (value.type, value.double_value) == (ParameterType.PARAMETER_DOUBLE, 2400.0)
        refused = _set_parameter(probe, 'engine_rpm', 9000)
        assert not refused.successful and 'engine_rpm' in refused.reason
        assert probe.spin_until(lambda: throttle.get_subscription_count() > 0, 20.0)
        throttle.publish(Float64(data=0.0))
        assert probe.spin_until(
            lambda: _get_parameter(probe, 'throttle').double_value == 0.0, 20.0)
    finally:
        assert node.stop() == 0


def _latched(probe, topic: str) -> list:
    box = []
    probe.node.create_subscription(String, topic, box.append, QoSProfile(
        depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return box


def test_two_simulators_in_two_namespaces_keep_their_data_apart(domain, probe):
    """Each namespace gets only its own data; both share /clock, and both say so.

    car2 takes its preset from config/dmf.yaml, whose /**/rattle_sim key matches a node in
    any namespace.
    """
    car1 = probe.subscribe('/car1/driveline/joint_states', JointState)
    car2 = probe.subscribe('/car2/driveline/joint_states', JointState)
    root = probe.subscribe('/driveline/joint_states', JointState)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    described = {ns: _latched(probe, f'/{ns}/rattle_sim/description') for ns in ('car1', 'car2')}
    throttle1 = probe.publisher('/car1/throttle', Float64)
    nodes = [NodeProcess(domain, {'preset': 'clutch_a'}, ros_args=['-r', '__ns:=/car1']),
             NodeProcess(domain, None, params_file=str(ROOT / 'config' / 'dmf.yaml'),
                         ros_args=['-r', '__ns:=/car2'])]

    def last(ns: str) -> dict:
        for _, msg in reversed(diags):
            if msg.status[0].name == f'{ns}/rattle_sim: driveline':
                return diagnostics_values(msg) | {'level': msg.status[0].level,
                                                  'message': msg.status[0].message}
        return {}
    try:
        assert probe.spin_until(lambda: len(car1) >= 20 and len(car2) >= 20 and
                                described['car1'] and described['car2'], 60.0), \
            nodes[0].output() + nodes[1].output()
        assert all(list(m.name) == NAMES_SMF for _, m in car1)
        assert all(list(m.name) == ['dmf_spring'] + NAMES_SMF for _, m in car2)
        assert root == []
        assert json.loads(described['car1'][0].data)['preset'] == 'clutch_a'
        assert json.loads(described['car2'][0].data)['preset'] == 'dmf'
        assert probe.spin_until(lambda: throttle1.get_subscription_count() > 0, 20.0)
        throttle1.publish(Float64(data=0.0))
        assert probe.spin_until(lambda: last('car1').get('condition') == 'coast' and
                                last('car2').get('condition') == 'wot', 30.0)
        # Each node counts /clock's publishers once a second; discovery of the other one can
        # lag behind a loaded machine's first ticks, so wait for the warning, then check it.
        assert probe.spin_until(lambda: all('2 publishers on /clock' in
                                            last(ns).get('message', '')
                                            for ns in ('car1', 'car2')), 30.0), \
            [last(ns).get('message') for ns in ('car1', 'car2')]
        for ns in ('car1', 'car2'):
            assert last(ns)['level'] != bytes([0])
        assert last('car2')['throttle_received'] == '0'
    finally:
        for node in nodes:
            assert node.stop() == 0, node.output()


def test_a_throttle_flood_is_counted_in_diagnostics(domain, probe):
    """Of a burst of messages, diagnostics count what arrived and what was lost, exactly."""
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    throttle = probe.publisher('/throttle', Float64, depth=10)
    node = NodeProcess(domain, {'preset': 'clutch_c'})

    def counts() -> tuple:
        values = diagnostics_values(diags[-1][1]) if diags else {}
        return tuple(int(values.get(f'throttle_{k}', -1))
                     for k in ('received', 'lost', 'rejected'))
    try:
        assert probe.spin_until(lambda: throttle.get_subscription_count() > 0, 60.0), \
            node.output()
        throttle.publish(Float64(data=1.0))  # message 1: the node sees where the count starts
        assert probe.spin_until(lambda: counts()[0] == 1, 30.0), node.output()
        total = 20000
        for i in range(2, total):
            throttle.publish(Float64(data=float('nan') if i % 1000 == 0 else 1.0))
        throttle.publish(Float64(data=0.0))  # the last one: a tip-out
        assert probe.spin_until(lambda: sum(counts()[:2]) == total, 60.0), counts()
        received, lost, rejected = counts()
        assert 0 < received <= total and rejected <= total // 1000
        assert probe.spin_until(lambda: diagnostics_values(diags[-1][1])['condition'] == 'coast',
                                30.0)
    finally:
        assert node.stop() == 0, node.output()


@pytest.mark.parametrize('max_catch_up_s', [0.1, 60.0])
def test_a_slow_loop_drops_behind_instead_of_bursting(domain, probe, max_catch_up_s):
    """An artificially slow loop (3 ms extra per 1 ms chunk) cannot keep real time.

    With max_catch_up_s = 0.1 s the node drops behind and warns: its lateness stays near
    0.1 s.  With 60 s it keeps trying to catch up: its lateness grows with the run.
    """
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    node = NodeProcess(domain, {'preset': 'clutch_c', 'max_catch_up_s': max_catch_up_s,
                                'loop_period_s': 0.001},
                       env={'RATTLE_SIM_TEST_DELAYS': 'chunk=0.003'})

    def latest() -> dict:
        return diagnostics_values(diags[-1][1]) if diags else {}
    try:
        assert probe.spin_until(lambda: latest() and diags[-1][0] - diags[0][0] > 3.0, 60.0), \
            node.output()
        values = latest()
        p99_s = float(values['lateness_p99_ms']) * 1e-3
        if max_catch_up_s < 1.0:
            assert int(values['dropped_behind_count']) > 0
            assert p99_s < max_catch_up_s + 0.5, values
            assert node.wait_for_output('dropped behind instead of catching up', 10.0)
        else:
            assert int(values['dropped_behind_count']) == 0
            assert p99_s > 1.0, values
    finally:
        assert node.stop() == 0, node.output()


def test_the_messages_on_the_wire_are_the_models_samples_at_their_stamps(domain, probe):
    """Each JointState, mesh acceleration and /clock equals the model's, bit for bit.

    The node runs clutch A at real time in chunks of its default loop period (four 1 ms
    periods); the same LiveSimulation advanced chunk by chunk here gives the same samples
    (the engine is deterministic for the same chunk ends), so every message received is
    compared with the model's at its stamp.  (DDS discovery takes up to 3 s: what the probe
    receives starts at some stamp.)
    """
    from rattle_sim.live.simulation import LiveSimulation

    states = probe.subscribe('/driveline/joint_states', JointState, keep_all=True)
    accel = probe.subscribe('/driveline/mesh_accelerations', Float64MultiArray, keep_all=True)
    clock = probe.subscribe('/clock', Clock, keep_all=True)
    node = NodeProcess(domain, {'preset': 'clutch_a', 'duration_s': 4.0})
    try:
        assert node.wait(60.0) == 0, node.output()
        probe.spin_for(0.5)
    finally:
        node.stop()
    assert len(states) > 50 and len(accel) > 50 and len(clock) > 50, node.output()
    sim = LiveSimulation('clutch_a')
    expected = {(0, 0): sim.outputs(None)}
    periods = periods_per_chunk(1e-3, 1.0, 1e-5)  # 1 ms periods of 100 samples a chunk
    for chunk in range(1, 4000 // periods + 1):
        rows = sim.advance(chunk * periods * 100 * 1e-5)
        for j in range(periods):  # the stamp ends the j-th period of the chunk
            k = (chunk - 1) * periods + j + 1
            sec, nanosec = divmod(k * 1_000_000, 1_000_000_000)
            row = len(rows) - 1 - 100 * (periods - 1 - j)
            expected[(sec, nanosec)] = sim.outputs(rows, [row])
    for _, msg in states:
        position, velocity, effort, mesh = expected[_key(msg)]
        assert list(msg.name) == NAMES_SMF
        assert list(msg.position) == list(position[0]) and list(msg.velocity) == list(velocity[0])
        assert list(msg.effort) == list(effort[0])
    # a Python subscriber misses some of 3000 messages a second (keep-last 10 on the node's
    # side): each message received is checked, in order, not that every one arrived
    keys = [_key(m) for _, m in states]
    assert keys == sorted(keys)
    stamp_of = {tuple(expected[key][3][0]): key for key in expected}
    accel_keys = [stamp_of[tuple(m.data)] for _, m in accel]  # KeyError: not the model's
    assert accel_keys == sorted(accel_keys)
    clock_keys = [(m.clock.sec, m.clock.nanosec) for _, m in clock]
    assert clock_keys == sorted(clock_keys) and set(clock_keys) <= set(expected)


def _key(msg) -> tuple:
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)
