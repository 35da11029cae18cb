"""Presets: the paper's configurations as YAML data, turned into SI dataclasses.

``data/driveline.yaml`` holds the data every configuration shares (§2,
Tables 2-3); each preset file (``clutch_a.yaml`` ...) adds its clutch or
dual-mass flywheel and may override any shared value.  Files are in the
paper's units (kgf·m, kgf·m/deg, deg, mm); they are converted to SI here and
nowhere else.  A user may also pass the path of their own preset file.
"""

from dataclasses import dataclass, replace
from importlib import resources
import math
from pathlib import Path
from typing import Any, Mapping, Union

from rattle_sim import validation
from rattle_sim.errors import ConfigError, ParameterError, UnknownPresetError
from rattle_sim.model import units
from rattle_sim.model.conditions import CONDITIONS
from rattle_sim.model.driveline import Coupling, Driveline, Inertia
from rattle_sim.model.engine import DragTable, EngineMap, TorqueProfile
from rattle_sim.model.laws import ClutchDamper, GearMesh, LinearShaft
from rattle_sim.model.schema import speed_key, validate_preset

#: The presets shipped with rattle_sim.
PRESET_NAMES = ('clutch_a', 'clutch_b', 'clutch_c', 'clutch_modified', 'dmf', 'five_speed')


#: Readings of the two inertias whose labels the paper swaps (MODEL_NOTES §2).
INERTIA_READINGS = ('corrected', 'as_printed')

_COMMON_FILE = 'driveline.yaml'


def available_presets() -> list:
    """Return the names of the shipped presets."""
    return list(PRESET_NAMES)


def read_yaml(source: Union[str, Path], text: Union[str, None] = None) -> dict:
    """Parse a YAML mapping, turning every failure into a one-line ConfigError.

    :param source: file path (read unless ``text`` is given); used in messages
    :param text: the YAML text, if already read
    """
    data = validation.read_yaml(source, text)
    if not isinstance(data, dict):
        raise ConfigError(f'{source}: expected a mapping at the top level, '
                          f'got {type(data).__name__}')
    return data


def _shipped_text(filename: str) -> str:
    return resources.files('rattle_sim').joinpath('data', filename).read_text('utf-8')


def _merge(base: dict, override: Mapping) -> dict:
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _get(data: Mapping, path: str, default: Any = ...) -> Any:
    node: Any = data
    for part in path.split('.'):
        if not isinstance(node, Mapping) or part not in node:
            if default is not ...:
                return default
            raise ParameterError(path, None, 'is missing')
        node = node[part]
    return node


def _as_float(path: str, value: Any) -> float:
    # PyYAML reads '1e4' (no dot, no exponent sign) as a string; accept numeric strings.
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ParameterError(path, value, 'must be a number')
    try:
        number = float(value)
    except ValueError:
        raise ParameterError(path, value, 'must be a number') from None
    if not math.isfinite(number):
        raise ParameterError(path, value, 'must be finite')
    return number


def _number(data: Mapping, path: str, default: Any = ...) -> float:
    return _as_float(path, _get(data, path, default))


def _numbers(data: Mapping, path: str) -> list:
    values = _get(data, path)
    if not isinstance(values, (list, tuple)) or not values:
        raise ParameterError(path, values, 'must be a non-empty list of numbers')
    return [_as_float(f'{path}[{i}]', v) for i, v in enumerate(values)]


def _negative_side(data: Mapping, path: str) -> list:
    angles = _numbers(data, path)
    for i, a in enumerate(angles):
        if a > 0.0:
            raise ParameterError(f'{path}[{i}]', a,
                                 'negative-side angles are written as negative degrees')
    return [-a for a in angles]


#: SI field of ClutchDamper -> key of the preset file, for error messages in file terms.
_DAMPER_KEYS = {'stiffness': 'stiffness_kgfm_per_deg', 'hysteresis': 'hysteresis_kgfm',
                'positive_angles': 'positive_angles_deg', 'negative_angles': 'negative_angles_deg'}


def _in_file_terms(exc: ParameterError, data: Mapping, path: str) -> ParameterError:
    """Return ``exc`` naming the preset-file key and the value as written there."""
    name, _, index = exc.field.partition('[')
    key = _DAMPER_KEYS.get(name)
    if key is None:
        return exc.within(path)
    value = _get(data, f'{path}.{key}', None)
    if index and isinstance(value, (list, tuple)):
        i = int(index.rstrip(']'))
        value = value[i] if i < len(value) else value
    return ParameterError(f'{path}.{key}' + (f'[{index}' if index else ''), value, exc.reason)


