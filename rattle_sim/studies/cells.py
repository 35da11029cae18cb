"""One cell of a study: a pure function of its resolved inputs and engine settings.

A :class:`Cell` carries everything a worker needs and nothing it must look
up: the merged preset data with the study's paths applied (so a worker on
another machine needs no preset file), the operating point, the damping
ratio and the engine :class:`Settings`.  :func:`run_cell` rebuilds the
scenario from them, simulates it and returns the cell's record: the keys of
``rattle-sim run --json`` (``RunResult.to_dict()``) plus the cell's inputs,
its hashes, the engine and the package version.

Two hashes identify a cell.  ``scenario_hash`` covers the resolved scenario
(every SI parameter, the engine torque, the drags and the damping, as
``rattle-sim params`` prints them, without the preset's name), so two ways of
writing the same physics share it.  ``hash`` adds the engine settings and a
fingerprint of the numerical code; ``--resume`` reuses a stored cell only when
it matches.
"""

from dataclasses import asdict, dataclass, field, is_dataclass
from functools import lru_cache
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Mapping, Optional

from rattle_sim import __version__, jit
from rattle_sim.errors import EXIT_FAILURE
from rattle_sim.model.presets import Preset, preset_from_data
from rattle_sim.model.scenario import build_scenario, describe, Scenario

__all__ = ['Cell', 'Settings', 'canonical', 'cell_record', 'code_fingerprint', 'error_record',
           'line_key', 'preset_of', 'run_cell', 'run_line', 'scenario_hash',
           'scenario_of', 'stopper_fraction']

#: Hex digits kept of a SHA-256 hash.
HASH_DIGITS = 16

#: Keys of ``describe()`` that name rather than define a scenario (left out of its hash).
_NAMING_KEYS = ('preset', 'description', 'notes')


@dataclass(frozen=True)
class Settings:
    """Engine settings shared by the cells of a study.

    :param engine: engine name (one of ``ENGINE_NAMES``)
    :param duration_s: fixed simulated duration [s], or None to run to steady state
    :param steady: ``SteadyState`` options as sorted ``(name, value)`` pairs
    :param rtol: integrator relative tolerance, or None for the default
    :param sample_rate_hz: output sample rate [Hz], or None for the default
    :param band_hz: measurement band [Hz]: each pair's P-P is also reported after a
        zero-phase low-pass there (``pp_band_limited_m_s2``), or None
    :param method: how the steady state is found (``auto``, ``shooting``, ``simulate``;
        :mod:`rattle_sim.orbits.steady`)
    """

    engine: str
    duration_s: Optional[float] = None
    steady: tuple = ()
    rtol: Optional[float] = None
    sample_rate_hz: Optional[float] = None
    band_hz: Optional[float] = None
    method: str = 'auto'

    @property
    def shoots(self) -> bool:
        """Return True if the cells may be solved by shooting (steady state, exact engine)."""
        return self.method != 'simulate' and self.duration_s is None and self.engine == 'exact'

    def _options(self):
        from rattle_sim.solve.engines import EngineOptions
        given = {k: v for k, v in (('rtol', self.rtol), ('sample_rate_hz', self.sample_rate_hz))
                 if v is not None}
        return EngineOptions(**given)

    def simulate_options(self) -> dict:
        """Return the keyword arguments of ``steady_state`` (defaults left to it)."""
        from rattle_sim.solve.simulate import SteadyState
        return {'engine': self.engine, 'duration_s': self.duration_s,
                'steady': SteadyState(**dict(self.steady)), 'options': self._options(),
                'band_hz': self.band_hz, 'method': self.method}

    def key(self) -> dict:
        """Return the resolved settings, defaults filled in (what the cell hash covers)."""
        from rattle_sim.solve.simulate import SteadyState
        key = {'engine': self.engine, 'duration_s': self.duration_s,
               'steady': _fields(SteadyState(**dict(self.steady))),
               'options': _fields(self._options()), 'method': self.method}
        if self.band_hz is not None:  # (so that the hashes of unbanded cells stay)
            key['band_hz'] = self.band_hz
        return key


def _fields(value: Any) -> dict:
    return asdict(value) if is_dataclass(value) else dict(vars(value))


