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

from rattle_sim import __version__
from rattle_sim.errors import EXIT_FAILURE
from rattle_sim.model.presets import Preset
from rattle_sim.model.scenario import build_scenario, describe, Scenario

__all__ = ['Cell', 'Settings', 'canonical', 'cell_record', 'code_fingerprint', 'error_record',
           'preset_of', 'run_cell', 'scenario_hash', 'scenario_of', 'stopper_contact_fraction']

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
    """

    engine: str
    duration_s: Optional[float] = None
    steady: tuple = ()
    rtol: Optional[float] = None
    sample_rate_hz: Optional[float] = None

    def simulate_options(self) -> dict:
        """Return the keyword arguments of ``simulate`` (defaults left to it)."""
        from rattle_sim.solve.simulate import SteadyState
        options = {'engine': self.engine, 'duration_s': self.duration_s,
                   'steady': SteadyState(**dict(self.steady))}
        if self.rtol is not None:
            options['rtol'] = self.rtol
        if self.sample_rate_hz is not None:
            options['sample_rate_hz'] = self.sample_rate_hz
        return options

    def key(self) -> dict:
        """Return the resolved settings, defaults filled in (what the cell hash covers)."""
        from rattle_sim.solve import simulate
        steady = simulate.SteadyState(**dict(self.steady))
        return {'engine': self.engine, 'duration_s': self.duration_s,
                'steady': asdict(steady) if is_dataclass(steady) else dict(vars(steady)),
                'rtol': simulate.DEFAULT_RTOL if self.rtol is None else self.rtol,
                'sample_rate_hz': (simulate.DEFAULT_SAMPLE_RATE_HZ if self.sample_rate_hz is None
                                   else self.sample_rate_hz)}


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


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Return the fingerprint of the numerical code (its sources and numba's version)."""
    from rattle_sim.solve.jit import source_fingerprint
    return source_fingerprint()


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
    return Preset(cell.base, str(cell.data.get('description', cell.base)),
                  cell.inertia_reading, cell.data)


def scenario_of(cell: Cell) -> Scenario:
    """Return the cell's resolved scenario."""
    return build_scenario(preset_of(cell), cell.condition, cell.rpm,
                          damping_ratio=cell.damping_ratio)


def _simulate(scenario: Scenario, settings: Settings):
    """Run the scenario: the one call to the simulation of a study."""
    from rattle_sim.solve.simulate import simulate
    return simulate(scenario, **settings.simulate_options())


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


def stopper_contact_fraction(result) -> Optional[float]:
    """Return the fraction of the reported window the staged damper spends on its stopper.

    0 when the damper has no stopper; None when the result carries no samples.

    :param result: a ``RunResult`` (its ``samples``, ``layout`` and ``scenario``)
    """
    samples, layout = getattr(result, 'samples', None), getattr(result, 'layout', None)
    for coupling in result.scenario.driveline.couplings:
        law = coupling.law
        if not hasattr(law, 'stopper_stiffness'):
            continue
        if law.stopper_stiffness is None or (law.stopper_negative is None and
                                             law.stopper_positive is None):
            return 0.0
        if samples is None or layout is None or not len(samples):
            return None
        delta = samples[:, layout.column(coupling.name, 'delta')] - law.preload_angle
        beyond = False
        if law.stopper_negative is not None:
            beyond = delta < -law.stopper_negative
        if law.stopper_positive is not None:
            beyond = beyond | (delta > law.stopper_positive)
        return float(beyond.mean())
    return 0.0


def labels(cell: Cell) -> dict:
    """Return the keys a study adds to every record (errored or not)."""
    return {'study': cell.study, 'index': cell.index, 'inputs': dict(cell.inputs),
            'scales': dict(cell.scales), 'hash': cell.hash, 'scenario_hash': cell.scenario_hash,
            'engine': cell.settings.engine, 'version': __version__, 'error': None}


def cell_record(cell: Cell, result) -> dict:
    """Return the record of a finished cell.

    It holds ``result.to_dict()`` (the keys of ``run --json``), with ``impact`` (the more
    severe of the two gear pairs), ``contact_percent`` per gear pair, the stopper
    contact fraction, and the labels of :func:`labels`.
    """
    from rattle_sim.solve.trace import worst_impact
    record = result.to_dict()
    impacts = [record[g]['impact'] for g in ('engaged', 'unloaded')
               if isinstance(record.get(g), dict) and 'impact' in record[g]]
    if impacts:
        record['impact'] = worst_impact(*impacts)
    for gear in ('engaged', 'unloaded'):
        metrics = record.get(gear)
        if isinstance(metrics, dict) and 'out_of_contact_fraction' in metrics:
            metrics['contact_percent'] = 100.0 * (1.0 - metrics['out_of_contact_fraction'])
    record['stopper_contact_fraction'] = stopper_contact_fraction(result)
    record.update(labels(cell))
    return record


def error_record(cell: Cell, message: str) -> dict:
    """Return the record of a cell that failed (twice): its labels and the error."""
    record = {'preset': cell.base, 'condition': cell.condition, 'rpm': cell.rpm}
    record.update(labels(cell))
    record['error'] = message
    return record
