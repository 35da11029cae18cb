"""Evaluating parameter points: the targets' cells on the study machinery, in batches.

A *point* is one value per fitted parameter.  Its cells are the targets' cells with
the point applied to their presets' data (as a study's explicit cells, expanded and
validated by :func:`rattle_sim.studies.expand.expand`); each runs as a study cell
(:func:`rattle_sim.studies.cells.run_cell`) on Dask through
:func:`rattle_sim.studies.runner.run_study`.  A *batch* of points (the start sample,
or the points of one finite-difference Jacobian) is one study: every cell of every
point runs in parallel, each batch into its own result store
(``<out>/evaluations/NNNN/``).  A cell already computed (the same hash: the same
resolved scenario, settings and code) is never run again, in this calibration or,
with ``resume``, in the stores of an earlier one.
"""

from dataclasses import dataclass, field, replace
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence, TextIO, Union

import numpy as np

from rattle_sim.calibration.targets import Parameter, Targets
from rattle_sim.errors import ConfigError, ParameterError, SimulationError
from rattle_sim.model.paths import effective_value, PathError, scaled, set_path
from rattle_sim.model.presets import load_preset, PRESET_NAMES
from rattle_sim.studies.cells import Cell, cell_hash, scenario_of
from rattle_sim.studies.expand import expand
from rattle_sim.studies.runner import run_study
from rattle_sim.studies.spec import CellDef, StudySpec
from rattle_sim.studies.store import ResultStore

__all__ = ['EVALUATIONS_FOLDER', 'Evaluation', 'Evaluator', 'initial_point']

#: Folder (under the calibration's output folder) that holds one result store per batch.
EVALUATIONS_FOLDER = 'evaluations'


@dataclass
class Evaluation:
    """The cells of one point, simulated.

    :param x: the point, one value per parameter
    :param stage: what asked for it (``start``, ``fit``, ``jacobian``)
    :param cells: the study cell of each target cell, in targets order
    :param records: the record of each (the keys of ``run --json``)
    :param half_backlash: ``{pair label: b/2}`` of each cell [m] (the paper's: engaged,
        unloaded)
    """

    x: np.ndarray
    stage: str
    cells: List[Cell]
    records: List[dict]
    half_backlash: List[tuple] = field(default_factory=list)


def _preset_name(targets: Targets, preset: str) -> str:
    """Return what load_preset reads for a cell's preset (a file relative to the targets)."""
    if preset in PRESET_NAMES or targets.directory is None or Path(preset).is_absolute():
        return preset
    candidate = targets.directory / preset
    return str(candidate) if candidate.is_file() else preset


def _number_at(data, parameter: Parameter, preset: str, field: str):
    try:
        value = effective_value(data, parameter.parts)  # a key a pair lacks: its default
    except PathError as exc:
        raise ParameterError(field, parameter.path, f'{exc} (in {preset})') from None
    return value


def initial_point(targets: Targets) -> np.ndarray:
    """Return each parameter's initial value, checking every parameter on every preset.

    Without ``initial`` a parameter starts at the presets' value (a factor of 1 with
    ``scale``) when that lies in its bounds and every preset has the same, else in the
    middle of its bounds.  Each bound is applied to every preset the parameter applies
    to and validated there, so that a bad bound fails here, in one line.

    :raises ParameterError: naming ``parameters.<path>`` and the value
    """
    from rattle_sim.model.presets import preset_from_data
    presets = {}
    for name in targets.presets:
        index = next(c.index for c in targets.cells if c.preset == name)
        field = f'{targets.source}: cells[{index}].preset'
        try:
            presets[name] = load_preset(_preset_name(targets, name),
                                        inertia_reading=targets.options.inertia_reading)
        except ParameterError as exc:
            raise ParameterError(field, name, f'invalid preset: {exc}') from None
        except ConfigError as exc:  # an unknown name, an unreadable file
            raise ParameterError(field, name, str(exc)) from None
    x0 = []
    for p in targets.parameters:
        field = f'{targets.source}: parameters.{p.path}'
        values = []
        for name, preset in presets.items():
            if not p.applies_to(name):
                continue
            if p.parts[:2] == ('damping', 'coupling_ratios'):
                couplings = preset.driveline('wot').coupling_names  # a gearbox's own too
                if len(p.parts) != 3 or p.parts[2] not in couplings:
                    raise ParameterError(field, p.path, f'unknown coupling of {name}; choose '
                                         f'damping.coupling_ratios.<one of '
                                         f'{", ".join(couplings)}>')
            value = _number_at(preset.data, p, name, field)
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            if p.scale:
                try:
                    scaled(value, 1.0)
                except PathError as exc:
                    raise ParameterError(field, p.path, f'{exc} (in {name})') from None
            elif value is not None and not numeric:
                raise ParameterError(field, p.path, f'must address a number, found {value!r} '
                                     f'(in {name}); fit a list with scale: true')
            values.append(value)
            for i, bound in enumerate((p.lower, p.upper)):
                try:
                    base = effective_value(preset.data, p.parts)
                    value_at = scaled(base, bound) if p.scale else bound
                    preset_from_data(name, set_path(preset.data, p.parts, value_at),
                                     preset.inertia_reading)
                except PathError as exc:
                    raise ParameterError(field, p.path, f'{exc} (in {name})') from None
                except ParameterError as exc:
                    raise ParameterError(f'{field}.bounds[{i}]', bound,
                                         f'{exc.reason} ({exc.field} of {name})') from None
        if p.initial is not None:
            x0.append(p.initial)
        elif p.scale and p.lower <= 1.0 <= p.upper:
            x0.append(1.0)
        elif not p.scale and values and all(v == values[0] for v in values) and \
                values[0] is not None and p.lower <= values[0] <= p.upper:
            x0.append(float(values[0]))
        else:
            x0.append(0.5 * (p.lower + p.upper))
    return np.array(x0, dtype=float)


