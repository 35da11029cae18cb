"""The schema of preset data and of every value that crosses the boundary, with its bounds.

A preset (``data/driveline.yaml`` merged with a preset file and any
overrides) is validated by :func:`validate_preset` in the paper's units, as
written, before anything is converted to SI or constructed: the dataclasses of
:mod:`rattle_sim.model` never see bad data.  A failure is one
:class:`~rattle_sim.errors.ParameterError` naming the field path in the file's
own terms (``clutch.stiffness_kgfm_per_deg[2]``, ``engine.wot.1800.mean``) and
the value as written.

Two layers, one schema:

* the pydantic models below check structure, types and each value's bounds
  (a number where a number belongs, a mapping where a mapping belongs, no
  unknown keys, finite values inside the bounds of this module);
* their ``check`` methods then apply the rules that relate several values
  (lengths per stage, sorted transition angles, the stopper beyond the last
  transition, engine speeds as table keys, drag rows naming the same inertias).

Numbers: an int is accepted where a float is declared (``36`` reads as 36.0 mm);
booleans, strings (a quoted ``'3.27'`` too), lists and mappings are refused, and
so are NaN and inf.  (:func:`rattle_sim.validation.read_yaml` reads ``2.7e8`` and
``1e4`` as numbers, as YAML 1.2 does; PyYAML alone would read them as strings.)

Bounds are generous but physical: each admits every real passenger-car and
truck driveline by a wide margin, and refuses a zero where a division follows,
a value that is certainly a unit mistake (a phase in degrees, a torque in
N·mm), or one that makes the equations meaningless.  They are named constants
(units in the name) so that other boundaries (the command line, the node's
parameters, the ``/engine_torque_profile`` topic, study files) reuse them, and
annotated types (:data:`EngineSpeedRpm`, :data:`DampingRatio`, ...) that carry
them into any pydantic model.
"""

import difflib
import math
import re
from typing import Annotated, Any, Dict, List, Literal, Mapping, Optional, Sequence, Tuple, Union

import pydantic
from pydantic import AfterValidator, BeforeValidator, ConfigDict, Field

from rattle_sim.errors import InputError, ParameterError
from rattle_sim.validation import field_path, validate

__all__ = [
    'AMPLITUDE_MAX_NM', 'ANGLE_MAX_DEG', 'BACKLASH_MAX_MM', 'BACKLASH_MIN_MM', 'BAND_MAX_HZ',
    'BAND_MIN_HZ', 'CLUTCH_SMOOTHING_MAX', 'CLUTCH_SMOOTHING_MIN', 'CLUTCH_STAGES_MAX',
    'CLUTCH_STIFFNESS_MAX_KGFM_PER_DEG', 'CLUTCH_TORQUE_MAX_KGFM', 'COUPLING_NAMES',
    'CYLINDERS_MAX',
    'CYLINDERS_MIN', 'DAMPING_RATIO_MAX', 'DAMPING_SCALE_MAX', 'DRAG_MAX_NM',
    'ENGINE_SPEED_MAX_RPM', 'ENGINE_SPEED_MIN_RPM', 'GEAR_PAIRS_MAX', 'GEAR_RADIUS_MAX_MM',
    'GEAR_RADIUS_MIN_MM', 'GEAR_RATIO_MAX', 'GEAR_RATIO_MIN',
    'HARMONICS_MAX', 'INERTIA_MAX_KG_M2', 'INERTIA_MIN_KG_M2', 'INERTIA_NAMES',
    'MESH_SMOOTHING_MAX_PER_M', 'MESH_SMOOTHING_MIN_PER_M', 'MESH_STIFFNESS_MAX_N_PER_M',
    'MESH_STIFFNESS_MIN_N_PER_M', 'PHASE_MAX_RAD', 'PRIMARY_FRACTION_MAX',
    'PRIMARY_FRACTION_MIN', 'REPEAT_MAX', 'RTOL_MAX', 'RTOL_MIN', 'SAMPLE_RATE_MAX_HZ',
    'SAMPLE_RATE_MIN_HZ', 'SHAFT_STIFFNESS_MAX_N_M_PER_RAD', 'SHAFT_STIFFNESS_MIN_N_M_PER_RAD',
    'SIMULATED_DURATION_MAX_S', 'STROKES', 'TOLERANCE_MAX', 'TORQUE_MAX_NM',
    'WINDOW_CYCLES_MAX', 'WINDOW_CYCLES_MIN', 'WINDOW_SAMPLES_MAX',
    'Amplitude', 'BandHz', 'DampingRatio', 'EngineSpeedRpm', 'GearboxData', 'GearPairData',
    'Phase', 'PresetData',
    'ProfileData', 'RelativeTolerance', 'Repeat', 'SampleRateHz', 'SimulatedDuration',
    'StagedDamperData', 'Throttle', 'Tolerance', 'Torque', 'WindowCycles',
    'integer', 'number', 'quantity', 'speed_key', 'torque_profile_values', 'validate_preset',
]

# Bounds ---------------------------------------------------------------------------------------
# Inertias and shafts.