def _staged_damper(data: Mapping, path: str, sigma: float,
                   stopper: Union[Mapping, None] = None) -> ClutchDamper:
    preload = _get(data, f'{path}.preload', {}) or {}
    kwargs = {}
    if stopper:
        kwargs['stopper_stiffness'] = units.kgfm_per_deg_to_nm_per_rad(
            _number(stopper, 'stiffness_kgfm_per_deg'))
        if 'negative_angle_deg' in stopper:
            kwargs['stopper_negative'] = units.deg_to_rad(
                -_number(stopper, 'negative_angle_deg'))
        if 'positive_angle_deg' in stopper:
            kwargs['stopper_positive'] = units.deg_to_rad(_number(stopper, 'positive_angle_deg'))
    stiffness = [units.kgfm_per_deg_to_nm_per_rad(k)
                 for k in _numbers(data, f'{path}.stiffness_kgfm_per_deg')]
    hysteresis = [units.kgfm_to_nm(h) for h in _numbers(data, f'{path}.hysteresis_kgfm')]
    positive = [units.deg_to_rad(a) for a in _numbers(data, f'{path}.positive_angles_deg')]
    negative = [units.deg_to_rad(a)
                for a in _negative_side(data, f'{path}.negative_angles_deg')]
    try:
        preloads = {name: f(_number(preload, key, 0.0)) for name, key, f in (
            ('preload_positive', 'positive_kgfm', units.kgfm_to_nm),
            ('preload_negative', 'negative_kgfm', units.kgfm_to_nm),
            ('preload_angle', 'angle_deg', units.deg_to_rad))}
    except ParameterError as exc:
        raise exc.within(f'{path}.preload') from None
    try:
        return ClutchDamper(stiffness=stiffness, hysteresis=hysteresis,
                            positive_angles=positive, negative_angles=negative, sigma=sigma,
                            **preloads, **kwargs)
    except ParameterError as exc:
        raise _in_file_terms(exc, data, path) from None


def _shaft(data: Mapping, key: str) -> LinearShaft:
    value = _number(data, key)
    try:
        return LinearShaft(value)
    except ParameterError as exc:
        raise ParameterError(key, value, exc.reason) from None


def _profile(entry: Any, path: str) -> TorqueProfile:
    if not isinstance(entry, Mapping):
        raise ParameterError(path, entry, 'must be a mapping with mean, amplitudes, phases')
    try:
        return TorqueProfile(_number(entry, 'mean'), _numbers(entry, 'amplitudes'),
                             _numbers(entry, 'phases'))
    except ParameterError as exc:
        raise exc.within(path) from None


def _by_speed(data: Mapping, path: str) -> dict:
    """Return ``{speed [rpm]: (entry, dotted path)}`` for a table keyed by engine speed."""
    table = _get(data, path)
    if not isinstance(table, Mapping) or not table:
        raise ParameterError(path, table, 'must map engine speeds [rpm] to entries')
    result = {}
    for speed, entry in table.items():
        try:
            result[speed_key(speed)] = (entry, f'{path}.{speed}')
        except ValueError:
            raise ParameterError(path, speed, 'keys must be engine speeds [rpm]') from None
    return result


@dataclass(frozen=True)
class GearPair:
    """A gear pair of a preset's gearbox, in SI.

    :param name: the pair's name (its coupling is ``<name>_mesh``, its loose gear
        ``<name>_gear``)
    :param driving_radius: pitch radius of the gear on the input shaft [m]
    :param driven_radius: pitch radius of the gear it drives [m]
    :param inertia: the driven gear's inertia when the pair is loose [kg·m²] (None: not
        given; the engaged pair's driven gear is part of the output shaft)
    :param backlash: total backlash [m]
    :param stiffness: mesh stiffness [N/m]
    :param damping_scale: multiplier of zeta while the pair is loose
    :param drag: ``{engine speed [rpm]: drag [N·m]}`` of the loose gear, or None: a
        gearbox's pair without drag, the paper's unloaded pair with the drag table's
        ``unloaded_gear``
    """

    name: str
    driving_radius: float
    driven_radius: float
    inertia: Union[float, None]
    backlash: float
    stiffness: float
    damping_scale: float
    drag: Union[Mapping, None] = None

    @property
    def coupling_name(self) -> str:
        """Return the name of the pair's mesh coupling."""
        return f'{self.name}_mesh'

    @property
    def inertia_name(self) -> str:
        """Return the name of the pair's driven gear as a loose inertia."""
        return f'{self.name}_gear'


