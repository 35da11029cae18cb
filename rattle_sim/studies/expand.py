"""A study's cells: its factorial (or explicit list) resolved, validated and hashed.

Every cell is resolved in the calling process before anything runs: each axis
value is applied to each base preset and checked on its own (so an error names
``axes.<path>[i]``), then each combination builds its scenario (which checks
the operating point and the static equilibrium).  A bad study therefore fails
in one line before a cluster starts, and a worker only ever gets valid cells.
"""

import itertools
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from rattle_sim.errors import ConfigError, InputError, ParameterError, UnknownPresetError
from rattle_sim.model.paths import effective_value, format_path, get_path, PathError, scaled
from rattle_sim.model.paths import set_path
from rattle_sim.model.presets import load_preset, Preset, PRESET_NAMES
from rattle_sim.model.presets import preset_from_data
from rattle_sim.model.scenario import build_scenario
from rattle_sim.studies.cells import Cell, cell_hash, scenario_hash, Settings
from rattle_sim.studies.spec import StudySpec

__all__ = ['expand', 'resolve_settings']


def resolve_settings(spec: StudySpec, *, engine: Optional[str] = None,
                     duration_s: Optional[float] = None,
                     band_hz: Optional[float] = None,
                     method: Optional[str] = None) -> Settings:
    """Return the engine settings of ``spec``, with command-line overrides.

    :param spec: the study
    :param engine: engine name overriding ``options.engine``
    :param duration_s: fixed duration [s] overriding ``options.duration_s``
    :param band_hz: measurement band [Hz] overriding ``options.band_hz``
    :param method: steady-state method overriding ``options.method``
    :raises ParameterError: for an unknown engine or method, or bad steady-state options
    """
    from rattle_sim.orbits.steady import DEFAULT_METHOD, METHODS
    from rattle_sim.solve.simulate import DEFAULT_ENGINE, DEFAULT_SAMPLE_RATE_HZ, ENGINE_NAMES
    from rattle_sim.solve.simulate import SteadyState
    options = spec.options
    name = engine or options.engine or DEFAULT_ENGINE
    if name not in ENGINE_NAMES:
        raise ParameterError('engine', name, f'must be one of {list(ENGINE_NAMES)}')
    steady = options.steady.model_dump(exclude_none=True)
    try:
        SteadyState(**steady)  # the rules across fields
    except (TypeError, ValueError) as exc:
        raise ParameterError(f'{spec.source}: options.steady', steady, str(exc)) from None
    band = band_hz if band_hz is not None else options.band_hz
    rate = options.sample_rate_hz or DEFAULT_SAMPLE_RATE_HZ
    if band is not None and not band < 0.5 * rate:
        field = '--band-hz' if band_hz is not None else f'{spec.source}: options.band_hz'
        raise ParameterError(field, band, f'must lie below the Nyquist frequency '
                             f'{0.5 * rate:g} Hz of the sample rate')
    how = method or options.method or DEFAULT_METHOD
    if how not in METHODS:
        raise ParameterError('method', how, f'must be one of {list(METHODS)}')
    return Settings(name, duration_s if duration_s is not None else options.duration_s,
                    tuple(sorted(steady.items())), options.rtol, options.sample_rate_hz, band,
                    how)


def _base_preset(base: str, field: str, spec: StudySpec) -> Tuple[str, Preset]:
    """Return the base as cells name it and its loaded preset."""
    name = base
    if base not in PRESET_NAMES and spec.directory is not None and \
            (spec.directory / base).is_file() and not Path(base).is_absolute():
        name = str(spec.directory / base)
    try:
        return base, load_preset(name, inertia_reading=spec.options.inertia_reading)
    except UnknownPresetError as exc:
        raise ParameterError(f'{spec.source}: {field}', base, str(exc)) from None
    except ParameterError as exc:
        raise ParameterError(f'{spec.source}: {field}', base, f'invalid preset: {exc}') from None
    except ConfigError as exc:
        raise ConfigError(f'{spec.source}: {field}: {exc}') from None


def _apply(data: dict, assignments, base_data: dict) -> Tuple[dict, dict, dict]:
    """Return (data, inputs, scales) with each ``(path, parts, kind, value)`` applied."""
    inputs, scales = {}, {}
    for path, parts, kind, value in assignments:
        if kind == 'scale':  # of the base's value, or of the default it stands in for
            scales[path] = float(value)
            value = scaled(effective_value(base_data, parts), float(value))
        data = set_path(data, parts, value)
        inputs[path] = value
    return data, inputs, scales


def _build(base: str, preset: Preset, data: dict) -> Preset:
    return preset_from_data(base, data, preset.inertia_reading)


def _check_axes(spec: StudySpec, bases: Dict[str, Preset]) -> None:
    """Check every axis value alone on every base, naming ``axes.<path>[i]`` on failure."""
    for base, preset in bases.items():
        for axis in spec.axes:
            where = f'{spec.source}: axes.{axis.path}'
            try:
                get_path(preset.data, axis.parts, missing=None)
            except PathError as exc:
                raise ParameterError(where, list(axis.values), f'{exc} (in {base})') from None
            for i, value in enumerate(axis.values):
                field = f'{where}.scale[{i}]' if axis.kind == 'scale' else f'{where}[{i}]'
                try:
                    data, _, _ = _apply(dict(preset.data), [(axis.path, axis.parts, axis.kind,
                                                             value)], preset.data)
                    _build(base, preset, data)
                except PathError as exc:
                    raise ParameterError(field, value, f'{exc} (in {base})') from None
                except ParameterError as exc:
                    raise ParameterError(field, value,
                                         f'{exc.reason} ({exc.field} of {base})') from None