#: Smallest inertia [kg·m²]: a 20 mm steel pinion 10 mm wide has 2e-5 kg·m²; a zero
#: inertia divides the equations of motion.
INERTIA_MIN_KG_M2 = 1.0e-7
#: Largest inertia [kg·m²]: a 40 t truck on 0.5 m wheels is 1e4 kg·m² at the wheels
#: (the paper's vehicle: 3.27 kg·m²).
INERTIA_MAX_KG_M2 = 1.0e4
#: Smallest torsional shaft stiffness [N·m/rad] (input shaft, drive shaft, the DMF's clutch):
#: the static twist is the torque divided by it (the paper's softest: 663 N·m/rad).
SHAFT_STIFFNESS_MIN_N_M_PER_RAD = 1.0
#: Largest torsional shaft stiffness [N·m/rad] (the paper's stiffest: 1e4 N·m/rad).
SHAFT_STIFFNESS_MAX_N_M_PER_RAD = 1.0e8
#: Primary share of the flywheel inertia in a dual-mass flywheel, open ends excluded by
#: these bounds (the paper: 0.7).
PRIMARY_FRACTION_MIN = 0.01
#: See :data:`PRIMARY_FRACTION_MIN`.
PRIMARY_FRACTION_MAX = 0.99

# The clutch damper (and the DMF spring), in the paper's units.

#: Largest clutch stage or stopper stiffness [kgf·m/deg] (5.6e6 N·m/rad; the paper's
#: stiffest, the stopper: 13.08 kgf·m/deg).
CLUTCH_STIFFNESS_MAX_KGFM_PER_DEG = 1.0e4
#: Largest clutch hysteresis width or preload magnitude [kgf·m] (9.8e4 N·m, about
#: :data:`TORQUE_MAX_NM`; the paper's largest: 2.7 kgf·m).
CLUTCH_TORQUE_MAX_KGFM = 1.0e4
#: Largest transition, stopper or preload angle magnitude [deg]: a quarter turn (the
#: paper's widest: 36.5 deg).
ANGLE_MAX_DEG = 90.0
#: Most stiffness stages of one damper (the paper's: 1 to 4).
CLUTCH_STAGES_MAX = 16
#: Clutch smoothing factor sigma_c [1/rad and s/rad] (the paper: 1e3, §3.2); it must be
#: positive: the steps are tanh(sigma_c delta).
CLUTCH_SMOOTHING_MIN = 1.0
#: See :data:`CLUTCH_SMOOTHING_MIN`.
CLUTCH_SMOOTHING_MAX = 1.0e6

# Gears.

#: Smallest mesh stiffness [N/m]: the mesh force divides by it (the paper: 2.7e8 N/m).
MESH_STIFFNESS_MIN_N_PER_M = 1.0e5
#: Largest mesh stiffness [N/m].
MESH_STIFFNESS_MAX_N_PER_M = 1.0e11
#: Smallest backlash [mm]: zero is a pair without play.
BACKLASH_MIN_MM = 0.0
#: Largest backlash [mm] (the paper: 0.1 mm).
BACKLASH_MAX_MM = 5.0
#: Smallest pitch radius [mm]: the mesh displacement is radius times angle; zero
#: decouples the gear (the paper's: 35.5 to 46 mm).
GEAR_RADIUS_MIN_MM = 1.0
#: Largest pitch radius [mm].
GEAR_RADIUS_MAX_MM = 1000.0
#: Smallest gear ratio (driven over driving radius) of a pair given by its ratio (the
#: paper's 5th: 0.78; a real overdrive: about 0.6).
GEAR_RATIO_MIN = 0.1
#: Largest gear ratio of a pair (the paper's 3rd: 1.30; a real 1st: about 3.8).
GEAR_RATIO_MAX = 10.0
#: Most gear pairs of a gearbox (``gearbox.pairs``): the engaged one and the loose ones
#: (a six-speed box with a reverse idler has seven).
GEAR_PAIRS_MAX = 16
#: Mesh smoothing factor sigma_g [1/m] (the paper: 1e10, §3.3); it must be positive.
MESH_SMOOTHING_MIN_PER_M = 1.0e3
#: See :data:`MESH_SMOOTHING_MIN_PER_M`.
MESH_SMOOTHING_MAX_PER_M = 1.0e14

# Damping.

#: Largest damping ratio zeta per coupling (critical damping; the default, calibrated: 0.124).
DAMPING_RATIO_MAX = 1.0
#: Largest multiplier of zeta for one coupling (the unloaded mesh: 0.2).
DAMPING_SCALE_MAX = 10.0

# The engine and the loads.

#: Fewest cylinders: with none the engine never fires, and the window length
#: (cycles / firing frequency) divides by zero.
CYLINDERS_MIN = 1
#: Most cylinders (the largest production engines have 16).
CYLINDERS_MAX = 16
#: Strokes per working cycle.
STROKES = (2, 4)
#: Lowest engine speed of a table key or a command-line speed [rev/min].
ENGINE_SPEED_MIN_RPM = 100.0
#: Highest engine speed [rev/min].
ENGINE_SPEED_MAX_RPM = 20000.0
#: Largest magnitude of an engine torque: the mean and each harmonic amplitude [N·m]
#: (the paper's largest: 589.6 N·m; a 40 t truck engine gives about 3e3 N·m).
TORQUE_MAX_NM = 1.0e5
#: Largest harmonic amplitude [N·m] (= :data:`TORQUE_MAX_NM`); amplitudes are >= 0.
AMPLITUDE_MAX_NM = TORQUE_MAX_NM
#: Largest phase magnitude [rad]: a full turn; more is almost surely degrees.
PHASE_MAX_RAD = 2.0 * math.pi
#: Most harmonics of one torque profile (each costs one cosine per right-hand side).
HARMONICS_MAX = 1000
#: Largest drag torque magnitude [N·m] (= :data:`TORQUE_MAX_NM`; the paper's: 189 N·m).
DRAG_MAX_NM = TORQUE_MAX_NM

