"""The node's parameters: one schema for names, defaults, descriptions, ranges and checks.

ROS-free (no rclpy): the node declares its ROS parameters from
:data:`PARAMETER_SPECS` and validates values with :func:`validate_parameters`,
which returns the typed set or raises one
:class:`~rattle_sim.errors.ParameterError` naming the parameter, the value and
the reason.  Types follow ROS parameter typing: a float parameter takes an int
(``engine_rpm: 2000`` is 2000.0), never a bool or a string; an int parameter
takes only an int.  Ranges shared with other boundaries come from
:mod:`rattle_sim.model.schema`.
"""

from dataclasses import dataclass
from typing import Any, Mapping, Optional, Tuple, Union

import annotated_types
import pydantic
from pydantic import ConfigDict, Field, field_validator

from rattle_sim.errors import InputError, ParameterError
from rattle_sim.live.pacing import DEFAULT_MAX_CATCH_UP_S
from rattle_sim.live.runner import CHUNK_WALL_S
from rattle_sim.model.presets import PRESET_NAMES
from rattle_sim.model.schema import DAMPING_RATIO_MAX, WINDOW_CYCLES_MAX, WINDOW_CYCLES_MIN
from rattle_sim.ros.state_recorder import PROFILES
from rattle_sim.solve.engines import DEFAULT_ENGINE, DEFAULT_SAMPLE_RATE_HZ, ENGINE_NAMES
from rattle_sim.validation import validate

__all__ = ['NodeParameters', 'PARAMETER_SPECS', 'ParameterSpec', 'check_parameters',
           'validate_parameters']

#: The longest step of one ~/step call [s of simulated time].
STEP_S_MAX = 3600.0

#: Bounds of loop_period_s [s].
LOOP_PERIOD_MIN_S, LOOP_PERIOD_MAX_S = 1e-4, 0.1

#: Tolerance of "divides the internal sample rate" for record_rate_hz.
_DIVIDES_TOLERANCE = 1e-9


def _read_only() -> dict:
    return {'read_only': True}


class NodeParameters(pydantic.BaseModel):
    """The node's parameter set, typed and checked (ranges inclusive)."""

    model_config = ConfigDict(strict=True, allow_inf_nan=False, extra='forbid', frozen=True)

    preset: str = Field(
        'clutch_a', json_schema_extra=_read_only(),
        description=f'driveline preset: {", ".join(PRESET_NAMES)}, or a YAML file path')
    engine: str = Field(
        DEFAULT_ENGINE, json_schema_extra={'read_only': True, 'choices': list(ENGINE_NAMES)},
        description='integration engine (rattle_sim.solve.engines)')
    engine_rpm: float = Field(
        1800.0, ge=1800.0, le=3000.0,
        description='engine speed in effect [rev/min]; /engine_speed sets it too; tables are '
                    'interpolated, outside them clamped')
    throttle: float = Field(
        1.0, ge=0.0, le=1.0,
        description='target throttle: 1 = WOT torque, 0 = coast torque (Eqs. 30-31); '
                    '/throttle sets it too')
    throttle_ramp_s: float = Field(
        0.0, ge=0.0, le=60.0,
        description="time for the throttle to travel 0 -> 1 [s]; 0 is the paper's abrupt "
                    'tip-out')
    damping_ratio: float = Field(
        0.124, ge=0.0, le=DAMPING_RATIO_MAX, json_schema_extra=_read_only(),
        description='damping ratio per coupling (unloaded mesh 0.2x), resolved at start')
    real_time_factor: float = Field(
        1.0, ge=0.0, le=1000.0,
        description='simulated seconds per wall second; 0 runs as fast as possible')
    max_catch_up_s: float = Field(
        DEFAULT_MAX_CATCH_UP_S, ge=0.0, le=60.0,
        description='largest delay behind the wall-clock schedule that is caught up [s]; '
                    'beyond it the node drops behind (and warns) instead of bursting')
    publish_rate_hz: float = Field(
        1000.0, ge=1.0, le=10000.0,
        description='rate of joint states, mesh accelerations and /clock [Hz of simulated '
                    'time]')
    loop_period_s: float = Field(
        CHUNK_WALL_S, ge=LOOP_PERIOD_MIN_S, le=LOOP_PERIOD_MAX_S, json_schema_extra=_read_only(),
        description='wall time of one turn of the simulation loop [s]: inputs are taken and '
                    "the turn's messages (each with its own stamp) leave once per turn; "
                    'shorter turns take inputs sooner at more CPU (about 0.1 ms a turn)')
    duration_s: float = Field(
        0.0, ge=0.0, le=1.0e9,
        description='simulated time after which the node stops [s]; 0 runs until shutdown')
    diagnostics_window_cycles: int = Field(
        20, ge=WINDOW_CYCLES_MIN, le=WINDOW_CYCLES_MAX,
        description='firing cycles in the P-P / impact-type window')
    diagnostics_band_hz: float = Field(
        0.0, ge=0.0, le=0.45 * DEFAULT_SAMPLE_RATE_HZ, json_schema_extra=_read_only(),
        description="measurement band [Hz]: /diagnostics also reports each pair's P-P after a "
                    'zero-phase low-pass there (e.g. 1000); 0 reports the raw P-P only')
    record_path: str = Field(
        '', json_schema_extra=_read_only(),
        description="directory of a new rosbag2 (MCAP) bag to record; '' records nothing")
    record_rate_hz: float = Field(
        DEFAULT_SAMPLE_RATE_HZ, ge=1.0, le=DEFAULT_SAMPLE_RATE_HZ, json_schema_extra=_read_only(),
        description='rate of the recorded integrator samples on /driveline/state [Hz]; must '
                    f'divide the internal {DEFAULT_SAMPLE_RATE_HZ:g} Hz')
    record_profile: str = Field(
        PROFILES[0], json_schema_extra=_read_only(),
        description='what /driveline/state records: analysis (mesh displacements and '
                    'accelerations, clutch twist and torque, float32) or full (every column, '
                    'float64)')
    stop_with_parent: bool = Field(
        True, json_schema_extra=_read_only(),
        description='stop cleanly (finalising the bag) when the process that started the node '
                    'ends, e.g. a killed ros2 launch; false lets the node run on without it')
    start_paused: bool = Field(
        False, json_schema_extra=_read_only(),
        description='start paused, in lock-step: the simulation advances only on ~/step '
                    '(and ~/resume runs it in real time)')
    step_s: float = Field(
        0.0, ge=0.0, le=STEP_S_MAX,
        description='simulated time one ~/step call advances [s], rounded to whole publish '
                    'periods; 0 is one publish period')

    @field_validator('preset')
    @classmethod
    def _known_preset(cls, value: str) -> str:
        if value not in PRESET_NAMES and not value.endswith(('.yaml', '.yml')):
            raise InputError(f'unknown; choose one of {", ".join(PRESET_NAMES)} or a YAML '
                             'file path')
        return value

    @field_validator('engine')
    @classmethod
    def _known_engine(cls, value: str) -> str:
        if value not in ENGINE_NAMES:
            raise InputError(f'unknown engine; choose one of {", ".join(ENGINE_NAMES)}')
        return value

    @field_validator('record_profile')
    @classmethod
    def _known_profile(cls, value: str) -> str:
        if value not in PROFILES:
            raise InputError(f'must be one of {", ".join(PROFILES)}')
        return value

    @field_validator('record_rate_hz')
    @classmethod
    def _divides_sample_rate(cls, value: float) -> float:
        ratio = DEFAULT_SAMPLE_RATE_HZ / value
        if abs(ratio - round(ratio)) > _DIVIDES_TOLERANCE:
            raise InputError(f'must divide the internal sample rate {DEFAULT_SAMPLE_RATE_HZ:g} Hz')
        return value