def _combinations(spec: StudySpec) -> List[Tuple[str, dict, tuple]]:
    """Return ``(where, keys, assignments)`` per combination of the axes or explicit cell."""
    if spec.cells is not None:
        return [(f'cells[{i}]', c.keys, c.assignments) for i, c in enumerate(spec.cells)]
    combos = []
    for values in itertools.product(*(a.values for a in spec.axes)):
        assignments = tuple((a.path, a.parts, a.kind, v) for a, v in zip(spec.axes, values))
        where = 'axes (' + ', '.join(f'{a.path}={v!r}' for a, v in zip(spec.axes, values)) + ')'
        combos.append((where, {}, assignments))
    return combos


def _speed_range(preset: Preset) -> Tuple[float, float]:
    engine, drags = preset.engine_map().speed_range, preset.drag_table().speed_range
    return max(engine[0], drags[0]), min(engine[1], drags[1])


def expand(spec: StudySpec, *, engine: Optional[str] = None,
           duration_s: Optional[float] = None, band_hz: Optional[float] = None,
           method: Optional[str] = None) -> List[Cell]:
    """Return the cells of ``spec``, resolved, validated and hashed, in study order.

    The order is base, then the axes' combinations (or the explicit cells), then the
    damping ratios, then the operating points.

    :param spec: the study
    :param engine: engine name overriding the study's
    :param duration_s: fixed simulated duration [s] overriding the study's
    :param band_hz: measurement band [Hz] overriding the study's
    :param method: steady-state method overriding the study's
    :raises ParameterError: naming the study field and the value of the first bad cell
    """
    settings = resolve_settings(spec, engine=engine, duration_s=duration_s, band_hz=band_hz,
                                method=method)
    bases = {}
    for i, base in enumerate(spec.bases):
        label, preset = _base_preset(base, 'base' if len(spec.bases) == 1 else f'base[{i}]',
                                     spec)
        bases[label] = preset
    _check_axes(spec, bases)
    combos = _combinations(spec)
    for where, keys, _ in combos:
        if 'base' in keys and keys['base'] not in bases:
            raise ParameterError(f'{spec.source}: {where}.base', keys['base'],
                                 f"must be one of the study's bases {list(bases)}")
    cells = []
    for base_name, preset in bases.items():
        for where, keys, assignments in combos:
            if 'base' in keys and keys['base'] != base_name:
                continue
            cells.extend(_cells_of(spec, settings, base_name, preset, where, keys, assignments,
                                   len(cells)))
    if not cells:
        raise ParameterError(f'{spec.source}: cells', None, 'the study has no cells')
    return cells


def _cells_of(spec: StudySpec, settings: Settings, base: str, preset: Preset, where: str,
              keys: dict, assignments: tuple, start: int) -> List[Cell]:
    """Return the cells of one (base, combination): its damping ratios x operating points."""
    field = f'{spec.source}: {where}'
    try:
        data, inputs, scales = _apply(dict(preset.data), assignments, preset.data)
        varied = _build(base, preset, data)
    except PathError as exc:
        raise ParameterError(field, _values(assignments), f'{exc} (in {base})') from None
    except ParameterError as exc:
        raise ParameterError(field, _values(assignments),
                             f'{exc.reason} ({exc.field} of {base})') from None
    lo, hi = _speed_range(varied)
    points = [(keys['condition'], keys['rpm'])] if 'condition' in keys else spec.points
    ratios = [keys['damping_ratio']] if 'damping_ratio' in keys else spec.damping_ratios
    cells = []
    for zeta in ratios:
        for condition, rpm in points:
            if not lo - 1e-9 <= rpm <= hi + 1e-9:
                raise ParameterError(f'{spec.source}: rpm', rpm,
                                     f'outside the torque and drag tables of {base} '
                                     f'[{lo:g}, {hi:g}] rpm (it would be clamped)')
            try:
                scenario = build_scenario(varied, condition, float(rpm), damping_ratio=zeta)
            except InputError as exc:
                raise ParameterError(field, _values(assignments),
                                     f'{condition} at {rpm:g} rpm in {base}: {exc}') from None
            except (ValueError, ArithmeticError) as exc:
                raise ParameterError(field, _values(assignments),
                                     f'{condition} at {rpm:g} rpm in {base}: no static '
                                     f'operating point ({exc})') from None
            digest = scenario_hash(scenario)
            cell_inputs = {'base': base, 'condition': condition, 'rpm': float(rpm),
                           'damping_ratio': float(scenario.damping_ratio)}
            cell_inputs.update(inputs)
            cells.append(Cell(start + len(cells), spec.name, base, data, condition, float(rpm),
                              zeta, preset.inertia_reading, cell_inputs, scales, settings,
                              digest, cell_hash(digest, settings)))
    return cells


def _values(assignments) -> Dict[str, Any]:
    return {format_path(parts): value for _, parts, _, value in assignments}