# Runs (command line, studies).

#: Firing cycles per steady-state or diagnostics window.
WINDOW_CYCLES_MIN = 1
#: See :data:`WINDOW_CYCLES_MIN`.
WINDOW_CYCLES_MAX = 1000
#: Relative steady-state tolerance: in (0, TOLERANCE_MAX), open ends (the default: 0.005).
TOLERANCE_MAX = 1.0
#: Longest simulated duration of one run [s] (an hour; a cell reaches steady state in
#: under 10 s).
SIMULATED_DURATION_MAX_S = 3600.0
#: Tightest integrator relative tolerance (the accuracy reference uses 1e-10).
RTOL_MIN = 1.0e-12
#: Loosest integrator relative tolerance (the default: 1e-6).
RTOL_MAX = 1.0e-2
#: Lowest output sample rate [Hz].
SAMPLE_RATE_MIN_HZ = 100.0
#: Highest output sample rate [Hz] (the default: 1e5 Hz).
SAMPLE_RATE_MAX_HZ = 1.0e7
#: Lowest measurement band of a band-limited P-P [Hz]; it must also lie below the
#: Nyquist frequency of the sample rate.
BAND_MIN_HZ = 1.0
#: Highest measurement band [Hz] (the Nyquist frequency of :data:`SAMPLE_RATE_MAX_HZ`).
BAND_MAX_HZ = 0.5 * SAMPLE_RATE_MAX_HZ
#: Most samples in one window (cycles / firing frequency x sample rate): about 1 GB of rows.
WINDOW_SAMPLES_MAX = 5_000_000
#: Most repeats of a benchmark cell.
REPEAT_MAX = 100

#: The inertias of a preset file (``inertias_kg_m2``), in state order.
INERTIA_NAMES = ('flywheel', 'hub', 'input_shaft', 'unloaded_gear', 'output_shaft', 'vehicle')

#: The inertias of each flywheel configuration (what drags and drag signs may name).
_CONFIGURATION_INERTIAS = {
    'single_mass': INERTIA_NAMES,
    'dual_mass': ('flywheel_primary', 'flywheel_secondary') + INERTIA_NAMES[1:],
}

#: The couplings of each flywheel configuration (what ``damping.coupling_ratios`` may name).
COUPLING_NAMES = {
    'single_mass': ('clutch_damper', 'input_shaft', 'engaged_mesh', 'unloaded_mesh',
                    'drive_shaft'),
    'dual_mass': ('dmf_spring', 'clutch_damper', 'input_shaft', 'engaged_mesh',
                  'unloaded_mesh', 'drive_shaft'),
}

_DECIMAL = re.compile(r'[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?')


# Value types ----------------------------------------------------------------------------------

def number(value: Any) -> float:
    """Return ``value`` as a finite float: an int or a float.

    :raises ValueError: for a bool, a string or any other type, NaN and inf
    """
    if isinstance(value, bool):
        raise InputError('must be a number, not a boolean')
    if not isinstance(value, (int, float)):
        raise InputError('must be a number')
    value = float(value)
    if not math.isfinite(value):
        raise InputError('must be finite')
    return value


def integer(value: Any) -> int:
    """Return ``value`` as an int: an int or an integral float.

    :raises ValueError: for a bool, a fractional number or anything else
    """
    if isinstance(value, bool):
        raise InputError('must be an integer, not a boolean')
    if isinstance(value, int):
        return value
    try:
        x = number(value)
    except ValueError:
        raise InputError('must be an integer') from None
    if x != math.floor(x):
        raise InputError('must be an integer')
    return int(x)


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool, unit: str) -> str:
    unit = f' {unit}' if unit else ''
    return f'{"(" if lo_open else "["}{lo:g}, {hi:g}{")" if hi_open else "]"}{unit}'


def quantity(lo: float, hi: float, unit: str = '', *, lo_open: bool = False,
             hi_open: bool = False, parse=number) -> Any:
    """Return an annotated type: a finite number in [lo, hi] (or open ends), in ``unit``.

    :param lo: lower bound
    :param hi: upper bound
    :param unit: unit shown in the message, e.g. ``'kg m^2'``
    :param lo_open: exclude ``lo``
    :param hi_open: exclude ``hi``
    :param parse: :func:`number` or :func:`integer`
    """
    where = _interval(lo, hi, lo_open, hi_open, unit)

    def check(value):
        if (value <= lo if lo_open else value < lo) or (value >= hi if hi_open else value > hi):
            raise InputError(f'must lie in {where}')
        return value
    return Annotated[int if parse is integer else float, BeforeValidator(parse),
                     AfterValidator(check)]


def _magnitude(limit: float, unit: str, symbol: str) -> Any:
    def check(value: float) -> float:
        if abs(value) > limit:
            raise InputError(f'|{symbol}| must not exceed {limit:g} {unit}')
        return value
    return Annotated[float, BeforeValidator(number), AfterValidator(check)]


def _negative_angle(value: float) -> float:
    if value > 0.0:
        raise InputError('negative-side angles are written as negative degrees (Table 1), '
                         'e.g. -8.5')
    if value < -ANGLE_MAX_DEG:
        raise InputError(f'must lie in [{-ANGLE_MAX_DEG:g}, 0] deg')
    return value


