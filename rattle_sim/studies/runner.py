"""Run a study's cells on Dask distributed and stream their results into the store.

By default a :class:`distributed.LocalCluster` with one single-threaded
worker process per core starts inside the command; ``scheduler`` connects to
an existing cluster instead (``dask scheduler`` / ``dask worker tcp://...``).
Dask does the scheduling, the retries and the handling of dead workers:

* each distinct cell is one task, submitted with ``retries=1`` (a cell that
  raises runs once more); cells solved by shooting that differ only in engine speed
  run as one task per line (up to :data:`LINE_CELLS`), each seeded from its
  neighbour;
* a worker that dies while running a cell has the cell run again elsewhere
  (on the local cluster a cell may kill :data:`ALLOWED_FAILURES` + 1 workers
  before it counts as failed; an external scheduler uses its own setting);
* a cell that fails again becomes a row with its error, and the study goes on.

Results stream back with :func:`distributed.as_completed` and are written to
the store as each cell finishes.  Cells with the same hash (the same resolved
scenario and settings) run once.  Ctrl-C shuts the cluster down, keeps every
finished cell and raises :class:`StudyInterrupted`.
"""

from contextlib import contextmanager
import copy
from dataclasses import dataclass
import logging
import math
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Dict, Iterator, List, Optional, TextIO, Union

from rattle_sim.errors import InputError, RattleSimError
from rattle_sim.studies.cells import Cell, error_record, labels, line_key, run_cell, run_line
from rattle_sim.studies.progress import Progress
from rattle_sim.studies.store import ResultStore

__all__ = ['ALLOWED_FAILURES', 'RETRIES', 'StudyInterrupted', 'StudyOutcome', 'dask_client',
           'default_workers', 'run_study', 'warm_workers']

#: Dask retries of a cell that raises.
RETRIES = 1

#: Worker deaths a cell may cause on the local cluster before it is reported as failed.
ALLOWED_FAILURES = 1

#: Most cells of one line (neighbours along the engine speed, solved in turn) per task.
LINE_CELLS = 16


def default_workers() -> int:
    """Return the number of cores this process may use (one worker process per core)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


class StudyInterrupted(KeyboardInterrupt):
    """The study was interrupted (Ctrl-C); finished cells are kept in the store.

    :param outcome: what was done before the interruption
    """

    def __init__(self, outcome: 'StudyOutcome') -> None:
        super().__init__('interrupted')
        self.outcome = outcome


@dataclass
class StudyOutcome:
    """What a study run did.

    :param records: the records of the cells done, by cell index
    :param total: cells in the study
    :param computed: cells computed by this run (failed ones included)
    :param reused: cells taken from the store (``--resume``)
    :param failed: cells that failed (twice) and hold an error
    :param out: output folder
    :param wall_s: wall time of the run [s]
    :param cluster: what ran the cells, e.g. ``LocalCluster, 2 workers``
    """

    records: List[dict]
    total: int
    computed: int
    reused: int
    failed: int
    out: Path
    wall_s: float
    cluster: str = ''

    def to_dict(self) -> dict:
        """Return the ``--json`` form: ``{cells, computed, reused, failed, out}``."""
        return {'cells': self.records, 'computed': self.computed, 'reused': self.reused,
                'failed': self.failed, 'total': self.total, 'out': str(self.out)}


def _ignore_interrupts() -> None:
    """Make this (worker) process ignore SIGINT: Ctrl-C is the command's to handle."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker_plugin():
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreInterrupts(WorkerPlugin):
        """Workers of the local cluster (restarted ones too) ignore Ctrl-C."""

        name = 'rattle-sim-ignore-sigint'

        def setup(self, worker) -> None:
            _ignore_interrupts()

    return IgnoreInterrupts()