@dataclass(frozen=True, eq=False)
class Cell:
    """One cell: a resolved scenario and the engine settings it runs with.

    :param index: position in the study
    :param study: study name
    :param base: the base preset as the study names it (a preset name or a file)
    :param data: the merged preset data with the study's paths applied (paper units)
    :param condition: ``wot`` or ``coast``
    :param rpm: engine speed [rev/min]
    :param damping_ratio: damping ratio zeta, or None for the preset's
    :param inertia_reading: ``corrected`` or ``as_printed``
    :param inputs: the cell's coordinates: ``base``, ``condition``, ``rpm``,
        ``damping_ratio`` and each axis path with its resolved value (preset units)
    :param scales: the factor of each ``scale:`` axis, by path
    :param settings: engine settings
    :param scenario_hash: hash of the resolved scenario
    :param hash: hash of the scenario, the settings and the numerical code
    :param crash_marker: test only: the worker process exits abruptly on the first attempt
        (while this file does not exist yet), to exercise worker-death retries
    """

    index: int
    study: str
    base: str
    data: Mapping
    condition: str
    rpm: float
    damping_ratio: Optional[float]
    inertia_reading: str
    inputs: dict
    scales: dict
    settings: Settings
    scenario_hash: str = ''
    hash: str = ''
    crash_marker: Optional[str] = field(default=None)

    def label(self) -> str:
        """Return a short description for progress lines and errors."""
        extra = ', '.join(f'{k}={_short(v)}' for k, v in self.inputs.items()
                          if k not in ('base', 'condition', 'rpm', 'damping_ratio'))
        return (f'{self.base} {self.condition} {self.rpm:g} rpm' +
                (f' ({extra})' if extra else ''))


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, float) else f'{value:g}'
    return text if len(text) <= 40 else text[:37] + '...'


def canonical(value: Any) -> Any:
    """Return ``value`` in a canonical JSON form: string keys, integers as floats."""
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if hasattr(value, 'item'):  # numpy scalars
        return canonical(value.item())
    return str(value)


def _digest(value: Any) -> str:
    text = json.dumps(canonical(value), sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_DIGITS]


