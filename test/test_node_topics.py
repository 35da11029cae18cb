"""Topic-level tests of the installed ``sim_node`` executable (subprocess + rclpy probe)."""

import json
import math
import signal

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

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
    """A tip-out on /throttle reverses the mean clutch torque within a few cycles."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    throttle = probe.publisher('/throttle', Float64)
    node = NodeProcess(domain, {'preset': 'clutch_a', 'engine_rpm': 3000.0})
    try:
        assert probe.spin_until(lambda: len(states) >= 200, 30.0), node.output()
        wot = [m.effort[0] for _, m in states[-100:]]
        assert sum(wot) / len(wot) > 0.0
        probe.spin_until(lambda: throttle.get_subscription_count() > 0, 10.0)
        throttle.publish(Float64(data=0.0))
        # Mean clutch torque over the 5 firing cycles (50 ms at 3000 rpm) after 3 cycles.
        probe.spin_until(lambda: len(states) and _stamp(states[-1][1]) > 0, 1.0)
        t_switch = _stamp(states[-1][1])
        assert probe.spin_until(lambda: _stamp(states[-1][1]) > t_switch + 0.08, 30.0)
        window = [m.effort[0] for _, m in states
                  if t_switch + 0.03 < _stamp(m) <= t_switch + 0.08]
        assert window and sum(window) / len(window) < 0.0
        n_diag = len(diags)
        assert probe.spin_until(
            lambda: len(diags) > n_diag and
            diagnostics_values(diags[-1][1])['condition'] == 'coast', 10.0)
    finally:
        node.stop()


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


def _set_parameter(probe, name: str, value: float):
    client = probe.node.create_client(SetParameters, '/rattle_sim/set_parameters')
    assert client.wait_for_service(timeout_sec=10.0)
    request = SetParameters.Request(parameters=[ParameterMsg(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    future = client.call_async(request)
    assert probe.spin_until(future.done, 10.0)
    return future.result().results[0]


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


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_node_with_exit_code_zero(domain, probe, sig):
    """SIGINT and SIGTERM shut the node down cleanly with exit code 0."""
    states = probe.subscribe('/driveline/joint_states', JointState)
    node = NodeProcess(domain, {'preset': 'clutch_b'})
    assert probe.spin_until(lambda: len(states) >= 5, 30.0), node.output()
    assert node.stop(sig) == 0, node.output()
    assert 'simulated' in node.output()
    assert 'Traceback' not in node.output()


def test_help_lists_every_parameter_and_exits():
    """sim_node --help explains the parameters and topics and exits 0 without starting."""
    import subprocess

    from rattle_sim.ros.node import PARAMETERS
    from ros_harness import executable
    result = subprocess.run([executable('sim_node'), '--help'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0
    for name in PARAMETERS:
        assert name in result.stdout
    assert '/driveline/joint_states' in result.stdout and '/throttle' in result.stdout


def test_a_params_file_configures_the_node(domain, probe):
    """--params-file config/dmf.yaml starts the 7-DOF DMF driveline."""
    from std_msgs.msg import String
    from rclpy.qos import DurabilityPolicy, QoSProfile
    box = []
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_subscription(String, '/rattle_sim/description', box.append, latched)
    node = NodeProcess(domain, None, params_file=str(ROOT / 'config' / 'dmf.yaml'))
    try:
        assert probe.spin_until(lambda: box, 30.0), node.output()
        assert json.loads(box[0].data)['preset'] == 'dmf'
    finally:
        assert node.stop() == 0


def test_an_unknown_preset_stops_the_node_with_a_clear_error(domain):
    """A bad preset parameter ends the process with exit code 2 and a message."""
    node = NodeProcess(domain, {'preset': 'no_such_clutch'})
    assert node.wait(30.0) == 2
    assert 'no_such_clutch' in node.output()


def test_a_malformed_params_file_is_a_clear_error(domain, tmp_path):
    """A params file that is not YAML stops the node with code 2 and says why."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/rattle_sim:\n  ros__parameters:\n    preset: [clutch_a\n')
    node = NodeProcess(domain, None, params_file=str(bad))
    assert node.wait(30.0) == 2
    assert "Couldn't parse params file" in node.output()
    assert 'Traceback' not in node.output()


def test_a_malformed_preset_file_is_a_clear_error(domain, tmp_path):
    """A preset file with broken YAML stops the node with code 2, naming file and line."""
    bad = tmp_path / 'mine.yaml'
    bad.write_text('clutch:\n  stiffness_kgfm_per_deg: [0.1, 0.2\n')
    node = NodeProcess(domain, {'preset': str(bad)})
    assert node.wait(30.0) == 2
    assert 'mine.yaml' in node.output() and 'malformed YAML' in node.output()
    assert 'Traceback' not in node.output()
