"""In-process tests of SimNode with its own rclpy Context (tier 2)."""

import math

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray
import yaml

from rattle_sim.model.presets import PRESET_NAMES
from rattle_sim.ros.node import PARAMETERS, SimNode
from ros_harness import next_domain_id, ROOT

pytestmark = pytest.mark.ros


@pytest.fixture
def node():
    """Yield a SimNode (clutch_c) in a private context, paused far in the future."""
    context = Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    sim = SimNode(context=context, parameter_overrides=[
        Parameter('preset', value='clutch_c'), Parameter('real_time_factor', value=1.0)])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    try:
        yield sim
    finally:
        executor.shutdown()
        sim.destroy_node()
        rclpy.try_shutdown(context=context)


def test_parameter_callback_refuses_out_of_range_and_nan_values(node):
    """The on-set callback keeps the old value and says why it refused."""
    for name, value in (('throttle', 1.5), ('throttle', float('nan')),
                        ('real_time_factor', -1.0), ('record_rate_hz', 33333.0)):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, (name, value)
        assert result.reason
    assert node.get_parameter('throttle').value == 1.0
    assert node.set_parameters([Parameter('throttle', value=0.25)])[0].successful
    assert node.sim.inputs.throttle == 0.25


def test_read_only_parameters_cannot_change_at_runtime(node):
    """The preset is fixed once the node runs."""
    result = node.set_parameters([Parameter('preset', value='clutch_a')])[0]
    assert not result.successful
    assert node.sim.preset.name == 'clutch_c'


@pytest.mark.parametrize('value', [float('nan'), float('inf'), -0.1, 1.01])
def test_bad_throttle_messages_keep_the_last_good_input(node, value):
    """A NaN, inf or out-of-range throttle is rejected; the input stays as it was."""
    node._on_throttle(Float64(data=0.4))
    node._on_throttle(Float64(data=value))
    assert node.sim.inputs.throttle == 0.4


@pytest.mark.parametrize('data', [[1.0, 2.0], [float('nan')], [100.0, -5.0, 0.0]])
def test_bad_torque_profiles_are_rejected(node, data):
    """Wrong length, NaN or a negative amplitude leave the WOT profile untouched."""
    node._on_torque_profile(Float64MultiArray(data=data))
    assert node.sim.inputs.wot_override is None


def test_a_torque_profile_overrides_wot_and_an_empty_one_restores_it(node):
    """[T_M, T_1, phi_1] replaces the WOT table live; [] goes back to Table 2."""
    node._on_torque_profile(Float64MultiArray(data=[100.0, 50.0, 0.5]))
    profile = node.sim.profile()
    assert profile.mean == 100.0 and profile.amplitudes == (50.0,) and profile.phases == (0.5,)
    node._on_torque_profile(Float64MultiArray(data=[]))
    assert node.sim.profile().mean == pytest.approx(168.9)


def test_engine_speed_outside_the_tables_is_clamped(node):
    """A speed beyond the tables is clamped to them; NaN is rejected."""
    node._on_engine_speed(Float64(data=5000.0))
    assert node.sim.inputs.rpm == 3000.0
    node._on_engine_speed(Float64(data=float('nan')))
    assert node.sim.inputs.rpm == 3000.0
    node._on_engine_speed(Float64(data=2400.0))
    assert node.sim.inputs.rpm == 2400.0
    assert node.sim.firing_hz == pytest.approx(80.0)


def test_half_throttle_blends_the_wot_and_coast_phasors(node):
    """Throttle 0.5 gives the mean of the WOT and coast profiles, phasor by phasor."""
    sim = node.sim
    wot = sim.engine.wot_profile(1800.0)
    coast = sim.engine.coast_profile(1800.0)
    sim.set_throttle(0.5)
    sim._update_load(1e-3)
    mixed = sim.profile()
    assert mixed.mean == pytest.approx(0.5 * (wot.mean + coast.mean))
    n = min(wot.n_harmonics, coast.n_harmonics)
    for i in range(n):
        expected = 0.5 * (wot.phasors[i] + coast.phasors[i])
        assert abs(mixed.phasors[i] - expected) < 1e-9 * max(1.0, abs(expected))
    assert sim.condition == 'mixed'
    assert not math.isnan(mixed.mean)


@pytest.mark.parametrize('path', sorted((ROOT / 'config').glob('*.yaml')), ids=lambda p: p.name)
def test_config_files_declare_only_known_parameters_in_ros_form(path):
    """Each config file is a /rattle_sim ros__parameters file of declared parameters."""
    data = yaml.safe_load(path.read_text())
    params = data['/rattle_sim']['ros__parameters']
    assert params['preset'] == path.stem
    assert set(params) <= set(PARAMETERS)
    for name, value in params.items():
        assert type(value) is type(PARAMETERS[name][0]), name


def test_every_preset_has_a_config_file():
    """config/ holds one parameter file per shipped preset."""
    assert {p.stem for p in (ROOT / 'config').glob('*.yaml')} == set(PRESET_NAMES)