#: A mass moment of inertia [kg·m²].
Inertia = quantity(INERTIA_MIN_KG_M2, INERTIA_MAX_KG_M2, 'kg m^2')
#: A torsional shaft stiffness [N·m/rad].
ShaftStiffness = quantity(SHAFT_STIFFNESS_MIN_N_M_PER_RAD, SHAFT_STIFFNESS_MAX_N_M_PER_RAD,
                          'N m/rad')
#: A clutch stage stiffness [kgf·m/deg]; zero is a free stage.
StageStiffness = quantity(0.0, CLUTCH_STIFFNESS_MAX_KGFM_PER_DEG, 'kgf m/deg')
#: A clutch stopper stiffness [kgf·m/deg].
StopperStiffness = quantity(0.0, CLUTCH_STIFFNESS_MAX_KGFM_PER_DEG, 'kgf m/deg', lo_open=True)
#: A hysteresis loop width [kgf·m].
Hysteresis = quantity(0.0, CLUTCH_TORQUE_MAX_KGFM, 'kgf m')
#: A preload torque [kgf·m], either sign.
PreloadTorque = _magnitude(CLUTCH_TORQUE_MAX_KGFM, 'kgf m', 'T_Pr')
#: A positive-side transition or stopper angle [deg].
PositiveAngle = quantity(0.0, ANGLE_MAX_DEG, 'deg')
#: A negative-side transition or stopper angle [deg], written as a negative number.
NegativeAngle = Annotated[float, BeforeValidator(number), AfterValidator(_negative_angle)]
#: The preload transition angle phi_Pr [deg], either sign.
PreloadAngle = _magnitude(ANGLE_MAX_DEG, 'deg', 'phi_Pr')
#: The clutch smoothing factor sigma_c [1/rad, s/rad].
ClutchSmoothing = quantity(CLUTCH_SMOOTHING_MIN, CLUTCH_SMOOTHING_MAX, '1/rad')
#: A mesh stiffness [N/m].
MeshStiffness = quantity(MESH_STIFFNESS_MIN_N_PER_M, MESH_STIFFNESS_MAX_N_PER_M, 'N/m')
#: A total backlash [mm].
Backlash = quantity(BACKLASH_MIN_MM, BACKLASH_MAX_MM, 'mm')
#: A pitch radius [mm].
GearRadius = quantity(GEAR_RADIUS_MIN_MM, GEAR_RADIUS_MAX_MM, 'mm')
#: A gear ratio: the driven gear's radius over the driving gear's.
GearRatio = quantity(GEAR_RATIO_MIN, GEAR_RATIO_MAX)
#: A shaft centre distance [mm]: the sum of a pair's two pitch radii.
CentreDistance = quantity(2.0 * GEAR_RADIUS_MIN_MM, 2.0 * GEAR_RADIUS_MAX_MM, 'mm')
#: The mesh smoothing factor sigma_g [1/m].
MeshSmoothing = quantity(MESH_SMOOTHING_MIN_PER_M, MESH_SMOOTHING_MAX_PER_M, '1/m')
#: A damping ratio zeta.
DampingRatio = quantity(0.0, DAMPING_RATIO_MAX)
#: A multiplier of the damping ratio.
DampingScale = quantity(0.0, DAMPING_SCALE_MAX)
#: The primary share of a dual-mass flywheel's inertia.
PrimaryFraction = quantity(PRIMARY_FRACTION_MIN, PRIMARY_FRACTION_MAX)
#: A cylinder count.
Cylinders = quantity(CYLINDERS_MIN, CYLINDERS_MAX, parse=integer)
#: An engine speed [rev/min].
EngineSpeedRpm = quantity(ENGINE_SPEED_MIN_RPM, ENGINE_SPEED_MAX_RPM, 'rpm')
#: A throttle between coast (0) and WOT (1).
Throttle = quantity(0.0, 1.0)
#: A mean engine torque T_M [N·m], either sign.
Torque = _magnitude(TORQUE_MAX_NM, 'N m', 'T')
#: A harmonic amplitude T_pi [N·m].
Amplitude = quantity(0.0, AMPLITUDE_MAX_NM, 'N m')
#: A harmonic phase phi_pi [rad].
Phase = _magnitude(PHASE_MAX_RAD, 'rad (a full turn: radians, not degrees)', 'phi')
#: A drag torque magnitude [N·m].
Drag = quantity(0.0, DRAG_MAX_NM, 'N m')
#: Firing cycles per window.
WindowCycles = quantity(WINDOW_CYCLES_MIN, WINDOW_CYCLES_MAX, parse=integer)
#: The relative steady-state tolerance (see :class:`rattle_sim.solve.trace.SteadyState`).
Tolerance = quantity(0.0, TOLERANCE_MAX, lo_open=True, hi_open=True)
#: A simulated duration [s].
SimulatedDuration = quantity(0.0, SIMULATED_DURATION_MAX_S, 's', lo_open=True)
#: An integrator relative tolerance.
RelativeTolerance = quantity(RTOL_MIN, RTOL_MAX)
#: An output sample rate [Hz].
SampleRateHz = quantity(SAMPLE_RATE_MIN_HZ, SAMPLE_RATE_MAX_HZ, 'Hz')
#: A measurement band (low-pass corner) [Hz].
BandHz = quantity(BAND_MIN_HZ, BAND_MAX_HZ, 'Hz', hi_open=True)
#: Runs per benchmark cell.
Repeat = quantity(1, REPEAT_MAX, parse=integer)


