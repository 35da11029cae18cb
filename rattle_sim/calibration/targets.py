"""The targets file of a calibration: measured cells, the parameters to fit, the settings.

A targets file (YAML) lists measured operating points and the model parameters to fit
to them::

    name: my_vehicle
    cells:
      - preset: clutch_a              # a preset name or file (relative to this file)
        condition: wot
        rpm: 1800
        pp_m_s2: {engaged: 769.5, unloaded: 4845.0}   # measured P-P per mesh [m/s^2]
        impact: double-sided          # measured impact type (either or both of the two)
      - {preset: clutch_c, condition: wot, rpm: 1800, pp_m_s2: {unloaded: 0.52},
         band_hz: 1000, weight: 2}    # P-P measured below 1 kHz; twice the weight
    parameters:                       # preset paths (as in studies), each with bounds
      damping.ratio: {initial: 0.1, bounds: [0.02, 0.3]}
      damping.coupling_ratios.unloaded_mesh: {bounds: [0.005, 0.1]}
      clutch.stiffness_kgfm_per_deg: {scale: true, bounds: [0.8, 1.25]}
    options: {steady: {cycles: 20}}   # the cells' engine settings, as a study's options
                                      #   (options.band_hz: the band of cells without one)
    fit: {start_samples: 8}           # see FitOptions

The parameters are paths into each cell's merged preset data, in the preset's units
(:mod:`rattle_sim.model.paths`): the common damping ratio ``damping.ratio``, a
coupling's own ratio ``damping.coupling_ratios.<coupling>``, the unloaded mesh's factor
``damping.unloaded_mesh_scale``, or any other number of the preset; ``scale: true``
fits a factor on the preset's value (a number or a list).  Every field passes one
pydantic schema; a failure is one :class:`~rattle_sim.errors.ParameterError` naming the
file, the field path and the value.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Dict, List, Literal, Optional, Tuple, Union

import pydantic
from pydantic import BeforeValidator, ConfigDict, Field

from rattle_sim.errors import ConfigError, InputError, ParameterError
from rattle_sim.model import schema
from rattle_sim.model.conditions import CONDITIONS
from rattle_sim.model.paths import parse_path, PathError
from rattle_sim.solve.trace import IMPACT_TYPES
from rattle_sim.studies.spec import Options
from rattle_sim.validation import read_document, shipped_descriptions, validate

__all__ = ['FitOptions', 'MAX_PARAMETERS', 'MAX_TARGET_CELLS', 'PAIRS', 'Parameter',
           'TargetCell', 'Targets', 'builtin_targets', 'load_targets', 'parse_targets']

#: The paper's gear pairs, as ``pp_m_s2`` keys and ``run --json`` keys (a gearbox of the
#: preset's own adds its pairs' names).
PAIRS = ('engaged', 'unloaded')

#: Most cells of one targets file.
MAX_TARGET_CELLS = 1000

#: Most parameters of one fit.
MAX_PARAMETERS = 20

#: Smallest measured P-P [m/s^2]: the residuals are log ratios.
PP_MIN_M_S2 = 1e-9

#: Largest measured P-P [m/s^2] (about 1e6 g).
PP_MAX_M_S2 = 1e7

#: Largest weight of a cell.
WEIGHT_MAX = 1e6

_STRICT = ConfigDict(extra='forbid', allow_inf_nan=False)
Name = pydantic.constr(pattern=r'^[A-Za-z0-9][A-Za-z0-9_.-]*$', max_length=100)
Number = Annotated[float, BeforeValidator(schema.number)]
MeasuredPP = schema.quantity(PP_MIN_M_S2, PP_MAX_M_S2, 'm/s^2')
Weight = schema.quantity(0.0, WEIGHT_MAX, lo_open=True)
ImpactName = Literal[tuple(i.value for i in IMPACT_TYPES)]


class _PP(pydantic.BaseModel):
    """``pp_m_s2``: the measured P-P of one or more gear pairs [m/s^2].

    The paper's presets have ``engaged`` and ``unloaded``; a gearbox of the preset's own
    names its pairs (``fifth: 3200``).
    """

    model_config = ConfigDict(extra='allow', allow_inf_nan=False)
    __pydantic_extra__: Dict[str, MeasuredPP]
    engaged: Optional[MeasuredPP] = None
    unloaded: Optional[MeasuredPP] = None


class _Cell(pydantic.BaseModel):
    """One measured cell."""

    model_config = _STRICT
    label: str = ''
    preset: pydantic.constr(min_length=1)
    condition: Literal[CONDITIONS]
    rpm: schema.EngineSpeedRpm
    pp_m_s2: Optional[_PP] = None
    impact: Optional[ImpactName] = None
    band_hz: Optional[schema.BandHz] = None
    weight: Weight = 1.0


class _Parameter(pydantic.BaseModel):
    """One parameter: its bounds, an optional initial value, and where it applies."""

    model_config = _STRICT
    bounds: Tuple[Number, Number]
    initial: Optional[Number] = None
    scale: bool = False
    presets: Optional[pydantic.conlist(pydantic.constr(min_length=1), min_length=1)] = None

    @pydantic.model_validator(mode='after')
    def _ordered(self) -> '_Parameter':
        lo, hi = self.bounds
        if not lo < hi:
            raise InputError(f'bounds must rise: [{lo:g}, {hi:g}]')
        if self.initial is not None and not lo <= self.initial <= hi:
            raise InputError(f'initial {self.initial:g} lies outside the bounds '
                             f'[{lo:g}, {hi:g}]')
        return self


class FitOptions(pydantic.BaseModel):
    """How the fit runs (``fit:``); see :mod:`rattle_sim.calibration.fit`.

    :param start_samples: quasi-random points of the bounds evaluated with the initial
        point before the local fit, in one parallel batch; the best starts it (0: start
        at the initial point)
    :param diff_step: relative finite-difference step of the Jacobian
    :param max_evaluations: most residual evaluations of the local fit
    :param xtol: least_squares' relative tolerance on the parameters
    :param ftol: least_squares' relative tolerance on the cost
    :param impact_weight: weight of the impact penalty per backlash of violated margin
    :param impact_margin: margin required of a flank contact (or a contact loss), in
        backlashes, where a target type needs or forbids one
    """

    model_config = _STRICT
    start_samples: schema.quantity(0, 1000, parse=schema.integer) = 8
    diff_step: schema.quantity(1e-6, 0.5) = 0.05
    max_evaluations: schema.quantity(1, 10000, parse=schema.integer) = 30
    xtol: schema.quantity(1e-12, 1.0, lo_open=True) = 1e-3
    ftol: schema.quantity(1e-12, 1.0, lo_open=True) = 1e-4
    impact_weight: schema.quantity(0.0, 1e12) = 1000.0
    impact_margin: schema.quantity(0.0, 1.0) = 0.01


class _TargetsFile(pydantic.BaseModel):
    """The top level of a targets file."""

    model_config = _STRICT
    name: Optional[Name] = None
    description: str = ''
    cells: pydantic.conlist(_Cell, min_length=1, max_length=MAX_TARGET_CELLS)
    parameters: Dict[str, _Parameter] = Field(min_length=1, max_length=MAX_PARAMETERS)
    options: Options = Field(default_factory=Options)
    fit: FitOptions = Field(default_factory=FitOptions)


@dataclass(frozen=True)
class TargetCell:
    """One measured operating point.

    :param index: position in the targets file
    :param label: a name for tables (optional)
    :param preset: the preset as the file writes it (a name or a file)
    :param condition: ``wot`` or ``coast``
    :param rpm: engine speed [rev/min]
    :param pp_m_s2: measured P-P per gear pair [m/s^2] (``engaged``, ``unloaded``)
    :param impact: measured impact type, or None
    :param band_hz: measurement band [Hz]: the P-P are compared after the model's
        zero-phase low-pass there; None compares the raw P-P (a cell without ``band_hz``
        takes ``options.band_hz``)
    :param weight: weight of the cell's log-ratio residuals
    """

    index: int
    label: str
    preset: str
    condition: str
    rpm: float
    pp_m_s2: Dict[str, float]
    impact: Optional[str]
    band_hz: Optional[float]
    weight: float

    def name(self) -> str:
        """Return a short description: the label, else preset, condition and speed."""
        return self.label or f'{self.preset} {self.condition} {self.rpm:g}'


@dataclass(frozen=True)
class Parameter:
    """One parameter to fit: a preset path and its bounds.

    :param path: the path as written, e.g. ``damping.ratio``
    :param parts: the parsed path
    :param lower: lower bound (a value, or a factor with ``scale``)
    :param upper: upper bound
    :param initial: initial value, or None (the preset's value, else the middle of the
        bounds; a factor of 1 with ``scale``)
    :param scale: fit a factor on the preset's value
    :param presets: the cells' presets it applies to (None: every cell)
    """

    path: str
    parts: tuple
    lower: float
    upper: float
    initial: Optional[float]
    scale: bool
    presets: Optional[tuple]

    def applies_to(self, preset: str) -> bool:
        """Return True if the parameter applies to the cells of ``preset``."""
        return self.presets is None or preset in self.presets


@dataclass(frozen=True)
class Targets:
    """A validated targets file.

    :param name: name of the calibration (also its default output folder)
    :param description: one line
    :param cells: the measured cells, in file order
    :param parameters: the parameters, in file order
    :param options: the cells' engine settings (a study's ``options``)
    :param fit: how the fit runs
    :param source: where the file came from (a path, or ``builtin:<name>``)
    :param directory: folder that relative preset files are resolved against
    :param text: the file's text
    """

    name: str
    description: str
    cells: Tuple[TargetCell, ...]
    parameters: Tuple[Parameter, ...]
    options: Options
    fit: FitOptions
    source: str
    directory: Union[Path, None] = None
    text: str = ''

    @property
    def presets(self) -> List[str]:
        """Return the cells' presets, each once, in order of first use."""
        return list(dict.fromkeys(c.preset for c in self.cells))


