"""The node's parameters: one schema of names, defaults, descriptions, bounds and read-only flags.

ROS-free: the node declares its parameters from :func:`parameter_specs` and
validates every value, at start-up and at run time, with
:func:`validate_parameters`, which raises one
:class:`~rattle_sim.errors.ParameterError` naming the parameter, the value and
the reason.  An int is accepted where a float is declared (``-p
engine_rpm:=2000``); booleans and strings are not numbers, and NaN and inf are
refused.
"""

from dataclasses import dataclass
from typing import Annotated, Any, Mapping, Tuple, Union

import annotated_types
import pydantic
from pydantic import BeforeValidator, ConfigDict, Field

from rattle_sim.live.pacing import DEFAULT_MAX_CATCH_UP_S
from rattle_sim.model.presets import PRESET_NAMES
from rattle_sim.solve.engines import DEFAULT_ENGINE, DEFAULT_SAMPLE_RATE_HZ, ENGINE_NAMES
from rattle_sim.validation import validate

__all__ = ['NodeParameters', 'parameter_specs', 'ParameterSpec', 'validate_parameters']


def _number(value: Any) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        msg = f'must be a number, not {type(value).__name__}'
        raise ValueError(msg)
    return float(value)


def _integer(value: Any) -> Any:
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        msg = f'must be an integer, not {type(value).__name__}'
        raise ValueError(msg)
    return value


def _text(value: Any) -> Any:
    if not isinstance(value, str):
        msg = f'must be a string, not {type(value).__name__}'
        raise ValueError(msg)
    return value


Number = Annotated[float, BeforeValidator(_number)]
Integer = Annotated[int, BeforeValidator(_integer)]
Text = Annotated[str, BeforeValidator(_text)]


def _param(default: Any, description: str, *, read_only: bool = False,
           choices: Union[Tuple[str, ...], None] = None, **bounds) -> Any:
    extra = {'read_only': read_only, 'choices': list(choices) if choices else None}
    return Field(default, description=description, json_schema_extra=extra, **bounds)


class NodeParameters(pydantic.BaseModel):
    """The ``rattle_sim`` node's parameters, with their defaults and bounds."""

    model_config = ConfigDict(extra='forbid', frozen=True, allow_inf_nan=False)

    preset: Text = _param(
        'clutch_a', f'driveline preset: {", ".join(PRESET_NAMES)}, or a YAML file path',
        read_only=True)
    engine: Text = _param(DEFAULT_ENGINE, 'integration engine', read_only=True,
                          choices=ENGINE_NAMES)
    engine_rpm: Number = _param(
        1800.0, 'engine speed in effect [rev/min]; /engine_speed sets it too (clamped to the '
        'tables)', ge=1800.0, le=3000.0)
    throttle: Number = _param(
        1.0, 'target throttle: 1 = WOT torque, 0 = coast torque (Eqs. 30-31); /throttle sets '
        'it too', ge=0.0, le=1.0)
    throttle_ramp_s: Number = _param(
        0.0, "time for the throttle to travel 0 -> 1 [s]; 0 is the paper's abrupt tip-out",
        ge=0.0, le=60.0)
    damping_ratio: Number = _param(
        0.05, 'damping ratio per coupling (unloaded mesh 0.2x), resolved at start',
        read_only=True, ge=0.0, le=1.0)
    real_time_factor: Number = _param(
        1.0, 'simulated seconds per wall second; 0 runs as fast as possible', ge=0.0, le=1000.0)
    max_catch_up_s: Number = _param(
        DEFAULT_MAX_CATCH_UP_S, 'largest delay behind the wall-clock schedule that is caught '
        'up [s]; beyond it the node drops behind (and warns) instead of bursting',
        ge=0.0, le=60.0)
    publish_rate_hz: Number = _param(
        1000.0, 'rate of joint states, mesh accelerations and /clock [Hz of simulated time]',
        ge=1.0, le=10000.0)
    duration_s: Number = _param(
        0.0, 'simulated time after which the node stops [s]; 0 runs until shutdown',
        ge=0.0, le=1.0e9)
    diagnostics_window_cycles: Integer = _param(
        20, 'firing cycles in the P-P / impact-type window', ge=1, le=1000)
    record_path: Text = _param(
        '', "directory of a new rosbag2 (MCAP) bag to record; '' records nothing",
        read_only=True)
    record_rate_hz: Number = _param(
        DEFAULT_SAMPLE_RATE_HZ, 'rate of the recorded integrator samples on /driveline/state '
        f'[Hz]; must divide the internal {DEFAULT_SAMPLE_RATE_HZ:g} Hz', read_only=True,
        ge=1.0, le=DEFAULT_SAMPLE_RATE_HZ)

    @pydantic.field_validator('preset')
    @classmethod
    def _known_preset(cls, value: str) -> str:
        if value not in PRESET_NAMES and not value.endswith(('.yaml', '.yml')):
            msg = f'unknown preset; choose one of {", ".join(PRESET_NAMES)} or a YAML file path'
            raise ValueError(msg)
        return value

    @pydantic.field_validator('engine')
    @classmethod
    def _known_engine(cls, value: str) -> str:
        if value not in ENGINE_NAMES:
            msg = f'unknown engine; choose one of {", ".join(ENGINE_NAMES)}'
            raise ValueError(msg)
        return value

    @pydantic.field_validator('record_rate_hz')
    @classmethod
    def _divides_sample_rate(cls, value: float) -> float:
        ratio = DEFAULT_SAMPLE_RATE_HZ / value
        if abs(ratio - round(ratio)) > 1e-9:
            msg = f'must divide the internal sample rate {DEFAULT_SAMPLE_RATE_HZ:g} Hz'
            raise ValueError(msg)
        return value


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter as the node declares it.

    :param name: parameter name
    :param default: default value
    :param description: what it sets, with units
    :param kind: ``double``, ``integer`` or ``string``
    :param low: lower bound, or None
    :param high: upper bound, or None
    :param read_only: fixed once the node runs
    :param choices: the allowed strings, or None
    """

    name: str
    default: Any
    description: str
    kind: str
    low: Union[float, None]
    high: Union[float, None]
    read_only: bool
    choices: Union[Tuple[str, ...], None]


def parameter_specs() -> list:
    """Return a :class:`ParameterSpec` per parameter, in declaration order."""
    kinds = {float: 'double', int: 'integer', str: 'string'}
    specs = []
    for name, info in NodeParameters.model_fields.items():
        low = next((m.ge for m in info.metadata if isinstance(m, annotated_types.Ge)), None)
        high = next((m.le for m in info.metadata if isinstance(m, annotated_types.Le)), None)
        extra = info.json_schema_extra or {}
        choices = extra.get('choices')
        specs.append(ParameterSpec(name, info.default, info.description, kinds[info.annotation],
                                   low, high, bool(extra.get('read_only')),
                                   tuple(choices) if choices else None))
    return specs


def validate_parameters(values: Mapping[str, Any]) -> NodeParameters:
    """Return the parameters with ``values`` over the defaults, validated.

    :param values: ``{name: value}`` as given (a params file, ``-p``, ``ros2 param set``)
    :raises ParameterError: naming the first bad parameter, its value and the reason
    """
    return validate(NodeParameters, dict(values))