def _strokes(value: Any) -> int:
    value = integer(value)
    if value not in STROKES:
        raise InputError(f'must be one of {list(STROKES)}')
    return value


def _drag_sign(value: Any) -> float:
    value = number(value)
    if value not in (-1.0, 1.0):
        raise InputError('must be +1 or -1 (the direction the drag acts in)')
    return value


def _string_keys(value: Any) -> Any:
    """Key a table by the text of its keys (1800 -> '1800'), so paths read engine.wot.1800."""
    if isinstance(value, Mapping):
        return {str(k): v for k, v in value.items()}
    return value


Strokes = Annotated[int, BeforeValidator(_strokes)]
DragSign = Annotated[float, BeforeValidator(_drag_sign)]
InertiaName = Literal[INERTIA_NAMES]


class _Invalid(InputError):
    """A rule across values failed: the path parts inside the data, and why.

    :param parts: path inside the validated data (str keys, int indices)
    :param reason: why
    :param key: the offending item is the key at ``parts`` (an engine speed), not its value
    """

    def __init__(self, parts: Sequence[Union[str, int]], reason: str, *,
                 key: bool = False) -> None:
        super().__init__(reason)
        self.parts = tuple(parts)
        self.reason = reason
        self.key = key


def speed_key(key: Any) -> float:
    """Return a table key as an engine speed [rpm]: a number, or its text (``'1800'``).

    :raises ValueError: for anything else (a bool, a word)
    """
    if isinstance(key, str) and _DECIMAL.fullmatch(key.strip()):
        return number(float(key))
    return number(key)


def _speed_keys(table: Mapping[str, Any], path: tuple) -> None:
    """Check that a table's keys are distinct engine speeds in the bounds [rpm]."""
    seen = {}
    for text in table:
        try:
            speed = speed_key(text)
        except ValueError:
            raise _Invalid(path + (text,), 'keys must be engine speeds [rpm]', key=True) from None
        if not ENGINE_SPEED_MIN_RPM <= speed <= ENGINE_SPEED_MAX_RPM:
            raise _Invalid(path + (text,), 'engine speed keys must lie in '
                           f'[{ENGINE_SPEED_MIN_RPM:g}, {ENGINE_SPEED_MAX_RPM:g}] rpm',
                           key=True)
        if speed in seen:
            raise _Invalid(path + (text,), f'the speed {speed:g} rpm is given twice', key=True)
        seen[speed] = text


# Sections -------------------------------------------------------------------------------------

class _Section(pydantic.BaseModel):
    """A mapping of the preset file: known keys only."""

    model_config = ConfigDict(extra='forbid', frozen=True)


class InertiasData(_Section):
    """``inertias_kg_m2``: the six inertias [kg·m²], each in [1e-7, 1e4]."""

    flywheel: Inertia
    hub: Inertia
    input_shaft: Inertia
    unloaded_gear: Inertia
    output_shaft: Inertia
    vehicle: Inertia


class DualMassData(_Section):
    """``dual_mass_flywheel``: the primary share of the flywheel inertia, in [0.01, 0.99]."""

    primary_fraction: PrimaryFraction


class GearMeshData(_Section):
    """``gear_mesh``: stiffness [N/m] in [1e5, 1e11], backlash [mm] in [0, 5], sigma_g [1/m]."""

    stiffness_n_per_m: MeshStiffness
    backlash_mm: Backlash
    smoothing_per_m: MeshSmoothing


class GearRadiiData(_Section):
    """``gear_radii_mm``: the four pitch radii [mm], each in [1, 1000]."""

    engaged_input: GearRadius
    engaged_output: GearRadius
    unloaded_input: GearRadius
    unloaded_output: GearRadius


#: A gear pair's name: a lower-case identifier (its coupling is ``<name>_mesh``, its loose
#: gear ``<name>_gear``).
_PAIR_NAME = re.compile(r'[a-z][a-z0-9_]*')


def _pair_name(value: Any) -> str:
    if not isinstance(value, str) or not _PAIR_NAME.fullmatch(value):
        raise InputError('must be a lower-case identifier (letters, digits, _), e.g. third')
    return value


PairName = Annotated[str, BeforeValidator(_pair_name)]


class GearPairData(_Section):
    """A gear pair of ``gearbox.pairs``: a gear on the input shaft and the gear it drives.

    ``driving_radius_mm`` and ``driven_radius_mm`` (each in [1, 1000] mm), or ``ratio``
    (driven over driving, in [0.1, 10]) with the gearbox's ``centre_distance_mm``.
    When the pair is loose (not the ``gear`` engaged), its driven gear turns freely on the
    output shaft: ``inertia_kg_m2`` (needed then, in [1e-7, 1e4]) and ``drag_nm`` (its drag
    [N·m] keyed by the engine speeds of ``drag_torques``; none: no drag).
    ``backlash_mm`` and ``stiffness_n_per_m`` default to ``gear_mesh``'s; ``damping_scale``
    multiplies zeta while the pair is loose (default ``damping.unloaded_mesh_scale``; the
    engaged pair uses 1).
    """

    name: PairName
    driving_radius_mm: Optional[GearRadius] = None
    driven_radius_mm: Optional[GearRadius] = None
    ratio: Optional[GearRatio] = None
    inertia_kg_m2: Optional[Inertia] = None
    backlash_mm: Optional[Backlash] = None
    stiffness_n_per_m: Optional[MeshStiffness] = None
    drag_nm: Optional[Annotated[Dict[str, Drag], BeforeValidator(_string_keys)]] = None
    damping_scale: Optional[DampingScale] = None

    def check(self, path: tuple, centre: Optional[float], loose: bool) -> None:
        """Check that the radii are given one way and that a loose pair has its inertia."""
        radii = (self.driving_radius_mm, self.driven_radius_mm)
        if self.ratio is None:
            for key, value in zip(('driving_radius_mm', 'driven_radius_mm'), radii):
                if value is None:
                    raise _Invalid(path + (key,), 'is missing (or give ratio with '
                                   'gearbox.centre_distance_mm)')
        else:
            if any(r is not None for r in radii):
                raise _Invalid(path + ('ratio',), 'give either ratio or the two radii, '
                               'not both')
            if centre is None:
                raise _Invalid(path + ('ratio',), 'needs gearbox.centre_distance_mm (the '
                               'sum of the two radii)')
        if loose and self.inertia_kg_m2 is None:
            raise _Invalid(path + ('inertia_kg_m2',), 'is missing (the pair is loose: its '
                           'driven gear turns freely)')