class Evaluator:
    """Run the targets' cells at parameter points, in parallel, remembering every cell.

    :param targets: the targets
    :param client: a connected Dask client
    :param out: the calibration's output folder
    :param engine: engine overriding the targets' ``options.engine``
    :param duration_s: fixed simulated duration per cell [s] overriding ``options``
    :param resume: reuse the cells stored in ``out`` by an earlier run
    :param stream: where the progress lines go (None: nowhere)
    """

    def __init__(self, targets: Targets, *, client, out: Union[str, Path],
                 engine: Optional[str] = None, duration_s: Optional[float] = None,
                 resume: bool = False, stream: Union[TextIO, None] = sys.stderr) -> None:
        self.targets = targets
        self.client = client
        self.out = Path(out)
        self.engine = engine
        self.duration_s = duration_s
        self.stream = stream
        self.cache: Dict[str, dict] = {}
        self.batches = 0
        self.computed = 0
        self.reused = 0
        self.evaluations: List[Evaluation] = []
        self.cluster = ''
        folder = self.out / EVALUATIONS_FOLDER
        if resume and folder.is_dir():
            for store in sorted(p for p in folder.iterdir() if p.is_dir()):
                self.cache.update(ResultStore(store).done())
                self.batches = max(self.batches, _batch_number(store.name))

    def _spec(self, x: np.ndarray) -> StudySpec:
        t = self.targets
        cells = []
        for target in t.cells:
            assignments = tuple((p.path, p.parts, 'scale' if p.scale else 'values',
                                 float(value))
                                for p, value in zip(t.parameters, x)
                                if p.applies_to(target.preset))
            cells.append(CellDef({'base': target.preset, 'condition': target.condition,
                                  'rpm': target.rpm}, assignments))
        return StudySpec(t.name, t.description, tuple(t.presets), (), (None,), (),
                         tuple(cells), t.options, t.source, t.directory, '')

    def cells(self, x: np.ndarray) -> List[Cell]:
        """Return the study cells of point ``x``, in targets order, each with its band.

        :raises ParameterError: if the point makes a preset invalid
        """
        expanded = expand(self._spec(x), engine=self.engine, duration_s=self.duration_s)
        order = [target for base in self.targets.presets
                 for target in self.targets.cells if target.preset == base]
        by_target: Dict[int, Cell] = {}
        for target, cell in zip(order, expanded):
            settings = replace(cell.settings, band_hz=target.band_hz)
            by_target[target.index] = replace(cell, index=target.index, settings=settings,
                                              hash=cell_hash(cell.scenario_hash, settings))
        return [by_target[i] for i in range(len(self.targets.cells))]

    def run(self, points: Sequence[np.ndarray], stage: str) -> List[Evaluation]:
        """Simulate every cell of ``points`` (one batch, in parallel); return their evaluations.

        :param points: the points
        :param stage: what asks for them (kept with each evaluation)
        :raises SimulationError: if a cell fails (on every attempt)
        """
        per_point = [self.cells(np.asarray(x, dtype=float)) for x in points]
        todo, seen = [], set()
        for cells in per_point:
            for cell in cells:
                if cell.hash not in self.cache and cell.hash not in seen:
                    seen.add(cell.hash)
                    todo.append(replace(cell, index=len(todo)))
        n_cells = sum(len(cells) for cells in per_point)
        self.reused += n_cells - len(todo)
        if todo:
            self.batches += 1
            name = f'{self.targets.name}-{self.batches:04d}'
            if self.stream is not None and not _terminal(self.stream):
                self.stream.write(f'[{name}] {len(points)} point{"s" if len(points) != 1 else ""}'
                                  f' ({stage}): {len(todo)} cells to compute, '
                                  f'{n_cells - len(todo)} reused\n')
                self.stream.flush()
            # The study's progress line (cells done, rate, ETA) is redrawn in place on a
            # terminal; into a log the lines above and one per point suffice.
            outcome = run_study(todo, name=name,
                                out=self.out / EVALUATIONS_FOLDER / f'{self.batches:04d}',
                                client=self.client,
                                stream=self.stream if _terminal(self.stream) else None)
            self.cluster = outcome.cluster or self.cluster
            for cell, record in zip(todo, outcome.records):
                if record.get('error'):
                    msg = (f'cell {cell.label()} of {self.targets.source} failed at '
                           f'{_point_text(self.targets, points)}: {record["error"]}')
                    raise SimulationError(msg)
                self.cache[cell.hash] = record
            self.computed += len(todo)
        result = []
        for x, cells in zip(points, per_point):
            records = [self.cache[cell.hash] for cell in cells]
            backlash = [_half_backlash(cell) for cell in cells]
            evaluation = Evaluation(np.asarray(x, dtype=float).copy(), stage, cells, records,
                                    backlash)
            self.evaluations.append(evaluation)
            result.append(evaluation)
        return result


def _terminal(stream: Union[TextIO, None]) -> bool:
    return bool(stream is not None and getattr(stream, 'isatty', lambda: False)())


def _half_backlash(cell: Cell) -> dict:
    scenario = scenario_of(cell)
    return {label: scenario.half_backlash(coupling)
            for label, coupling in scenario.driveline.gear_pairs.items()}


def _batch_number(name: str) -> int:
    return int(name) if name.isdigit() else 0


def _point_text(targets: Targets, points: Sequence[np.ndarray]) -> str:
    if len(points) != 1:
        return f'one of {len(points)} points'
    return ', '.join(f'{p.path}={v:.6g}' for p, v in zip(targets.parameters, points[0]))
