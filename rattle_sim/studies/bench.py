"""``rattle-sim bench --study``: study throughput in cells per minute, 1 and 2 workers.

The fixed study is the built-in ``bench_24`` (24 cells: clutch A and C, WOT and coast,
six speeds, 1 s simulated each).  For each worker count a fresh LocalCluster starts, its
workers load the compiled integrator, and the whole study then runs ``repeat`` times,
each into a fresh temporary store (this process writes its Parquet table once before,
so that no run pays for the first import of pyarrow).  The rate is cells per minute of
the median run; cluster start-up is reported apart.  The scaling is the 2-worker rate
over the 1-worker rate (2.0 is ideal).
"""

import os
from pathlib import Path
import statistics
import tempfile
import time
from typing import Callable, Optional, Sequence

from rattle_sim.studies.expand import expand
from rattle_sim.studies.runner import dask_client, run_study, warm_workers
from rattle_sim.studies.spec import load_study
from rattle_sim.studies.store import ResultStore

__all__ = ['BENCH_STUDY', 'MAP_CELLS', 'format_study_bench', 'run_study_bench']

#: The fixed study of the benchmark.
BENCH_STUDY = 'bench_24'

#: Cells of the map whose time the benchmark projects (the issue's goal: 2 minutes).
MAP_CELLS = 1000


def _warm_store() -> None:
    """Write a one-row table once, so that timed runs do not import pyarrow."""
    with tempfile.TemporaryDirectory(prefix='rattle_bench_') as tmp:
        store = ResultStore(Path(tmp))
        store.start('')
        store.add({'index': 0, 'hash': '0', 'error': None, 'inputs': {}})
        store.close()


def run_study_bench(*, workers: Sequence[int] = (1, 2), study: str = BENCH_STUDY,
                    engine: Optional[str] = None, repeat: int = 3,
                    progress: Optional[Callable[[str], None]] = None) -> dict:
    """Run ``study`` on local clusters of each worker count; return a JSON-ready report.

    :param workers: worker counts to measure
    :param study: the study (a built-in name or a file)
    :param engine: engine overriding the study's
    :param repeat: runs per worker count; the median sets the rate
    :param progress: optional callback(message)
    """
    say = progress or (lambda message: None)
    spec = load_study(study)
    cells = expand(spec, engine=engine)
    _warm_store()
    runs = []
    for n in workers:
        load = os.getloadavg()[0]
        started = time.perf_counter()
        walls = []
        with dask_client(workers=n) as client:
            start_s = time.perf_counter() - started
            warm_workers(client)
            for _ in range(max(repeat, 1)):
                with tempfile.TemporaryDirectory(prefix='rattle_bench_') as tmp:
                    begin = time.perf_counter()
                    outcome = run_study(cells, name=spec.name, out=Path(tmp) / spec.name,
                                        client=client, stream=None)
                    walls.append(time.perf_counter() - begin)
        wall = statistics.median(walls)
        ok = [r for r in outcome.records if not r.get('error')]
        entry = {'workers': n, 'cells': len(cells), 'failed': outcome.failed,
                 'wall_s': wall, 'walls_s': walls, 'cells_per_min': 60.0 * len(cells) / wall,
                 'best_cells_per_min': 60.0 * len(cells) / min(walls),
                 'cluster_start_s': start_s, 'load_average_1min': load,
                 'simulated_s_per_cell': statistics.mean(r['simulated_s'] for r in ok)
                 if ok else None,
                 'cell_wall_s_median': statistics.median(r['wall_s'] for r in ok)
                 if ok else None}
        runs.append(entry)
        say(f"{n} worker{'s' if n != 1 else ' '}: {len(cells)} cells in {wall:.2f} s "
            f"(median of {len(walls)}) = {entry['cells_per_min']:.0f} cells/min (best "
            f"{entry['best_cells_per_min']:.0f}; cluster start {start_s:.1f} s; median cell "
            f"{entry['cell_wall_s_median']:.3f} s wall for "
            f"{entry['simulated_s_per_cell']:.2f} s simulated; load average {load:.1f})")
    report = {'study': spec.name, 'engine': cells[0].settings.engine, 'cells': len(cells),
              'repeat': repeat, 'runs': runs}
    if len(runs) >= 2:
        first, last = runs[0], runs[-1]
        report['scaling'] = last['cells_per_min'] / first['cells_per_min']
        report['ideal_scaling'] = last['workers'] / first['workers']
        report['efficiency'] = report['scaling'] / report['ideal_scaling']
    best = max(runs, key=lambda r: r['cells_per_min'])
    report['map_cells'] = MAP_CELLS
    report['map_minutes'] = MAP_CELLS / best['cells_per_min']
    report['map_workers'] = best['workers']
    return report


def format_study_bench(report: dict) -> str:
    """Return the summary lines of :func:`run_study_bench`'s report."""
    lines = []
    if 'scaling' in report:
        lines.append(f"scaling {report['runs'][0]['workers']} -> {report['runs'][-1]['workers']}"
                     f" workers: {report['scaling']:.2f}x (ideal {report['ideal_scaling']:g}x, "
                     f"efficiency {100.0 * report['efficiency']:.0f} %)")
    lines.append(f"engine {report['engine']}: a {report['map_cells']}-cell map of these cells "
                 f"would take {report['map_minutes']:.1f} min with {report['map_workers']} "
                 f"worker{'s' if report['map_workers'] != 1 else ''} (goal with the exact "
                 'engine: 2 min)')
    return '\n'.join(lines)