class GearboxData(_Section):
    """``gearbox``: the gear pairs (at least 1, at most 16) and the one engaged (``gear``).

    Every pair but the engaged one is a loose gear meshing with its driving gear on the
    input shaft.  Without a ``gearbox`` the preset is the paper's: the pairs ``engaged``
    (``gear_radii_mm.engaged_*``, driving the output shaft) and ``unloaded`` (the
    ``unloaded_gear`` inertia).  ``centre_distance_mm`` (optional) is the distance of
    the two shafts, in [2, 2000] mm, that a pair given by its ratio divides.
    """

    gear: PairName
    pairs: List[GearPairData] = Field(min_length=1, max_length=GEAR_PAIRS_MAX)
    centre_distance_mm: Optional[CentreDistance] = None

    def check(self, path: tuple) -> None:
        """Check unique names, the engaged gear among them, and every pair."""
        names = [p.name for p in self.pairs]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise _Invalid(path + ('pairs', i, 'name'), f'the pair {name!r} is given twice')
        if self.gear not in names:
            close = difflib.get_close_matches(self.gear, names, n=1)
            hint = f'did you mean {close[0]!r}?' if close else f'choose from {", ".join(names)}'
            raise _Invalid(path + ('gear',), f'not one of the pairs; {hint}')
        for i, pair in enumerate(self.pairs):
            pair.check(path + ('pairs', i), self.centre_distance_mm, pair.name != self.gear)


class DampingData(_Section):
    """``damping``: the ratio zeta in [0, 1] and the unloaded mesh's multiplier in [0, 10].

    ``coupling_ratios`` (optional) gives couplings their own ratio zeta_j in [0, 1]
    (e.g. from ``rattle-sim calibrate``), used instead of zeta times the multiplier.
    """

    ratio: DampingRatio
    unloaded_mesh_scale: DampingScale
    coupling_ratios: Optional[Dict[str, DampingRatio]] = None


class ProfileData(_Section):
    """A torque profile of Eq. 29: mean [N·m], amplitudes [N·m] and phases [rad].

    |T_M| and each amplitude at most 1e5 N·m (amplitudes >= 0), |phi| at most 2 pi,
    at most 1000 harmonics, one phase per amplitude.
    """

    mean: Torque
    amplitudes: List[Amplitude] = Field(max_length=HARMONICS_MAX)
    phases: List[Phase] = Field(max_length=HARMONICS_MAX)

    def check(self, path: tuple) -> None:
        """Check one phase per amplitude."""
        if len(self.phases) != len(self.amplitudes):
            raise _Invalid(path + ('phases',),
                           f'needs one phase per amplitude ({len(self.amplitudes)})')


#: A table keyed by engine speed [rpm]: at least one entry.
SpeedTable = Annotated[Dict[str, ProfileData], BeforeValidator(_string_keys),
                       Field(min_length=1)]


class EngineData(_Section):
    """``engine``: cylinders in [1, 16], strokes 2 or 4, and the torque tables (Tables 2, 5).

    ``wot`` and ``coast_reference`` are keyed by engine speed [rpm] in [100, 20000].
    """

    cylinders: Cylinders
    strokes: Strokes
    wot: SpeedTable
    idle: ProfileData
    coast_reference: SpeedTable

    def check(self, path: tuple) -> None:
        """Check the speed keys and every profile."""
        for name in ('wot', 'coast_reference'):
            table = getattr(self, name)
            _speed_keys(table, path + (name,))
            for key, profile in table.items():
                profile.check(path + (name, key))
        self.idle.check(path + ('idle',))


class PreloadData(_Section):
    """``preload`` (Eq. 20): T_Pr1 for delta > phi_Pr, T_Pr2 below [kgf·m], phi_Pr [deg].

    Each torque within 1e4 kgf·m, the angle within 90 deg; T_Pr1 >= T_Pr2, so that the
    elastic torque rises with the twist.
    """

    positive_kgfm: PreloadTorque = 0.0
    negative_kgfm: PreloadTorque = 0.0
    angle_deg: PreloadAngle = 0.0


