"""``rattle-sim bench --study``: study throughput in cells per minute, 1 and 2 workers.

The fixed study is the built-in ``bench_24`` (24 cells: clutch A and C, WOT and coast,
six speeds, 1 s simulated each).  For each worker count a fresh LocalCluster starts, its
workers load the compiled integrator, and the whole study then runs ``repeat`` times,
each into a fresh temporary store (this process writes its Parquet table once before,
so that no run pays for the first import of pyarrow).  The rate is cells per minute of
the median run; cluster start-up is reported apart.  The scaling is the 2-worker rate
over the 1-worker rate (2.0 is ideal).
"""

import math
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

__all__ = ['BENCH_STUDY', 'MAP_CELLS', 'MAP_GOAL_S', 'MAP_METHODS', 'MAP_STUDY', 'QUIET_CELLS',
           'SHOT_CELL_GOAL_S', 'SHOT_SPEEDUP_GOAL', 'format_map_bench', 'format_study_bench',
           'page_lines', 'quiet_cells_bench', 'run_map_bench', 'run_study_bench', 'warm_orbits']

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


#: The mostly quiet map of the shooting comparison: its cells run to steady state.
MAP_STUDY = 'bench_map'

#: The methods the map is timed with, side by side (without and with shooting).
MAP_METHODS = ('simulate', 'auto')

#: The no-impact cells timed one by one: shooting against a 10-s exact run (issue 13).
QUIET_CELLS = (('clutch_b', 'wot', 1800.0), ('clutch_b', 'wot', 3000.0),
               ('clutch_c', 'wot', 1800.0), ('clutch_c', 'wot', 3000.0),
               ('clutch_a', 'wot', 3000.0), ('clutch_c', 'coast', 3000.0),
               ('clutch_modified', 'wot', 3000.0), ('clutch_modified', 'coast', 3000.0),
               ('dmf', 'coast', 3000.0))

#: Goals of issue 13: a shot no-impact cell [s], its speed-up over a 10-s run, a
#: 1,000-cell mostly quiet map on this 2-core machine [s].
SHOT_CELL_GOAL_S = 0.010
SHOT_SPEEDUP_GOAL = 10.0
MAP_GOAL_S = 30.0


def warm_orbits() -> None:
    """Compile everything a shot and a seeded cell call (so that timings exclude it)."""
    from rattle_sim.model.scenario import build_scenario
    from rattle_sim.orbits.steady import steady_state
    from rattle_sim.solve.warming import warm_up
    warm_up('exact')
    first = steady_state(build_scenario('clutch_c', 'wot', 3000.0), method='shooting')
    steady_state(build_scenario('clutch_c', 'wot', 2900.0), method='shooting',
                 seed=first.solution)


def _wall(call) -> float:
    """Return the wall time of one call [s]."""
    begin = time.perf_counter()
    call()
    return time.perf_counter() - begin


def quiet_cells_bench(cells=QUIET_CELLS, *, repeat: int = 5) -> list:
    """Time each no-impact cell by shooting and by a 10-s exact run, in this process.

    The cells are timed in ``repeat`` rounds: each round shoots every cell once, then runs
    every cell once, and each cell keeps its best round.  The rounds spread a cell's tries
    over the whole bench, so that a spell of load from elsewhere (this machine's speed
    varies by up to 2x over seconds) costs a round, not all of a cell's tries.

    :return: per cell: its label, the shot's and the run's best wall time [s], the speed-up
        and the method ``auto`` chose
    """
    from rattle_sim.model.scenario import build_scenario
    from rattle_sim.orbits.steady import steady_state
    from rattle_sim.solve.simulate import simulate
    warm_orbits()
    scenarios = [build_scenario(preset, condition, rpm) for preset, condition, rpm in cells]
    methods = [steady_state(scenario).method for scenario in scenarios]
    shots = [math.inf] * len(cells)
    runs = [math.inf] * len(cells)
    for _ in range(max(repeat, 1)):
        for i, scenario in enumerate(scenarios):
            shots[i] = min(shots[i], _wall(lambda: steady_state(scenario, method='shooting')))
        for i, scenario in enumerate(scenarios):
            runs[i] = min(runs[i], _wall(
                lambda: simulate(scenario, engine='exact', duration_s=10.0)))
    return [{'cell': f'{preset} {condition} {rpm:g}', 'auto_method': method,
             'shooting_s': shot, 'simulate_10s_s': run, 'speedup': run / shot}
            for (preset, condition, rpm), method, shot, run in zip(cells, methods, shots, runs)]