def _parameter(path: str, raw: _Parameter, source: str, presets: List[str]) -> Parameter:
    field = f'{source}: parameters.{path}'
    try:
        parts = parse_path(path)
    except PathError as exc:
        raise ParameterError(field, path, str(exc)) from None
    if raw.presets is not None:
        for i, name in enumerate(raw.presets):
            if name not in presets:
                raise ParameterError(f'{field}.presets[{i}]', name,
                                     f'no cell uses this preset; the cells use '
                                     f'{", ".join(presets)}')
    return Parameter(path, parts, raw.bounds[0], raw.bounds[1], raw.initial, raw.scale,
                     tuple(raw.presets) if raw.presets is not None else None)


def parse_targets(raw: Any, *, source: str, directory: Union[Path, None] = None,
                  text: str = '', default_name: str = 'calibration') -> Targets:
    """Validate the parsed YAML of a targets file and return its :class:`Targets`.

    :param raw: the parsed YAML document
    :param source: where it came from, prefixed to every error's field path
    :param directory: folder for relative preset files
    :param text: the file's text
    :param default_name: the name used when the file has none (its stem)
    :raises ParameterError: naming the field path and the value
    """
    if not isinstance(raw, dict):
        raise ConfigError(f'{source}: a targets file is a mapping (cells, parameters, '
                          f'options, fit), got {type(raw).__name__}')
    data = validate(_TargetsFile, raw, source=source)
    cells = []
    for i, c in enumerate(data.cells):
        pp = {pair: v for pair, v in (c.pp_m_s2.model_dump() if c.pp_m_s2 else {}).items()
              if v is not None}
        if not pp and c.impact is None:
            raise ParameterError(f'{source}: cells[{i}]', raw['cells'][i],
                                 'a cell needs a measured pp_m_s2 (engaged, unloaded, or the '
                                 'pairs of a gearbox) or an impact type')
        band = c.band_hz if c.band_hz is not None else data.options.band_hz
        if c.band_hz is not None:
            rate = data.options.sample_rate_hz or _default_rate()
            if not c.band_hz < 0.5 * rate:
                raise ParameterError(f'{source}: cells[{i}].band_hz',
                                     raw['cells'][i]['band_hz'],
                                     f'must lie below the Nyquist frequency {0.5 * rate:g} '
                                     'Hz of the sample rate')
        cells.append(TargetCell(i, c.label, c.preset, c.condition, float(c.rpm), pp,
                                c.impact, band, float(c.weight)))
    presets = list(dict.fromkeys(c.preset for c in cells))
    parameters = tuple(_parameter(path, p, source, presets)
                       for path, p in data.parameters.items())
    return Targets(data.name or default_name, data.description, tuple(cells), parameters,
                   data.options, data.fit, source, directory, text)


def _default_rate() -> float:
    from rattle_sim.solve.engines import DEFAULT_SAMPLE_RATE_HZ
    return DEFAULT_SAMPLE_RATE_HZ


def builtin_targets() -> Dict[str, str]:
    """Return ``{name: description}`` of the targets files shipped with rattle_sim, sorted."""
    return shipped_descriptions('targets', load_targets)


def load_targets(name: str) -> Targets:
    """Load a shipped targets file by name (``paper``), or a targets file by path.

    :param name: a shipped name (see :func:`builtin_targets`) or a YAML file path
    :raises ConfigError: if the file does not exist or cannot be read
    :raises ParameterError: if a field is invalid
    """
    doc = read_document(name, 'targets', 'targets')
    return parse_targets(doc.raw, source=doc.source, directory=doc.directory, text=doc.text,
                         default_name=doc.default_name)