@dataclass(frozen=True)
class Preset:
    """A resolved preset: driveline structure, engine map, drags and damping defaults.

    :param name: preset name or file path
    :param description: one-line description
    :param inertia_reading: ``corrected`` or ``as_printed`` (MODEL_NOTES §2)
    :param data: the merged raw data (paper units), for display
    """

    name: str
    description: str
    inertia_reading: str
    data: Mapping

    def __post_init__(self) -> None:
        """Build everything once, so that errors surface at load time."""
        for condition in CONDITIONS:
            self.driveline(condition)
        self.engine_map()
        self.drag_table()
        self.damping_defaults()

    @property
    def flywheel(self) -> str:
        """Return ``single_mass`` or ``dual_mass``."""
        value = _get(self.data, 'flywheel', 'single_mass')
        if value not in ('single_mass', 'dual_mass'):
            raise ParameterError('flywheel', value, "must be 'single_mass' or 'dual_mass'")
        return value

    def _inertias(self) -> dict:
        values = _get(self.data, 'inertias_kg_m2')
        if not isinstance(values, Mapping):
            raise ParameterError('inertias_kg_m2', values, 'must be a mapping')
        inertias = {}
        for name in ('flywheel', 'hub', 'input_shaft', 'unloaded_gear', 'output_shaft',
                     'vehicle'):
            if name not in values:
                raise ParameterError(f'inertias_kg_m2.{name}', None, 'is missing')
            inertias[name] = values[name]
        if self.inertia_reading == 'as_printed':
            a, b = _get(self.data, 'as_printed_swap')
            inertias[a], inertias[b] = inertias[b], inertias[a]
        return inertias

    def driveline(self, condition: str) -> Driveline:
        """Return the driveline for ``condition`` (coast adds the clutch stopper).

        :param condition: ``wot`` or ``coast``
        """
        if condition not in CONDITIONS:
            raise ParameterError('condition', condition, f'must be one of {list(CONDITIONS)}')
        d = self.data
        inertia = self._inertias()
        sigma_c = _number(d, 'clutch_smoothing')
        stopper = _get(d, 'coast_stopper', None) if condition == 'coast' else None
        pairs, gear = self.gear_pairs()
        drag_signs = {k: float(v) for k, v in _get(d, 'drag_signs').items()}
        loose = [p for p in pairs if p.name != gear]
        if self.has_gearbox:  # the loose gears of a gearbox drag as the paper's unloaded gear
            sign = -drag_signs.get('input_shaft', -1.0)
            drag_signs = {k: v for k, v in drag_signs.items() if k != 'unloaded_gear'}
            drag_signs.update({p.inertia_name: sign for p in loose})
        meshes = []
        for p in pairs:
            try:
                law = GearMesh(p.stiffness, p.backlash, _number(d, 'gear_mesh.smoothing_per_m'))
            except ParameterError as exc:
                key = {'stiffness': 'stiffness_n_per_m', 'backlash': 'backlash_mm',
                       'sigma': 'smoothing_per_m'}.get(exc.field, exc.field)
                raise ParameterError(f'gear_mesh.{key}', _get(d, f'gear_mesh.{key}', exc.value),
                                     exc.reason) from None
            driven = 'output_shaft' if p.name == gear else p.inertia_name
            meshes.append(Coupling(p.coupling_name, law,
                                   {'input_shaft': p.driving_radius, driven: p.driven_radius},
                                   **({} if p.name == gear else
                                      {'damping_scale': p.damping_scale})))
        tail = [Coupling('input_shaft', _shaft(d, 'input_shaft_stiffness_n_m_per_rad'),
                         {'hub': 1.0, 'input_shaft': -1.0})] + meshes + [
            Coupling('drive_shaft', _shaft(d, 'drive_shaft_stiffness_n_m_per_rad'),
                     {'output_shaft': 1.0, 'vehicle': -1.0})]
        rest = ([Inertia('hub', inertia['hub']), Inertia('input_shaft', inertia['input_shaft'])]
                + [Inertia(p.inertia_name, p.inertia) for p in loose]
                + [Inertia(n, inertia[n]) for n in ('output_shaft', 'vehicle')])
        labels = {p.name: p.coupling_name for p in pairs}
        roles = {'engaged_mesh': labels[gear]}
        if loose:
            roles['unloaded_mesh'] = loose[0].coupling_name
        if self.flywheel == 'single_mass':
            head = [Coupling('clutch_damper', _staged_damper(d, 'clutch', sigma_c, stopper),
                             {'flywheel': 1.0, 'hub': -1.0})]
            return Driveline('smf', tuple([Inertia('flywheel', inertia['flywheel'])] + rest),
                             self._own_ratios(head + tail), 'flywheel', drag_signs,
                             dict(roles, clutch='clutch_damper', damper='clutch_damper'),
                             labels)
        fraction = _number(d, 'dual_mass_flywheel.primary_fraction')
        if not 0.0 < fraction < 1.0:
            raise ParameterError('dual_mass_flywheel.primary_fraction', fraction,
                                 'must lie strictly between 0 and 1')
        flywheel = Inertia('flywheel', inertia['flywheel']).value
        head = [
            Coupling('dmf_spring', _staged_damper(d, 'dmf_spring', sigma_c, stopper),
                     {'flywheel_primary': 1.0, 'flywheel_secondary': -1.0}),
            Coupling('clutch_damper', _shaft(d, 'clutch_stiffness_n_m_per_rad'),
                     {'flywheel_secondary': 1.0, 'hub': -1.0}),
        ]
        masses = [Inertia('flywheel_primary', fraction * flywheel),
                  Inertia('flywheel_secondary', (1.0 - fraction) * flywheel)]
        return Driveline('dmf', tuple(masses + rest), self._own_ratios(head + tail),
                         'flywheel_primary', drag_signs,
                         dict(roles, clutch='clutch_damper', damper='dmf_spring'), labels)

    @property
    def has_gearbox(self) -> bool:
        """Return True if the preset writes its own ``gearbox`` (not the paper's two pairs)."""
        return _get(self.data, 'gearbox', None) is not None

    def gear_pairs(self) -> tuple:
        """Return the gearbox: its pairs (:class:`GearPair`, in order) and the engaged one's name.

        A preset without ``gearbox`` has the paper's two pairs, ``engaged`` (3rd) and
        ``unloaded`` (5th), from ``gear_radii_mm``, ``gear_mesh`` and the
        ``unloaded_gear`` inertia.
        """
        d = self.data
        backlash = units.mm_to_m(_number(d, 'gear_mesh.backlash_mm'))
        stiffness = _number(d, 'gear_mesh.stiffness_n_per_m')
        loose_scale = _number(d, 'damping.unloaded_mesh_scale')
        box = _get(d, 'gearbox', None)
        if not self.has_gearbox:
            r = {k: units.mm_to_m(_number(d, f'gear_radii_mm.{k}')) for k in
                 ('engaged_input', 'engaged_output', 'unloaded_input', 'unloaded_output')}
            return ((GearPair('engaged', r['engaged_input'], r['engaged_output'], None,
                              backlash, stiffness, 1.0),
                     GearPair('unloaded', r['unloaded_input'], r['unloaded_output'],
                              self._inertias()['unloaded_gear'], backlash, stiffness,
                              loose_scale)), 'engaged')
        centre = _get(box, 'centre_distance_mm', None)
        pairs = []
        for i, p in enumerate(box['pairs']):
            if 'ratio' in p:
                ratio = _number(p, 'ratio')
                radii = (centre / (1.0 + ratio), centre * ratio / (1.0 + ratio))
            else:
                radii = (_number(p, 'driving_radius_mm'), _number(p, 'driven_radius_mm'))
            drag = p.get('drag_nm')
            pairs.append(GearPair(
                p['name'], units.mm_to_m(radii[0]), units.mm_to_m(radii[1]),
                p.get('inertia_kg_m2'),
                units.mm_to_m(_number(p, 'backlash_mm')) if 'backlash_mm' in p else backlash,
                _number(p, 'stiffness_n_per_m', stiffness),
                _number(p, 'damping_scale', loose_scale),
                None if drag is None else {speed_key(k): float(v) for k, v in drag.items()}))
        return tuple(pairs), box['gear']

    def _own_ratios(self, couplings: list) -> tuple:
        """Return ``couplings`` with their own damping ratios (``damping.coupling_ratios``)."""
        own = _get(self.data, 'damping.coupling_ratios', None) or {}
        return tuple(replace(c, damping_ratio=_as_float(f'damping.coupling_ratios.{c.name}',
                                                        own[c.name]))
                     if c.name in own else c for c in couplings)

    def engine_map(self) -> EngineMap:
        """Return the engine torque tables (Tables 2 and 5)."""
        d = self.data
        wot = {s: _profile(*e) for s, e in _by_speed(d, 'engine.wot').items()}
        reference = {s: _profile(*e) for s, e in _by_speed(d, 'engine.coast_reference').items()}
        return EngineMap(wot, _profile(_get(d, 'engine.idle'), 'engine.idle'), reference,
                         int(_number(d, 'engine.cylinders')), int(_number(d, 'engine.strokes')))

    def drag_table(self) -> DragTable:
        """Return the drag torque table (Table 3) [N·m]."""
        table = {}
        for speed, (entry, path) in _by_speed(self.data, 'drag_torques').items():
            if not isinstance(entry, Mapping):
                raise ParameterError(path, entry, 'must map inertia names to drags [N m]')
            table[speed] = {name: _number(entry, name) for name in entry}
            for name, value in table[speed].items():
                if value < 0.0:
                    raise ParameterError(f'{path}.{name}', value,
                                         'drag magnitudes must not be negative '
                                         '(their directions are in drag_signs)')
        if self.has_gearbox:
            pairs, gear = self.gear_pairs()
            for p in pairs:
                for speed, row in table.items():
                    row.pop('unloaded_gear', None)
                    if p.name != gear:
                        row[p.inertia_name] = 0.0 if p.drag is None else p.drag[speed]
        return DragTable(table)

    def damping_defaults(self) -> float:
        """Return the default damping ratio zeta."""
        zeta = _number(self.data, 'damping.ratio')
        if zeta < 0.0:
            raise ParameterError('damping.ratio', zeta, 'must not be negative')
        return zeta