@dataclass(frozen=True)
class ParameterSpec:
    """What the node needs to declare one ROS parameter.

    :param name: parameter name
    :param default: default value; its type is the parameter's type (str, float, int or bool)
    :param description: one-line description, with units
    :param range: inclusive ``(from, to)``, or None
    :param read_only: whether it may change after start-up
    :param choices: the values a string parameter may take, or None (any)
    """

    name: str
    default: Union[str, float, int]
    description: str
    range: Optional[Tuple[Union[float, int], Union[float, int]]]
    read_only: bool
    choices: Optional[Tuple[str, ...]] = None

    @property
    def kind(self) -> type:
        """Return the parameter's type: str, float, int or bool."""
        return type(self.default)


def _spec(name: str, field: Any) -> ParameterSpec:
    lo = next((m.ge for m in field.metadata if isinstance(m, annotated_types.Ge)), None)
    hi = next((m.le for m in field.metadata if isinstance(m, annotated_types.Le)), None)
    extra = field.json_schema_extra or {}
    choices = extra.get('choices')
    return ParameterSpec(name, field.default, field.description,
                         None if lo is None else (lo, hi), bool(extra.get('read_only')),
                         tuple(choices) if choices else None)


#: Every parameter of the node, in declaration order.
PARAMETER_SPECS = tuple(_spec(name, field) for name, field in NodeParameters.model_fields.items())


def validate_parameters(values: Mapping[str, Any], *,
                        base: Optional[NodeParameters] = None) -> NodeParameters:
    """Return ``base`` (default: the defaults) updated by ``values``, validated.

    :param values: ``{name: value}``, all or some of the parameters
    :param base: the current set, for an update of some parameters
    :raises ParameterError: naming the first bad (or unknown) parameter, its value and why
    """
    for name, value in values.items():
        if name not in NodeParameters.model_fields:
            raise ParameterError(name, value, 'unknown parameter; choose from '
                                 f'{", ".join(NodeParameters.model_fields)}')
    current = (base or NodeParameters()).model_dump()
    return validate(NodeParameters, {**current, **values})


def check_parameters(values: Mapping[str, Any]) -> Optional[str]:
    """Return why ``values`` (some or all parameters) are invalid, or None."""
    try:
        validate_parameters(values)
    except ParameterError as exc:
        return str(exc)
    return None