def run_map_bench(*, study: str = MAP_STUDY, workers: int = 2, methods=MAP_METHODS,
                  progress: Optional[Callable[[str], None]] = None) -> dict:
    """Run the map ``study`` with each of ``methods`` on one warm cluster; time each.

    Each run goes into a fresh temporary store on the same LocalCluster, whose workers
    compiled the engine and the orbit code first.  The map time of
    :data:`MAP_CELLS` cells is projected from the measured rate.

    :param study: a built-in study name or a study file (cells run to steady state)
    :param workers: worker processes of the cluster
    :param methods: steady-state methods to compare
    :param progress: optional callback(message)
    """
    say = progress or (lambda message: None)
    spec = load_study(study)
    _warm_store()
    runs = []
    with dask_client(workers=workers) as client:
        client.run(warm_orbits)
        for method in methods:
            cells = expand(spec, method=method)
            load = os.getloadavg()[0]
            with tempfile.TemporaryDirectory(prefix='rattle_bench_') as tmp:
                begin = time.perf_counter()
                outcome = run_study(cells, name=spec.name, out=Path(tmp) / spec.name,
                                    client=client, stream=None)
                wall = time.perf_counter() - begin
            ok = [r for r in outcome.records if not r.get('error')]
            by = {}
            for record in ok:
                by.setdefault(record['steady_state']['method'], []).append(record)
            entry = {'method': method, 'cells': len(cells), 'failed': outcome.failed,
                     'wall_s': wall, 'load_average_1min': load,
                     'map_s': wall * MAP_CELLS / len(cells),
                     'solved_by': {k: len(v) for k, v in sorted(by.items())},
                     'cell_wall_s_median': {k: statistics.median(r['wall_s'] for r in v)
                                            for k, v in sorted(by.items())},
                     'simulated_s_per_cell': {k: statistics.mean(r['simulated_s'] for r in v)
                                              for k, v in sorted(by.items())}}
            runs.append(entry)
            parts = ', '.join(f'{n} by {k} (median {1e3 * entry["cell_wall_s_median"][k]:.1f} '
                              f'ms, {entry["simulated_s_per_cell"][k]:.2f} s simulated)'
                              for k, n in entry['solved_by'].items())
            say(f'method {method}: {len(cells)} cells in {wall:.2f} s on {workers} workers '
                f'({parts}; load average {load:.1f}) -> {MAP_CELLS} cells in '
                f'{entry["map_s"]:.1f} s')
    report = {'study': spec.name, 'workers': workers, 'map_cells': MAP_CELLS,
              'map_goal_s': MAP_GOAL_S, 'runs': runs}
    if len(runs) >= 2:
        report['speedup'] = runs[0]['wall_s'] / runs[-1]['wall_s']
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