#: The package's folders (and modules) whose sources decide a cell's numbers.
NUMERICAL_SOURCES = ('jit.py', 'model', 'solve', 'orbits')


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Return the fingerprint of the numerical code (its sources and numba's version).

    Every source of :data:`NUMERICAL_SOURCES`, compiled or not: the model, the engines
    and the periodic-orbit code (which compiles nothing but decides every shot cell).
    """
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(str(getattr(jit.numba, '__version__', '')).encode())
    for name in NUMERICAL_SOURCES:
        path = package / name
        for source in sorted(path.rglob('*.py')) if path.is_dir() else [path]:
            digest.update(source.relative_to(package).as_posix().encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()[:HASH_DIGITS]


def scenario_hash(scenario: Scenario) -> str:
    """Return the hash of a resolved scenario (every SI parameter, not the preset's name)."""
    resolved = {k: v for k, v in describe(scenario).items() if k not in _NAMING_KEYS}
    return _digest(resolved)


def cell_hash(scenario_digest: str, settings: Settings) -> str:
    """Return the hash of a cell: its scenario, its engine settings and the numerical code."""
    return _digest({'scenario': scenario_digest, 'settings': settings.key(),
                    'code': code_fingerprint()})


def preset_of(cell: Cell) -> Preset:
    """Return the cell's preset, built (and validated) from its merged data."""
    return preset_from_data(cell.base, cell.data, cell.inertia_reading)


def scenario_of(cell: Cell) -> Scenario:
    """Return the cell's resolved scenario."""
    return build_scenario(preset_of(cell), cell.condition, cell.rpm,
                          damping_ratio=cell.damping_ratio)


def _simulate(scenario: Scenario, settings: Settings, seed=None):
    """Solve the scenario: the one call to the steady state of a study.

    :param seed: the :class:`~rattle_sim.orbits.steady.OrbitSolution` of a neighbouring cell
        to start shooting from, or None
    """
    from rattle_sim.orbits.steady import steady_state
    return steady_state(scenario, seed=seed, **settings.simulate_options())


def _crash_once(marker: Optional[str]) -> None:
    """Test only: end this process abruptly the first time (see :attr:`Cell.crash_marker`)."""
    if marker and not os.path.exists(marker):
        Path(marker).write_text(f'{os.getpid()}\n', encoding='utf-8')
        os._exit(EXIT_FAILURE)


def run_cell(cell: Cell) -> dict:
    """Simulate one cell and return its record (runs on a Dask worker, or anywhere).

    :param cell: the cell
    :return: the keys of ``rattle-sim run --json`` plus the cell's labels
        (see :func:`cell_record`)
    """
    _crash_once(cell.crash_marker)
    result = _simulate(scenario_of(cell), cell.settings)
    return cell_record(cell, result)


def line_key(cell: Cell) -> str:
    """Return what a cell shares with its neighbours along the engine speed (a hash).

    Cells with the same key differ only in ``rpm``: one line of a rattle map.
    """
    return _digest({'base': cell.base, 'data': cell.data, 'condition': cell.condition,
                    'damping_ratio': cell.damping_ratio, 'reading': cell.inertia_reading,
                    'settings': cell.settings.key()})


def run_line(cells) -> list:
    """Solve the cells of one line (see :func:`line_key`) in order of speed, each seeded.

    Shooting at each speed starts from the orbit accepted at the previous speed (and reuses
    its period map, the modes built, where the driveline model is the same); a seeded orbit
    that is not accepted is shot again from the static point, so that a cell's answer never
    depends on its neighbour but for the Newton path to it.  A cell that raises runs once
    more, unseeded (as a task of its own would be retried); if it raises again its entry is
    the error message and the line goes on, unseeded.

    :param cells: the cells of one line
    :return: per cell, in the order given, its record or the message of its failure
    """
    order = sorted(range(len(cells)), key=lambda i: cells[i].rpm)
    results = [None] * len(cells)
    seed = None
    for i in order:
        cell = cells[i]
        result = None
        for attempt in (seed, None):
            try:
                _crash_once(cell.crash_marker)
                result = _simulate(scenario_of(cell), cell.settings, attempt)
                break
            except Exception as exc:  # noqa: B902 - a cell's own failure, reported as a row
                text = str(exc).splitlines()[0] if str(exc) else ''
                results[i] = f'{type(exc).__name__}: {text}' if text else type(exc).__name__
        seed = result.solution if result is not None and result.method == 'shooting' else None
        if result is not None:
            results[i] = cell_record(cell, result)
    return results


def stopper_fraction(record: Mapping) -> Optional[float]:
    """Return a record's stopper contact fraction (``clutch.stopper_contact_fraction``)."""
    clutch = record.get('clutch')
    return clutch.get('stopper_contact_fraction') if isinstance(clutch, Mapping) else None


def labels(cell: Cell) -> dict:
    """Return the keys a study adds to every record (errored or not)."""
    return {'study': cell.study, 'index': cell.index, 'inputs': dict(cell.inputs),
            'scales': dict(cell.scales), 'hash': cell.hash, 'scenario_hash': cell.scenario_hash,
            'engine': cell.settings.engine, 'version': __version__, 'error': None}


def cell_record(cell: Cell, result) -> dict:
    """Return the record of a finished cell.

    It holds ``result.to_dict()`` (the keys of ``run --json``: P-P and impact type per
    gear pair, the cell's ``impact``, the clutch ranges and stopper contact fraction,
    ...), with ``contact_percent`` per gear pair and the labels of :func:`labels`.
    """
    record = result.to_dict()
    if 'impact' not in record:
        from rattle_sim.solve.trace import worst_impact
        record['impact'] = worst_impact(record['engaged']['impact'],
                                        record['unloaded']['impact']).value
    for metrics in [record.get('engaged')] + list((record.get('pairs') or {}).values()) + [
            record.get('unloaded')]:
        if isinstance(metrics, dict) and 'out_of_contact_fraction' in metrics:
            metrics['contact_percent'] = 100.0 * (1.0 - metrics['out_of_contact_fraction'])
    record.update(labels(cell))
    return record


def error_record(cell: Cell, message: str) -> dict:
    """Return the record of a cell that failed (twice): its labels and the error."""
    record = {'preset': cell.base, 'condition': cell.condition, 'rpm': cell.rpm}
    record.update(labels(cell))
    record['error'] = message
    return record