class StagedDamperData(_Section):
    """A multi-staged damper (``clutch``, ``dmf_spring``), Table 1 in the paper's units.

    One to 16 stages; per stage a stiffness [kgf·m/deg] in [0, 1e4] (the last one > 0:
    it continues past its end and must carry any torque), a hysteresis width [kgf·m]
    in [0, 1e4], and where the stage ends on each side [deg]: positive angles in
    [0, 90], negative angles written as negative numbers in [-90, 0], neither side
    going back (equal angles make a zero-width stage).
    """

    stiffness_kgfm_per_deg: List[StageStiffness] = Field(min_length=1,
                                                         max_length=CLUTCH_STAGES_MAX)
    hysteresis_kgfm: List[Hysteresis]
    positive_angles_deg: List[PositiveAngle]
    negative_angles_deg: List[NegativeAngle]
    preload: Optional[PreloadData] = None

    def check(self, path: tuple) -> None:
        """Check lengths per stage, the order of the angles, the last stage and the preload."""
        n = len(self.stiffness_kgfm_per_deg)
        for name in ('hysteresis_kgfm', 'positive_angles_deg', 'negative_angles_deg'):
            if len(getattr(self, name)) != n:
                raise _Invalid(path + (name,), f'needs one value per stage ({n}, as '
                               'stiffness_kgfm_per_deg)')
        for name in ('positive_angles_deg', 'negative_angles_deg'):
            magnitudes = [abs(a) for a in getattr(self, name)]
            for i in range(1, n):
                if magnitudes[i] < magnitudes[i - 1]:
                    raise _Invalid(path + (name, i), 'transition angles must not decrease in '
                                   f'magnitude: stage {i + 1} ends before stage {i}')
        if self.stiffness_kgfm_per_deg[-1] <= 0.0:
            raise _Invalid(path + ('stiffness_kgfm_per_deg', n - 1),
                           'the last stage continues past its end and must be stiffer than 0, '
                           'or no static twist carries a torque beyond it')
        p = self.preload
        if p is not None and p.positive_kgfm < p.negative_kgfm:
            raise _Invalid(path + ('preload', 'positive_kgfm'),
                           f'must not be below negative_kgfm ({p.negative_kgfm:g}): the '
                           'elastic torque must rise with the twist')

    def last_transition(self, side: str) -> float:
        """Return the magnitude of the last transition of ``side`` [deg] (0 for one stage)."""
        angles = self.positive_angles_deg if side == 'positive' else self.negative_angles_deg
        return abs(angles[-2]) if len(angles) > 1 else 0.0


class StopperData(_Section):
    """``coast_stopper`` (§4.3): the stopper stage of coast.

    A stiffness [kgf·m/deg] in (0, 1e4] and where it begins on either side [deg],
    beyond the damper's last transition; at least one side.
    """

    stiffness_kgfm_per_deg: StopperStiffness
    positive_angle_deg: Optional[PositiveAngle] = None
    negative_angle_deg: Optional[NegativeAngle] = None

    def check(self, path: tuple, damper: StagedDamperData, damper_key: str) -> None:
        """Check that the stopper has a side and begins after ``damper``'s last transition."""
        if self.positive_angle_deg is None and self.negative_angle_deg is None:
            raise _Invalid(path, 'needs positive_angle_deg or negative_angle_deg')
        for side in ('positive', 'negative'):
            angle = getattr(self, f'{side}_angle_deg')
            last = damper.last_transition(side)
            if angle is not None and abs(angle) < last:
                sign = '-' if side == 'negative' else ''
                raise _Invalid(path + (f'{side}_angle_deg',),
                               f'the stopper must begin after the last transition of '
                               f'{damper_key}.{side}_angles_deg ({sign}{last:g} deg)')