def load_preset(name: str, *, inertia_reading: str = 'corrected',
                overrides: Union[Mapping, None] = None) -> Preset:
    """Load a shipped preset by name, or a preset file by path.

    :param name: one of :data:`PRESET_NAMES`, or the path of a YAML preset file
    :param inertia_reading: ``corrected`` (default) or ``as_printed``
    :param overrides: extra values merged over the preset (paper units)
    :raises UnknownPresetError: if ``name`` is neither a preset nor a file
    :raises ConfigError: if a file cannot be read or parsed
    :raises ParameterError: if a value is invalid
    """
    if inertia_reading not in INERTIA_READINGS:
        raise ParameterError('inertia_reading', inertia_reading,
                             f'must be one of {list(INERTIA_READINGS)}')
    common = read_yaml(f'data/{_COMMON_FILE}', _shipped_text(_COMMON_FILE))
    source = None
    if name in PRESET_NAMES:
        specific = read_yaml(f'data/{name}.yaml', _shipped_text(f'{name}.yaml'))
    elif str(name).endswith(('.yaml', '.yml')) or Path(name).exists():
        source = str(name)
        specific = read_yaml(source)
        if not specific:
            raise ConfigError(f'{source}: empty preset file: it needs at least its clutch '
                              '(or dmf_spring)')
    else:
        raise UnknownPresetError(f'unknown preset {name!r}; choose one of '
                                 f'{", ".join(PRESET_NAMES)} or give a YAML file path')
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ParameterError('overrides', overrides, 'must be a mapping')
    data = _merge(_merge(common, specific), overrides or {})
    # One schema, before anything is converted to SI or constructed.
    validate_preset(data, source=source)
    description = str(data.get('description', name))
    return Preset(str(name), description, inertia_reading, data)


def preset_from_data(name: str, data: Mapping, inertia_reading: str) -> Preset:
    """Return the preset of merged ``data``, validated by the preset schema as load_preset does.

    :param name: the preset's name (or file) as the study writes it
    :param data: merged preset data, in the paper's units
    :param inertia_reading: ``corrected`` or ``as_printed``
    :raises ParameterError: naming the preset field and the value
    """
    validate_preset(data)
    return Preset(name, str(data.get('description', name)), inertia_reading, data)
