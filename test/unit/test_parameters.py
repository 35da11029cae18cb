"""The node's parameter schema, without ROS: defaults, typing, ranges and the checks."""

import math
import subprocess
import sys

import pytest

from rattle_sim.errors import ParameterError
from rattle_sim.model.schema import DAMPING_RATIO_MAX, WINDOW_CYCLES_MAX, WINDOW_CYCLES_MIN
from rattle_sim.ros.parameters import (
    check_parameters, NodeParameters, PARAMETER_SPECS, validate_parameters)

#: The node's parameters and their types, as docs/reference/parameters.md lists them.
DOCUMENTED = {
    'preset': str, 'engine': str, 'engine_rpm': float, 'throttle': float,
    'throttle_ramp_s': float, 'damping_ratio': float, 'real_time_factor': float,
    'max_catch_up_s': float, 'publish_rate_hz': float, 'loop_period_s': float,
    'duration_s': float, 'diagnostics_window_cycles': int, 'diagnostics_band_hz': float,
    'record_path': str,
    'record_rate_hz': float, 'record_profile': str, 'stop_with_parent': bool,
    'start_paused': bool, 'step_s': float,
}


def _error(values: dict) -> ParameterError:
    with pytest.raises(ParameterError) as info:
        validate_parameters(values)
    assert '\n' not in str(info.value)
    return info.value


def test_specs_list_every_parameter_with_its_type_and_a_description() -> None:
    """PARAMETER_SPECS names each documented parameter once, typed by its default."""
    assert {s.name: s.kind for s in PARAMETER_SPECS} == DOCUMENTED
    assert len(PARAMETER_SPECS) == len(DOCUMENTED)
    for spec in PARAMETER_SPECS:
        assert spec.description and '\n' not in spec.description
        if spec.range is not None:
            lo, hi = spec.range
            assert lo <= spec.default <= hi, spec.name


def test_read_only_flags_and_shared_ranges() -> None:
    """Start-up-only parameters are read-only; ranges shared with the CLI come from the schema."""
    specs = {s.name: s for s in PARAMETER_SPECS}
    assert {n for n, s in specs.items() if s.read_only} == {
        'preset', 'engine', 'damping_ratio', 'diagnostics_band_hz', 'record_path',
        'record_rate_hz', 'record_profile', 'stop_with_parent', 'start_paused', 'loop_period_s'}
    assert specs['damping_ratio'].range == (0.0, DAMPING_RATIO_MAX)
    assert specs['diagnostics_window_cycles'].range == (WINDOW_CYCLES_MIN, WINDOW_CYCLES_MAX)
    assert specs['engine_rpm'].range == (1800.0, 3000.0)


def test_defaults_validate_to_themselves() -> None:
    """An empty mapping gives the defaults, each of its declared type."""
    params = validate_parameters({})
    for spec in PARAMETER_SPECS:
        value = getattr(params, spec.name)
        assert value == spec.default and type(value) is spec.kind


def test_an_int_is_accepted_for_a_float_parameter() -> None:
    """engine_rpm: 2000 is 2000.0 (a float), as ROS params files often write it."""
    params = validate_parameters({'engine_rpm': 2000, 'duration_s': 5})
    assert params.engine_rpm == 2000.0 and type(params.engine_rpm) is float
    assert params.duration_s == 5.0 and type(params.duration_s) is float


@pytest.mark.parametrize('name,value,fragment', [
    ('engine_rpm', 5000.0, 'less than or equal to 3000'),
    ('engine_rpm', True, 'number'),
    ('engine_rpm', '2000', 'number'),
    ('throttle', -0.5, 'greater than or equal to 0'),
    ('throttle', math.nan, 'finite'),
    ('real_time_factor', math.inf, 'finite'),
    ('damping_ratio', 1.5, 'less than or equal to 1'),
    ('diagnostics_window_cycles', 0, 'greater than or equal to 1'),
    ('diagnostics_window_cycles', 2.5, 'integer'),
    ('diagnostics_window_cycles', True, 'integer'),
    ('record_rate_hz', 3000.0, 'must divide the internal sample rate 100000 Hz'),
    ('preset', 'clutch_z', 'unknown; choose one of clutch_a'),
    ('preset', 7, 'string'),
    ('record_path', None, 'string'),
    ('engine_speed', 1800.0, 'unknown parameter'),
])
def test_a_bad_value_names_the_parameter_the_value_and_the_reason(
        name: str, value: object, fragment: str) -> None:
    """Each bad value raises one ParameterError naming the parameter, its value and why."""
    exc = _error({name: value})
    assert exc.field == name
    assert exc.value is value or exc.value == value
    assert fragment in exc.reason
    assert check_parameters({name: value}) == str(exc)


def test_good_values_pass_and_update_a_base_set() -> None:
    """A record rate that divides 100 kHz, a YAML preset path and an update of one parameter."""
    params = validate_parameters({'record_rate_hz': 1000.0, 'preset': 'my/clutch.yaml'})
    assert check_parameters({'record_rate_hz': 25000}) is None
    updated = validate_parameters({'throttle': 0.0}, base=params)
    assert (updated.throttle, updated.preset, updated.record_rate_hz) == (
        0.0, 'my/clutch.yaml', 1000.0)
    assert isinstance(updated, NodeParameters)


def test_the_parameter_schema_imports_without_rclpy() -> None:
    """rattle_sim.ros.parameters loads no rclpy (the node's ROS code does)."""
    code = ('import sys\nimport rattle_sim.ros.parameters\n'
            "assert not [m for m in sys.modules if m.split('.')[0] == 'rclpy']\n")
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr


def test_record_profile_is_one_of_the_recorders_profiles() -> None:
    """record_profile takes analysis or full, the StateRecorder's profiles; others are refused."""
    from rattle_sim.ros.state_recorder import PROFILES
    assert PROFILES == ('analysis', 'full')
    assert validate_parameters({}).record_profile == 'analysis'
    assert validate_parameters({'record_profile': 'full'}).record_profile == 'full'
    error = _error({'record_profile': 'everything'})
    assert error.field == 'record_profile' and 'analysis, full' in error.reason