class PresetData(_Section):
    """A preset's merged data: ``data/driveline.yaml``, a preset file and overrides.

    The keys are those of the shipped YAML files; each section's docstring gives its
    bounds.  A single-mass flywheel needs ``clutch``; a dual-mass flywheel needs
    ``dmf_spring``, ``clutch_stiffness_n_m_per_rad`` and ``dual_mass_flywheel``.
    """

    description: str = ''
    flywheel: Literal['single_mass', 'dual_mass'] = 'single_mass'
    inertias_kg_m2: InertiasData
    as_printed_swap: Tuple[InertiaName, InertiaName]
    dual_mass_flywheel: Optional[DualMassData] = None
    input_shaft_stiffness_n_m_per_rad: ShaftStiffness
    drive_shaft_stiffness_n_m_per_rad: ShaftStiffness
    clutch_stiffness_n_m_per_rad: Optional[ShaftStiffness] = None
    gear_mesh: GearMeshData
    gear_radii_mm: GearRadiiData
    gearbox: Optional[GearboxData] = None
    clutch_smoothing: ClutchSmoothing
    damping: DampingData
    engine: EngineData
    drag_torques: Annotated[Dict[str, Dict[str, Drag]], BeforeValidator(_string_keys),
                            Field(min_length=1)]
    drag_signs: Dict[str, DragSign]
    clutch: Optional[StagedDamperData] = None
    dmf_spring: Optional[StagedDamperData] = None
    coast_stopper: Optional[StopperData] = None

    @property
    def damper_key(self) -> str:
        """Return the key of the staged damper: ``clutch`` or ``dmf_spring``."""
        return 'clutch' if self.flywheel == 'single_mass' else 'dmf_spring'

    def check(self) -> None:
        """Check the rules that relate several values; raise _Invalid on the first."""
        if self.as_printed_swap[0] == self.as_printed_swap[1]:
            raise _Invalid(('as_printed_swap',), 'needs two different inertias')
        single = self.flywheel == 'single_mass'
        needed = ('clutch',) if single else ('dmf_spring', 'clutch_stiffness_n_m_per_rad',
                                             'dual_mass_flywheel')
        foreign = ('dmf_spring', 'clutch_stiffness_n_m_per_rad') if single else ('clutch',)
        for key in needed:
            if getattr(self, key) is None:
                raise _Invalid((key,), f'is missing (needed by flywheel: {self.flywheel})')
        for key in foreign:
            if getattr(self, key) is not None:
                other = 'dual_mass' if single else 'single_mass'
                raise _Invalid((key,), f'belongs to flywheel: {other}, not {self.flywheel}')
        damper = getattr(self, self.damper_key)
        damper.check((self.damper_key,))
        if self.coast_stopper is not None:
            self.coast_stopper.check(('coast_stopper',), damper, self.damper_key)
        self.engine.check(('engine',))
        if self.gearbox is not None:
            self.gearbox.check(('gearbox',))
        inertias = _CONFIGURATION_INERTIAS[self.flywheel]
        for name in self.drag_signs:
            if name not in inertias:
                raise _Invalid(('drag_signs', name), f'unknown inertia; choose from '
                               f'{", ".join(inertias)}', key=True)
        couplings = self.coupling_names
        for name in self.damping.coupling_ratios or {}:
            if name not in couplings:
                raise _Invalid(('damping', 'coupling_ratios', name), 'unknown coupling; choose '
                               f'from {", ".join(couplings)}', key=True)
        _speed_keys(self.drag_torques, ('drag_torques',))
        first = None
        for speed, row in self.drag_torques.items():
            for name in row:
                if name not in self.drag_signs:
                    raise _Invalid(('drag_torques', speed, name), 'not an inertia with a '
                                   f'drag sign; choose from {", ".join(self.drag_signs)}',
                                   key=True)
            if first is None:
                first = (speed, set(row))
            elif set(row) != first[1]:
                raise _Invalid(('drag_torques', speed), 'every speed must list the same '
                               f'inertias as drag_torques.{first[0]} '
                               f'({", ".join(sorted(first[1]))})')
        speeds = set(self.drag_torques)
        for i, pair in enumerate(self.gearbox.pairs if self.gearbox else ()):
            if pair.drag_nm is not None and set(pair.drag_nm) != speeds:
                raise _Invalid(('gearbox', 'pairs', i, 'drag_nm'), 'must give the engine '
                               f'speeds of drag_torques ({", ".join(sorted(speeds))})')

    @property
    def coupling_names(self) -> tuple:
        """Return the couplings of the preset's driveline (what ``coupling_ratios`` names)."""
        names = COUPLING_NAMES[self.flywheel]
        if self.gearbox is None:
            return names
        head = names[:names.index('engaged_mesh')]
        return head + tuple(f'{p.name}_mesh' for p in self.gearbox.pairs) + ('drive_shaft',)


# Entry points ---------------------------------------------------------------------------------

def _written(data: Any, parts: Sequence[Union[str, int]], key: bool) -> Any:
    """Return the value (or the key) at ``parts`` in the raw data, as the user wrote it."""
    node = data
    for i, part in enumerate(parts):
        if isinstance(node, Mapping):
            match = part if part in node else next((k for k in node if str(k) == part), part)
            if key and i == len(parts) - 1:
                return match
            node = node.get(match)
        elif isinstance(node, (list, tuple)) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            return None
    return node


def validate_preset(data: Any, *, source: Union[str, None] = None) -> PresetData:
    """Return the merged preset data validated by :class:`PresetData`.

    :param data: the merged raw data, in the paper's units
    :param source: the file the user gave, prefixed to the field path in messages
    :raises ParameterError: naming ``source: path``, the value as written and the reason
    """
    model = validate(PresetData, data, source=source)
    try:
        model.check()
    except _Invalid as exc:
        path = field_path(exc.parts)
        raise ParameterError(f'{source}: {path}' if source else path,
                             _written(data, exc.parts, exc.key), exc.reason) from None
    return model


def torque_profile_values(values: Sequence[Any], *,
                          field: str = 'engine_torque_profile') -> ProfileData:
    """Return ``[T_M, T_1..T_n, phi_1..phi_n]`` [N·m, rad] validated as a torque profile.

    The bounds are those of a preset's torque tables (:class:`ProfileData`).

    :param values: the flat array, e.g. a ``Float64MultiArray``'s data
    :param field: its name in messages
    :raises ParameterError: naming the element, e.g. ``engine_torque_profile[3]``, and its value
    """
    values = list(values)
    if len(values) % 2 != 1 or len(values) > 2 * HARMONICS_MAX + 1:
        raise ParameterError(field, values, 'needs an odd length up to '
                             f'{2 * HARMONICS_MAX + 1}: [T_M, T_1..T_n, phi_1..phi_n]; got '
                             f'{len(values)} values')
    n = (len(values) - 1) // 2
    data = {'mean': values[0], 'amplitudes': values[1:1 + n], 'phases': values[1 + n:]}
    try:
        return validate(ProfileData, data)
    except ParameterError as exc:
        name, _, index = exc.field.partition('[')
        offset = {'mean': 0, 'amplitudes': 1, 'phases': 1 + n}[name]
        i = offset + (int(index.rstrip(']')) if index else 0)
        what = {'mean': 'T_M', 'amplitudes': f'T_{i}', 'phases': f'phi_{i - n}'}[name]
        raise ParameterError(f'{field}[{i}]', values[i], f'{exc.reason} ({what})') from None
