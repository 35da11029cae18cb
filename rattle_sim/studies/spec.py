"""The study file: its schema, the built-in studies, and loading one by name or path.

A study file (YAML) names a base preset and the operating points, and varies
parts of the preset along axes; the cells are the full factorial over
base presets x axis values x damping ratios x operating points, or an explicit
``cells:`` list in place of the axes' factorial::

    name: h2_clutch_a
    base: clutch_a                    # preset name or preset file (or a list: a preset axis)
    conditions: [wot, coast]
    rpm: [1800, 2400, 3000]           # or {from: 1800, to: 3000, step: 100}
    damping_ratio: [0.05]             # optional axis
    axes:                             # paths into the merged preset, in its own units
      clutch.hysteresis_kgfm[1]: [0.1, 0.2, 0.4, 0.8]
      clutch.stiffness_kgfm_per_deg: {scale: [0.5, 1, 2]}
    options: {duration_s: 0.3, band_hz: 1000}

Every part passes through a pydantic schema (:func:`rattle_sim.validation.validate`): a
failure is one :class:`~rattle_sim.errors.ParameterError` naming the file, the field path
(``axes.clutch.hysteresis_kgfm[1][2]``) and the value.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Dict, List, Literal, Optional, Union

import pydantic
from pydantic import ConfigDict, Field

from rattle_sim.errors import ConfigError, InputError, ParameterError
from rattle_sim.model import schema
from rattle_sim.model.conditions import CONDITIONS
from rattle_sim.model.paths import parse_path, PathError
from rattle_sim.model.presets import INERTIA_READINGS
from rattle_sim.validation import read_document, shipped_descriptions, validate

__all__ = ['AxisDef', 'CellDef', 'MAX_CELLS', 'Options', 'SteadyOptions', 'StudySpec',
           'builtin_studies', 'load_study', 'parse_study']

#: Most cells a study may have (a guard against a mistyped range).
MAX_CELLS = 100_000

#: Keys of an explicit cell that are not preset paths.
CELL_KEYS = ('base', 'condition', 'rpm', 'damping_ratio')

_STRICT = ConfigDict(extra='forbid', allow_inf_nan=False)
Finite = pydantic.confloat(allow_inf_nan=False)
#: Engine speeds and damping ratios take the preset schema's bounds (one source of each).
Rpm = schema.EngineSpeedRpm
Ratio = schema.DampingRatio
Condition = Literal[CONDITIONS]
#: Windows a rattling trace's statistics cover.
StatisticsWindows = schema.quantity(2, schema.WINDOW_CYCLES_MAX, parse=schema.integer)
Name = pydantic.constr(pattern=r'^[A-Za-z0-9][A-Za-z0-9_.-]*$', max_length=100)


class Range(pydantic.BaseModel):
    """``{from: A, to: B, step: S}``: A, A + S, ... up to B inclusive."""

    model_config = _STRICT
    start: Finite = Field(alias='from')
    stop: Finite = Field(alias='to')
    step: pydantic.confloat(gt=0.0, allow_inf_nan=False)

    @pydantic.model_validator(mode='after')
    def _ordered(self) -> 'Range':
        if self.stop < self.start:
            raise InputError(f'to ({self.stop:g}) must not be below from ({self.start:g})')
        if (self.stop - self.start) / self.step >= MAX_CELLS:
            raise InputError(f'more than {MAX_CELLS} values')
        return self

    def values(self) -> List[float]:
        """Return the values of the range."""
        n = int(math.floor((self.stop - self.start) / self.step + 1e-9))
        return [round(self.start + i * self.step, 9) for i in range(n + 1)]


class _NonEmpty(pydantic.RootModel):
    root: pydantic.conlist(Any, min_length=1)


class _RpmList(pydantic.RootModel):
    root: pydantic.conlist(Rpm, min_length=1)


class _Bases(pydantic.RootModel):
    root: pydantic.conlist(pydantic.constr(min_length=1), min_length=1)


class _AxisForm(pydantic.BaseModel):
    """The mapping form of an axis: ``{values: [...]}`` or ``{scale: [...]}``."""

    model_config = _STRICT
    values: Optional[pydantic.conlist(Any, min_length=1)] = None
    scale: Optional[pydantic.conlist(Finite, min_length=1)] = None

    @pydantic.model_validator(mode='after')
    def _one(self) -> '_AxisForm':
        if (self.values is None) == (self.scale is None):
            raise InputError('give exactly one of values: [...], scale: [...] or '
                             'from/to/step')
        return self


class _Point(pydantic.BaseModel):
    model_config = _STRICT
    condition: Condition
    rpm: Rpm


class _CellKeys(pydantic.BaseModel):
    """The non-path keys of an explicit cell."""

    model_config = ConfigDict(extra='ignore', allow_inf_nan=False)
    base: Optional[pydantic.constr(min_length=1)] = None
    condition: Optional[Condition] = None
    rpm: Optional[Rpm] = None
    damping_ratio: Optional[Ratio] = None


class _Scale(pydantic.BaseModel):
    model_config = _STRICT
    scale: Finite


class SteadyOptions(pydantic.BaseModel):
    """The steady-state criterion of every cell (``SteadyState``'s fields); unset: default.

    :param cycles: firing cycles per window
    :param tolerance: largest remaining drift of a quiet trace, relative
    :param decay_s: the slowest transient's decay time [s] (default: from the modes)
    :param statistics_windows: windows a rattling trace's statistics cover
    :param max_duration_s: give up (unconverged) after this much simulated time [s]
    """

    model_config = _STRICT
    cycles: Optional[schema.WindowCycles] = None
    tolerance: Optional[schema.Tolerance] = None
    decay_s: Optional[schema.SimulatedDuration] = None
    statistics_windows: Optional[StatisticsWindows] = None
    max_duration_s: Optional[schema.SimulatedDuration] = None


class Options(pydantic.BaseModel):
    """Engine settings of every cell; unset values take the engine's defaults.

    :param engine: integration engine (one of ``ENGINE_NAMES`` of rattle_sim.solve.engines)
    :param method: how each cell's steady state is found: ``auto`` (the default: shooting,
        accepted for a stable orbit without impacts, else simulation), ``shooting`` or
        ``simulate`` (:mod:`rattle_sim.orbits.steady`)
    :param duration_s: fixed simulated duration per cell [s]; unset: run to steady state
    :param steady: the steady-state criterion
    :param rtol: integrator relative tolerance
    :param sample_rate_hz: output sample rate [Hz]
    :param band_hz: measurement band [Hz]: also report each pair's P-P after a zero-phase
        low-pass there; below the Nyquist frequency of the sample rate
    :param inertia_reading: ``corrected`` or ``as_printed`` (docs/design/model.md)
    """

    model_config = _STRICT
    engine: Optional[str] = None
    method: Optional[str] = None
    duration_s: Optional[schema.SimulatedDuration] = None
    steady: SteadyOptions = Field(default_factory=SteadyOptions)
    rtol: Optional[schema.RelativeTolerance] = None
    sample_rate_hz: Optional[schema.SampleRateHz] = None
    band_hz: Optional[schema.BandHz] = None
    inertia_reading: Literal[INERTIA_READINGS] = 'corrected'

    @pydantic.field_validator('engine')
    @classmethod
    def _known_engine(cls, value: Optional[str]) -> Optional[str]:
        from rattle_sim.solve.engines import ENGINE_NAMES
        if value is not None and value not in ENGINE_NAMES:
            raise InputError(f'must be one of {list(ENGINE_NAMES)}')
        return value

    @pydantic.field_validator('method')
    @classmethod
    def _known_method(cls, value: Optional[str]) -> Optional[str]:
        from rattle_sim.orbits.steady import METHODS
        if value is not None and value not in METHODS:
            raise InputError(f'must be one of {list(METHODS)}')
        return value

    @pydantic.field_validator('band_hz')
    @classmethod
    def _below_nyquist(cls, value: Optional[float], info) -> Optional[float]:
        from rattle_sim.solve.engines import DEFAULT_SAMPLE_RATE_HZ
        rate = info.data.get('sample_rate_hz') or DEFAULT_SAMPLE_RATE_HZ
        if value is not None and not value < 0.5 * rate:
            raise InputError(f'must lie below the Nyquist frequency {0.5 * rate:g} Hz of the '
                             'sample rate')
        return value


class _StudyFile(pydantic.BaseModel):
    """The top level of a study file; the shape-dependent parts are checked separately."""

    model_config = _STRICT
    name: Optional[Name] = None
    description: str = ''
    base: Any
    conditions: Optional[pydantic.conlist(Condition, min_length=1)] = None
    rpm: Any = None
    points: Optional[pydantic.conlist(_Point, min_length=1)] = None
    damping_ratio: Optional[pydantic.conlist(Ratio, min_length=1)] = None
    axes: Dict[str, Any] = Field(default_factory=dict)
    cells: Optional[pydantic.conlist(Dict[str, Any], min_length=1)] = None
    options: Options = Field(default_factory=Options)

    @pydantic.field_validator('damping_ratio', 'conditions', mode='before')
    @classmethod
    def _scalar_as_list(cls, value: Any) -> Any:
        return value if isinstance(value, list) or value is None else [value]


@dataclass(frozen=True)
class AxisDef:
    """One axis: a preset path and the values (or scale factors) it takes.

    :param path: the path as written, e.g. ``clutch.hysteresis_kgfm[1]``
    :param parts: the parsed path
    :param kind: ``values`` (set the value) or ``scale`` (multiply the base value)
    :param values: the values, or the scale factors
    """

    path: str
    parts: tuple
    kind: str
    values: tuple


@dataclass(frozen=True)
class CellDef:
    """One explicit cell of a ``cells:`` list.

    :param keys: the set non-path keys (base, condition, rpm, damping_ratio)
    :param assignments: ``(path, parts, kind, value)`` per preset path
    """

    keys: dict
    assignments: tuple


@dataclass(frozen=True)
class StudySpec:
    """A validated study file.

    :param name: study name (also the default output folder ``studies/<name>``)
    :param description: one line for ``study --list``
    :param bases: base presets (names or files); more than one is a preset axis
    :param points: operating points ``(condition, rpm)``
    :param damping_ratios: damping ratio axis (``None``: the preset's)
    :param axes: the axes, in file order
    :param cells: the explicit cells, or None for the factorial over the axes
    :param options: engine settings
    :param source: where the study came from (a path, or ``builtin:<name>``)
    :param directory: folder that relative preset paths are resolved against
    :param text: the study file's text, stored beside the results
    """

    name: str
    description: str
    bases: tuple
    points: tuple
    damping_ratios: tuple
    axes: tuple
    cells: Union[tuple, None]
    options: Options
    source: str
    directory: Union[Path, None] = None
    text: str = ''


def _path(text: str, field: str) -> tuple:
    try:
        return parse_path(text)
    except PathError as exc:
        raise ParameterError(field, text, str(exc)) from None


def _axis(key: str, raw: Any, source: str) -> AxisDef:
    field = f'axes.{key}'
    parts = _path(key, field)
    if isinstance(raw, dict) and ('from' in raw or 'to' in raw or 'step' in raw):
        values = validate(Range, raw, source=source, prefix=field).values()
        return AxisDef(key, parts, 'values', tuple(values))
    if isinstance(raw, dict):
        form = validate(_AxisForm, raw, source=source, prefix=field)
        if form.scale is not None:
            return AxisDef(key, parts, 'scale', tuple(form.scale))
        return AxisDef(key, parts, 'values', tuple(form.values))
    if not isinstance(raw, list):
        raise ParameterError(f'{source}: {field}', raw,
                             'an axis is a list of values, {values: [...]}, {scale: [...]} '
                             'or {from, to, step}')
    return AxisDef(key, parts, 'values', tuple(validate(_NonEmpty, raw, source=source,
                                                        prefix=field).root))


def _cell(i: int, raw: dict, source: str) -> CellDef:
    prefix = f'cells[{i}]'
    keys = validate(_CellKeys, raw, source=source, prefix=prefix).model_dump(exclude_none=True)
    if ('condition' in keys) != ('rpm' in keys):
        raise ParameterError(f'{source}: {prefix}', raw,
                             'an explicit cell sets condition and rpm together, or neither')
    assignments = []
    for key, value in raw.items():
        if key in CELL_KEYS:
            continue
        parts = _path(key, f'{source}: {prefix}.{key}')
        if isinstance(value, dict) and set(value) == {'scale'}:
            factor = validate(_Scale, value, source=source, prefix=f'{prefix}.{key}').scale
            assignments.append((key, parts, 'scale', factor))
        else:
            assignments.append((key, parts, 'values', value))
    return CellDef(keys, tuple(assignments))


def _points(data: _StudyFile, raw: dict, source: str, cells: Union[tuple, None]) -> tuple:
    if data.points is not None:
        if data.conditions is not None or data.rpm is not None:
            raise ParameterError(f'{source}: points', raw.get('points'),
                                 'give points, or conditions and rpm, not both')
        return tuple((p.condition, float(p.rpm)) for p in data.points)
    conditions = data.conditions or list(CONDITIONS)
    if data.rpm is None:
        if cells and all('rpm' in c.keys for c in cells):
            return ()
        raise ParameterError(f'{source}: rpm', None,
                             'is required: a list of engine speeds [rpm], or {from, to, step}')
    if isinstance(data.rpm, dict):
        speeds = validate(Range, data.rpm, source=source, prefix='rpm').values()
    else:
        speeds = validate(_RpmList, data.rpm if isinstance(data.rpm, list) else [data.rpm],
                          source=source, prefix='rpm').root
    return tuple((c, float(r)) for c in conditions for r in speeds)


def parse_study(raw: Any, *, source: str, directory: Union[Path, None] = None,
                text: str = '', default_name: str = 'study') -> StudySpec:
    """Validate the parsed YAML of a study file and return its :class:`StudySpec`.

    :param raw: the parsed YAML document
    :param source: where it came from, prefixed to every error's field path
    :param directory: folder for relative preset paths
    :param text: the file's text, stored beside the results
    :param default_name: name used when the file has none (its stem)
    :raises ParameterError: naming the field path and the value
    """
    if not isinstance(raw, dict):
        raise ConfigError(f'{source}: a study file is a mapping (name, base, conditions, rpm, '
                          f'axes, ...), got {type(raw).__name__}')
    data = validate(_StudyFile, raw, source=source)
    if isinstance(data.base, str):
        bases = (data.base,)
    else:
        bases = tuple(validate(_Bases, data.base, source=source, prefix='base').root)
    cells = None
    if data.cells is not None:
        if data.axes:
            raise ParameterError(f'{source}: cells', '[...]',
                                 'give axes (a factorial) or cells (explicit), not both')
        cells = tuple(_cell(i, c, source) for i, c in enumerate(data.cells))
    axes = tuple(_axis(key, value, source) for key, value in data.axes.items())
    points = _points(data, raw, source, cells)
    damping = tuple(data.damping_ratio) if data.damping_ratio is not None else (None,)
    combos = len(cells) if cells is not None else math.prod(len(a.values) for a in axes)
    total = len(bases) * max(len(points), 1) * len(damping) * combos
    if total > MAX_CELLS:
        raise ParameterError(f'{source}: axes', total, f'more than {MAX_CELLS} cells')
    return StudySpec(data.name or default_name, data.description, bases, points, damping, axes,
                     cells, data.options, source, directory, text)


def builtin_studies() -> Dict[str, str]:
    """Return ``{name: description}`` of the study files shipped with rattle_sim, sorted."""
    return shipped_descriptions('studies', load_study)


def load_study(name: str) -> StudySpec:
    """Load a built-in study by name, or a study file by path.

    :param name: a built-in study name (see :func:`builtin_studies`) or a YAML file path
    :raises ConfigError: if the study does not exist or cannot be read
    :raises ParameterError: if a field is invalid
    """
    doc = read_document(name, 'studies', 'study')
    return parse_study(doc.raw, source=doc.source, directory=doc.directory, text=doc.text,
                       default_name=doc.default_name)