def format_map_bench(report: dict, quiet: list) -> str:
    """Return the summary lines of :func:`run_map_bench` and :func:`quiet_cells_bench`."""
    lines = []
    for row in quiet:
        lines.append(f"{row['cell']:<28} shooting {1e3 * row['shooting_s']:6.1f} ms, 10-s exact "
                     f"run {1e3 * row['simulate_10s_s']:6.1f} ms: {row['speedup']:5.1f}x "
                     f"(auto: {row['auto_method']})")
    if quiet:
        shots = [r for r in quiet if r['auto_method'] == 'shooting']
        worst = max(shots, key=lambda r: r['shooting_s']) if shots else None
        if worst is not None:
            slowest = min(r['speedup'] for r in shots)
            met = worst['shooting_s'] <= SHOT_CELL_GOAL_S and slowest >= SHOT_SPEEDUP_GOAL
            lines.append(f"no-impact cells by shooting: at most {1e3 * worst['shooting_s']:.1f} ms"
                         f', at least {slowest:.1f}x faster than a 10-s run (goal '
                         f'<= {1e3 * SHOT_CELL_GOAL_S:g} ms and >= {SHOT_SPEEDUP_GOAL:g}x): '
                         f"{'met' if met else 'NOT met'}")
    for run in report['runs']:
        lines.append(f"{report['map_cells']}-cell map ({report['study']}'s mix) with method "
                     f"{run['method']:<8}: {run['map_s']:6.1f} s on {report['workers']} workers "
                     f"(goal with shooting: <= {report['map_goal_s']:g} s)")
    if 'speedup' in report:
        lines.append(f"shooting speeds the map up {report['speedup']:.1f}x")
    return '\n'.join(lines)


def page_lines(report: dict) -> list:
    """Return the Markdown body of the study bench's dated page.

    :param report: :func:`run_study_bench`'s report, with ``quiet_cells``
        (:func:`quiet_cells_bench`) and ``map`` (:func:`run_map_bench`) added
    """
    from rattle_sim.bench.page import markdown_table

    lines = [f"## Throughput: the study {report['study']} ({report['cells']} cells, engine "
             f"{report['engine']})", '',
             f"Each worker count gets a fresh LocalCluster; the study runs {report['repeat']} "
             'times on it, and the rate is that of the median run (the spread: the fastest and '
             'the slowest run).', '']
    rows = [[run['workers'], f"{run['wall_s']:.2f}",
             f"{min(run['walls_s']):.2f}-{max(run['walls_s']):.2f}",
             f"{run['cells_per_min']:.0f}", f"{run['best_cells_per_min']:.0f}",
             f"{run['cluster_start_s']:.1f}",
             '-' if run['cell_wall_s_median'] is None else f"{run['cell_wall_s_median']:.3f}",
             f"{run['load_average_1min']:.1f}"] for run in report['runs']]
    lines += markdown_table(['workers', 'median wall [s]', 'spread [s]', 'cells/min',
                             'best cells/min', 'cluster start [s]', 'median cell wall [s]',
                             'load average'], rows)
    lines += ['', '```text', format_study_bench(report), '```']
    quiet = report.get('quiet_cells') or []
    if quiet:
        lines += ['', '## No-impact cells: shooting against a 10-s exact run', '',
                  'In one process, in rounds (each shoots every cell once, then runs every cell '
                  'once); a cell keeps its best round.', '']
        lines += markdown_table(
            ['cell', 'shooting [ms]', '10-s run [ms]', 'speed-up', 'auto chose'],
            [[row['cell'], f"{1e3 * row['shooting_s']:.1f}",
              f"{1e3 * row['simulate_10s_s']:.1f}", f"{row['speedup']:.1f}",
              row['auto_method']] for row in quiet])
    study_map = report.get('map')
    if study_map:
        lines += ['', f"## The map {study_map['study']}: each method on one warm cluster of "
                      f"{study_map['workers']} workers (one run each)", '']
        lines += markdown_table(
            ['method', 'cells', 'wall [s]', 'solved by', f"{study_map['map_cells']} cells [s]",
             'load average'],
            [[run['method'], run['cells'], f"{run['wall_s']:.2f}",
              ', '.join(f'{k} {n}' for k, n in run['solved_by'].items()),
              f"{run['map_s']:.1f}", f"{run['load_average_1min']:.1f}"]
             for run in study_map['runs']])
        lines += ['', '```text', format_map_bench(study_map, quiet), '```']
    return lines