@contextmanager
def _interrupts_ignored() -> Iterator[None]:
    """Ignore SIGINT in this block (in the main thread; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def dask_client(*, workers: Optional[int] = None,
                scheduler: Optional[str] = None) -> Iterator[object]:
    """Yield a :class:`distributed.Client`: of a new LocalCluster, or of ``scheduler``.

    :param workers: worker processes of the local cluster (default: one per core)
    :param scheduler: address of an existing scheduler, e.g. ``tcp://host:8786``
    :raises RattleSimError: if the scheduler cannot be reached
    :raises InputError: if ``workers`` is not positive or the address is malformed
    """
    import dask
    import distributed
    if scheduler:
        try:
            # Dask's own setting bounds the wait: distributed.comm.timeouts.connect (30 s),
            # e.g. DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s.
            client = distributed.Client(scheduler)
        except ValueError as exc:
            raise InputError(f'--scheduler {scheduler}: {exc}') from None
        except (OSError, TimeoutError) as exc:
            raise RattleSimError(f'cannot reach the Dask scheduler at {scheduler}: '
                                 f'{exc}') from None
        try:
            yield client
        finally:
            with _interrupts_ignored():
                client.close()
        return
    n = default_workers() if workers is None else workers
    if n < 1:
        raise InputError(f'--workers must be at least 1, got {n}')
    # Worker processes started while SIGINT is ignored keep ignoring it (the plugin covers
    # workers restarted later), so Ctrl-C reaches only this process.
    with _interrupts_ignored(), dask.config.set(
            {'distributed.scheduler.allowed-failures': ALLOWED_FAILURES}):
        # No dashboard (it needs bokeh); the scheduler's own HTTP server (health, metrics)
        # takes a free local port, so that concurrent studies do not collide on 8787.
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None,
                                           scheduler_kwargs={'dashboard_address': '127.0.0.1:0'},
                                           silence_logs=logging.CRITICAL)
        client = distributed.Client(cluster)
        try:
            client.register_plugin(_worker_plugin())
        except Exception as exc:  # noqa: B902 - e.g. rattle_sim not importable on a worker
            client.close()
            cluster.close()
            raise RattleSimError(f'the local Dask workers cannot start: {_failure(exc)}') from None
    try:
        yield client
    finally:
        with _interrupts_ignored():
            client.close()
            cluster.close()


def _cluster_line(client) -> str:
    info = client.scheduler_info()
    n = len(info.get('workers', {}))
    cluster = getattr(client, 'cluster', None)
    where = type(cluster).__name__ if cluster is not None else client.scheduler.address
    return f'{where}, {n} worker{"s" if n != 1 else ""}'


def warm_workers(client) -> None:
    """Load the compiled integrator on every worker (so that timings exclude it)."""
    from rattle_sim.solve.warming import warm_up
    client.run(warm_up)


def _relabel(record: dict, cell: Cell) -> dict:
    """Return a stored or shared result ``record`` labelled as ``cell``."""
    result = copy.deepcopy(record)
    result.update(labels(cell))
    result['preset'] = cell.base
    return result


def _failure(exc: BaseException) -> str:
    name = type(exc).__name__
    if name == 'KilledWorker':
        return ('KilledWorker: the worker process died while running this cell, on every '
                'attempt')
    text = str(exc).splitlines()[0] if str(exc) else ''
    return f'{name}: {text}' if text else name


def run_study(cells: List[Cell], *, name: str, out: Union[str, Path], study_text: str = '',
              resume: bool = False, client=None, workers: Optional[int] = None,
              scheduler: Optional[str] = None,
              stream: Union[TextIO, None] = sys.stderr) -> StudyOutcome:
    """Run ``cells`` on Dask, writing each finished cell to the store in ``out``.

    :param cells: the study's cells (:func:`rattle_sim.studies.expand.expand`)
    :param name: study name, for the progress line
    :param out: output folder
    :param study_text: the study file, stored as ``study.yaml``
    :param resume: reuse the store's done cells; without it an existing store is an error
    :param client: a connected Dask client to use (else one is made from ``workers`` /
        ``scheduler`` and closed at the end)
    :param workers: worker processes of the local cluster (default: one per core); never
        more than the distinct cells to compute
    :param scheduler: address of an existing scheduler
    :param stream: where the progress line goes (None: nowhere)
    :raises InputError: if ``out`` holds results and ``resume`` is False
    :raises StudyInterrupted: on Ctrl-C, after the store is written
    """
    start = time.monotonic()
    store = ResultStore(out)
    if store.exists() and not resume:
        raise InputError(f'{out} already holds study results: pass --resume to reuse its '
                         'finished cells, or choose another --out')
    done = store.done() if resume else {}
    store.start(study_text)
    groups: Dict[str, List[Cell]] = {}
    reused = 0
    for cell in cells:
        if cell.hash in done:
            store.add(_relabel(done[cell.hash], cell), journal=False)
            reused += 1
        else:
            groups.setdefault(cell.hash, []).append(cell)
    progress = Progress(name, len(cells), reused, stream=stream)
    stale = len(set(done) - {cell.hash for cell in cells})
    if stale:
        progress.note(f'[{name}] {stale} stored cell{"s" if stale != 1 else ""} of {out} '
                      'match no cell of this study (other inputs, settings or code): '
                      'dropped from the table')
    outcome = StudyOutcome([], len(cells), 0, reused, 0, Path(out), 0.0)
    try:
        if groups:
            if client is not None:
                _compute(client, groups, store, progress, outcome)
            else:
                # No more local workers than distinct cells: the others would only start.
                own_workers = min(workers or default_workers(), len(groups))
                with dask_client(workers=own_workers, scheduler=scheduler) as own:
                    _compute(own, groups, store, progress, outcome)
        else:
            progress.note(f'[{name}] all {len(cells)} cells reused from {out}')
    except KeyboardInterrupt:
        progress.end()
        with _interrupts_ignored():
            store.close()
        outcome.records = [store.records[i] for i in sorted(store.records)]
        outcome.wall_s = time.monotonic() - start
        raise StudyInterrupted(outcome) from None
    except BaseException:
        store.close()  # e.g. an unreachable scheduler: keep what is done, leave no stub
        raise
    store.close()
    outcome.records = [store.records[i] for i in sorted(store.records)]
    outcome.wall_s = time.monotonic() - start
    return outcome


def _lines(groups: Dict[str, List[Cell]], workers: int = 1) -> List[List[str]]:
    """Return the tasks: the distinct cells' hashes, neighbours along the speed together.

    Cells solved by shooting that differ only in engine speed form a line
    (:func:`~rattle_sim.studies.cells.line_key`), run as tasks of at most
    :data:`LINE_CELLS` cells in order of speed, each seeded from the one before
    (:func:`~rattle_sim.studies.cells.run_line`); every other cell is a task of its own.
    A small study's lines are cut shorter, so that there are some four tasks per worker
    to share out.

    :param groups: the distinct cells by hash
    :param workers: the cluster's workers
    """
    size = max(1, min(LINE_CELLS, math.ceil(len(groups) / (4 * max(workers, 1)))))
    lines: Dict[str, List[str]] = {}
    tasks = []
    for digest, group in groups.items():
        cell = group[0]
        if cell.settings.shoots:
            lines.setdefault(line_key(cell), []).append(digest)
        else:
            tasks.append([digest])
    for digests in lines.values():
        digests.sort(key=lambda d: groups[d][0].rpm)
        tasks.extend(digests[i:i + size] for i in range(0, len(digests), size))
    return tasks


def _compute(client, groups: Dict[str, List[Cell]], store: ResultStore, progress: Progress,
             outcome: StudyOutcome) -> None:
    """Submit one task per distinct cell and store each result as it comes back."""
    from distributed import as_completed
    outcome.cluster = _cluster_line(client)
    todo = sum(len(g) for g in groups.values())
    progress.begin(f'[{progress.name}] {progress.total} cells: {todo} to compute'
                   + (f', {progress.reused} reused' if progress.reused else '')
                   + f'; {outcome.cluster}')
    if not client.scheduler_info().get('workers'):
        progress.note(f'[{progress.name}] the scheduler has no workers yet: the cells wait '
                      'for the first one (start one with: dask worker ADDRESS)')
    futures = {}
    workers = len(client.scheduler_info().get('workers', {})) or 1
    for digests in _lines(groups, workers):
        if len(digests) == 1:
            future = client.submit(run_cell, groups[digests[0]][0], pure=False, retries=RETRIES)
        else:
            future = client.submit(run_line, [groups[d][0] for d in digests], pure=False,
                                   retries=RETRIES)
        futures[future] = digests
    try:
        for future in as_completed(futures):
            digests = futures.pop(future)
            try:
                results, message = future.result(), None
            except Exception as exc:  # noqa: B902 - a cell's own failure, reported as a row
                results, message = None, _failure(exc)
            future.release()
            if len(digests) == 1 and not isinstance(results, list):
                results = [results]
            for i, digest in enumerate(digests):
                result = results[i] if results is not None else None
                failure = message or (result if isinstance(result, str) else None)
                for cell in groups[digest]:
                    record = error_record(cell, failure) if failure else _relabel(result, cell)
                    store.add(record)
                    outcome.computed += 1
                    outcome.failed += int(bool(failure))
                    if failure:
                        progress.note(f'[{progress.name}] cell {cell.index} ({cell.label()}) '
                                      f'failed: {failure}')
                    progress.cell_done(failed=bool(failure))
    finally:
        if futures:
            with _interrupts_ignored():
                client.cancel(list(futures))
