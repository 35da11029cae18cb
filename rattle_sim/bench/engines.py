"""Benchmark: the exact and the DOPRI5 engine side by side on every cell of the paper.

Per cell, in one process, the two engines run alternately (exact, dopri5, then
dopri5, exact, ...), each ``duration_s`` from the static point with every output
sample recorded at the output rate ("uniform"); the exact engine runs once more
recording only the last windows ("coarse", as ``simulate(coarse=True)`` does for a
fixed duration).  The real-time factor is simulated seconds per second of the
engine's own work (its ``advance`` calls, wall clock and CPU time); the window
analysis is the same for both engines and not timed, and each run writes its windows'
rows into one buffer that it reuses (fresh arrays of megabytes would add their page
faults).  With ``repeat`` the round runs that many times and the fastest run of each
kind counts (as ``timeit`` does: on a shared machine, load only ever slows a run down).

Accuracy is measured against DOPRI5 at rtol 1e-9 over the same duration: the P-P
of the last 20 firing cycles on every no-impact cell, the impact type on every
cell, and on a rattling cell (chaotic, no single P-P) the mean P-P of the last
windows against the spread DOPRI5 itself shows across tolerances 1e-6 to 1e-9
(each tolerance's mean +- two standard errors).  On a rattling cell DOPRI5 runs once
more with the clutch smoothing sigma_c ten times the preset's (rtol 1e-8): the smoothed
model nearer its limit, which the exact engine integrates, shows how much of the gap
between the engines is the smoothing's.
"""

import dataclasses
import math
import statistics
import time
from typing import Callable, Sequence, Union

from rattle_sim.errors import ParameterError
from rattle_sim.model.scenario import build_scenario, Scenario
from rattle_sim.paper.tables import paper_cells
from rattle_sim.solve.engines import DEFAULT_SAMPLE_RATE_HZ, EngineOptions, make_stepper
from rattle_sim.solve.simulate import simulate
from rattle_sim.solve.trace import Impact, relative_change, TraceSpec, window_metrics
from rattle_sim.solve.warming import warm_up

__all__ = ['ACCURACY_GOAL', 'bench_cell', 'events_line', 'GEARBOX_CELLS', 'gearbox_scaling',
           'gearbox_scenario', 'page_lines', 'REFERENCE_RTOL', 'run_bench', 'RTF_GOAL',
           'sample_rate_study', 'scaling_line', 'sharper_clutch', 'SPEEDUP_GOAL',
           'summary_lines', 'timed_run']

#: Tolerance of the DOPRI5 accuracy reference.
REFERENCE_RTOL = 1e-9

#: Tolerances whose spread a rattling cell's mean P-P is compared with.
SPREAD_RTOLS = (1e-6, 1e-7, 1e-8, 1e-9)

#: Required agreement of a no-impact cell's P-P with the reference.
ACCURACY_GOAL = 0.01

#: Real-time factor goal of the exact engine's worst cell (uniform 100 kHz output).
RTF_GOAL = 100.0

#: Goal for the exact engine's speedup over DOPRI5 in the same run (worst cell).
SPEEDUP_GOAL = 8.0

#: Factor on the preset's clutch smoothing sigma_c of the smoothing check on rattling cells.
SHARPER_SMOOTHING = 10.0

#: DOPRI5 tolerance of the smoothing check.
SHARPER_RTOL = 1e-8

#: Firing cycles per analysis window.
WINDOW_CYCLES = 20

#: Windows at the end of a run whose P-P statistics describe a rattling cell.
STATISTICS_WINDOWS = 10

#: The gearbox cells (``--cells gearbox_4:wot:1800``, any condition and speed): the
#: five-speed preset in 3rd with these of its loose pairs, for the cost per loose pair.
GEARBOX_CELLS = {'gearbox_1': ('fifth',), 'gearbox_2': ('fourth', 'fifth'),
                 'gearbox_4': ('first', 'second', 'fourth', 'fifth')}

#: The preset the gearbox cells take their pairs from.
GEARBOX_PRESET = 'five_speed'


def gearbox_scenario(name: str, condition: str, rpm: float) -> Scenario:
    """Return the scenario of a gearbox cell (:data:`GEARBOX_CELLS`).

    :param name: e.g. ``gearbox_4``
    :param condition: ``wot`` or ``coast``
    :param rpm: engine speed [rev/min]
    """
    from rattle_sim.model.presets import load_preset, preset_from_data

    base = load_preset(GEARBOX_PRESET)
    box = dict(base.data['gearbox'])
    keep = set(GEARBOX_CELLS[name]) | {box['gear']}
    box['pairs'] = [p for p in box['pairs'] if p['name'] in keep]
    preset = preset_from_data(f'{GEARBOX_PRESET}[{name}]', dict(base.data, gearbox=box),
                              base.inertia_reading)
    return build_scenario(preset, condition, rpm)


def _chosen_cells(cells: Union[Sequence[str], None]) -> list:
    """Return ``(label, condition, rpm, scenario, loose pairs)`` of the cells to run."""
    chosen = [(cell.preset, cell.condition, cell.rpm, None, 1) for cell in paper_cells()
              if not cells or f'{cell.preset}:{cell.condition}:{cell.rpm:.0f}' in cells]
    for name in cells or ():
        label, _, rest = name.partition(':')
        if label in GEARBOX_CELLS:
            condition, _, rpm = rest.partition(':')
            try:
                scenario = gearbox_scenario(label, condition, float(rpm))
            except ValueError:
                raise ParameterError('cells', name, 'a gearbox cell is written '
                                     f'{label}:CONDITION:RPM') from None
            chosen.append((label, condition, float(rpm), scenario,
                           len(GEARBOX_CELLS[label])))
    if not chosen:
        raise ParameterError('cells', list(cells), 'no paper cell (or gearbox cell: '
                             f'{", ".join(GEARBOX_CELLS)}) is called so')
    return [(label, condition, rpm, scenario or build_scenario(label, condition, rpm), loose)
            for label, condition, rpm, scenario, loose in chosen]


def timed_run(engine: str, scenario, duration_s: float, *, rtol: float = 1e-6,
              sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ, coarse: bool = False) -> dict:
    """Run one engine for ``duration_s`` in windows of 20 firing cycles and time its work.

    Each window's rows are analysed before the next, so every window reuses one buffer
    (``advance(..., out=)``), as a streaming analysis does.

    :param engine: engine name
    :param scenario: the scenario
    :param duration_s: simulated time [s]
    :param rtol: DOPRI5 tolerance
    :param sample_rate_hz: output sample rate [Hz]
    :param coarse: record only the last :data:`STATISTICS_WINDOWS` windows
    :return: wall and CPU seconds of the engine's ``advance`` calls, the real-time
        factors, the metrics of each recorded window, and the engine's counters
    """
    stepper = make_stepper(engine, scenario, EngineOptions(sample_rate_hz=sample_rate_hz,
                                                           rtol=rtol))
    spec = TraceSpec.from_driveline(scenario.driveline)
    window = WINDOW_CYCLES / scenario.firing_hz
    n_windows = int(math.floor(duration_s / window + 1e-9))
    wall = cpu = 0.0
    windows = []
    buffer = None   # each window's rows, read before the next (fresh ones cost page faults)
    for k in range(1, n_windows + 1):
        record = not coarse or k > n_windows - STATISTICS_WINDOWS
        need = stepper.row_capacity(k * window)
        if record and (buffer is None or len(buffer) < need):
            buffer = stepper.layout.rows(need + 16)
        start, start_cpu = time.perf_counter(), time.process_time()
        rows = stepper.advance(k * window, record=record, out=buffer if record else None)
        wall += time.perf_counter() - start
        cpu += time.process_time() - start_cpu
        if record and k > n_windows - STATISTICS_WINDOWS:
            windows.append(window_metrics(rows, spec, scenario.firing_hz))
    simulated = n_windows * window
    return {'engine': engine, 'simulated_s': simulated, 'wall_s': wall, 'cpu_s': cpu,
            'real_time_factor': simulated / wall if wall > 0 else math.inf,
            'cpu_real_time_factor': simulated / cpu if cpu > 0 else math.inf,
            'windows': windows, 'solver': dict(stepper.describe(), **stepper.counters())}


def sharper_clutch(scenario: Scenario, factor: float) -> Scenario:
    """Return the scenario with its clutch smoothing sigma_c times ``factor``.

    The rest of the scenario is kept: its preset's data otherwise, condition, speed,
    throttle and damping ratio.
    """
    data = dict(scenario.preset.data)
    data['clutch_smoothing'] = factor * float(data['clutch_smoothing'])
    preset = dataclasses.replace(scenario.preset, data=data)
    return build_scenario(preset, scenario.condition, scenario.rpm, throttle=scenario.throttle,
                          damping_ratio=scenario.damping_ratio)


def _pp(run: dict) -> tuple:
    """Return the last window's (engaged, unloaded) P-P and impact type."""
    last = run['windows'][-1]
    return last.engaged.pp_acceleration_m_s2, last.unloaded.pp_acceleration_m_s2, last.impact


def _mean_pp(run: dict) -> dict:
    """Return the mean and standard error of the recorded windows' P-P per gear pair."""
    result = {}
    for gear in ('engaged', 'unloaded'):
        values = [getattr(w, gear).pp_acceleration_m_s2 for w in run['windows']]
        se = statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else 0.0
        result[gear] = {'mean': statistics.fmean(values), 'standard_error': se}
    return result


def _summary(run: dict) -> dict:
    engaged, unloaded, impact = _pp(run)
    solver = run['solver']
    keep = ('events_per_s', 'modes_visited', 'matrix_vector_products', 'steps', 'nstep',
            'nreject', 'nfev', 'rtol', 'mode_build_s')
    return {'real_time_factor': run['real_time_factor'],
            'cpu_real_time_factor': run['cpu_real_time_factor'], 'wall_s': run['wall_s'],
            'engaged_pp_m_s2': engaged, 'unloaded_pp_m_s2': unloaded, 'impact': impact.value,
            'mean_pp': _mean_pp(run),
            'solver': {k: solver[k] for k in keep if k in solver}}


def bench_cell(scenario, *, duration_s: float = 10.0, repeat: int = 1,
               reference: bool = True, sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ) -> dict:
    """Benchmark one scenario: both engines alternately, the coarse figure, the accuracy.

    :param scenario: the scenario
    :param duration_s: simulated seconds per run
    :param repeat: rounds of runs (each engine alternately, then the coarse run); the
        fastest run of each counts, as with ``timeit``: a shared machine's load only slows
        a run down
    :param reference: also run the DOPRI5 references (rtol 1e-9; more on rattling cells)
    :param sample_rate_hz: output sample rate [Hz]
    """
    runs = {'exact': [], 'dopri5': [], 'coarse': []}
    for r in range(max(1, repeat)):
        order = ('exact', 'dopri5') if r % 2 == 0 else ('dopri5', 'exact')
        for engine in order:
            runs[engine].append(timed_run(engine, scenario, duration_s,
                                          sample_rate_hz=sample_rate_hz))
        runs['coarse'].append(timed_run('exact', scenario, duration_s,
                                        sample_rate_hz=sample_rate_hz, coarse=True))
    entry = {}
    for name, items in runs.items():
        items.sort(key=lambda run: run['wall_s'])
        entry[name] = _summary(items[0])
        entry[name]['real_time_factors'] = [run['real_time_factor'] for run in items]
    entry['speedup'] = entry['exact']['real_time_factor'] / entry['dopri5']['real_time_factor']
    entry['cpu_speedup'] = (entry['exact']['cpu_real_time_factor']
                            / entry['dopri5']['cpu_real_time_factor'])
    if not reference:
        return entry
    ref = timed_run('dopri5', scenario, duration_s, rtol=REFERENCE_RTOL,
                    sample_rate_hz=sample_rate_hz)
    ref_engaged, ref_unloaded, ref_impact = _pp(ref)
    quiet = ref_impact == Impact.NONE
    accuracy = {'reference_rtol': REFERENCE_RTOL, 'reference_impact': ref_impact.value,
                'reference_engaged_pp_m_s2': ref_engaged,
                'reference_unloaded_pp_m_s2': ref_unloaded, 'no_impact': quiet}
    for name in ('exact', 'dopri5', 'coarse'):
        e = entry[name]
        accuracy[name] = {'impact_agrees': e['impact'] == ref_impact.value}
        if quiet:
            accuracy[name]['engaged_rel_error'] = relative_change(e['engaged_pp_m_s2'],
                                                                  ref_engaged)
            accuracy[name]['unloaded_rel_error'] = relative_change(e['unloaded_pp_m_s2'],
                                                                   ref_unloaded)
    if not quiet:
        # a rattling cell: the exact mean P-P against DOPRI5's spread across tolerances
        means = {1e-6: _mean_pp(runs['dopri5'][0]), REFERENCE_RTOL: _mean_pp(ref)}
        for rtol in SPREAD_RTOLS:
            if rtol not in means:
                means[rtol] = _mean_pp(timed_run('dopri5', scenario, duration_s, rtol=rtol,
                                                 sample_rate_hz=sample_rate_hz))
        spread = {}
        for gear in ('engaged', 'unloaded'):
            lo = min(m[gear]['mean'] - 2.0 * m[gear]['standard_error'] for m in means.values())
            hi = max(m[gear]['mean'] + 2.0 * m[gear]['standard_error'] for m in means.values())
            value = entry['exact']['mean_pp'][gear]['mean']
            spread[gear] = {'dopri5_means': {f'{r:g}': means[r][gear]['mean']
                                             for r in SPREAD_RTOLS},
                            'low': lo, 'high': hi, 'exact_mean': value,
                            'within': lo <= value <= hi}
        accuracy['rattling_spread'] = spread
        sharper_scenario = sharper_clutch(scenario, SHARPER_SMOOTHING)
        sharper = _mean_pp(timed_run('dopri5', sharper_scenario, duration_s, rtol=SHARPER_RTOL,
                                     sample_rate_hz=sample_rate_hz))
        check = {'clutch_smoothing': float(sharper_scenario.preset.data['clutch_smoothing']),
                 'rtol': SHARPER_RTOL}
        for gear in ('engaged', 'unloaded'):
            value = spread[gear]['exact_mean']
            near = sharper[gear]
            check[gear] = {
                'dopri5_mean': near['mean'], 'standard_error': near['standard_error'],
                'gap': relative_change(value, near['mean']),
                'gap_at_preset_smoothing': relative_change(value, means[REFERENCE_RTOL][gear][
                    'mean']),
                'within': abs(value - near['mean']) <= 2.0 * near['standard_error']}
        accuracy['smoothing_check'] = check
    entry['accuracy'] = accuracy
    return entry


def run_bench(*, duration_s: float = 10.0, repeat: int = 1, reference: bool = True,
              sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
              cells: Union[Sequence[str], None] = None,
              progress: Union[Callable[[str], None], None] = None) -> dict:
    """Benchmark every paper cell (or those named in ``cells``); return a JSON-ready report.

    :param duration_s: simulated duration per run [s]
    :param repeat: rounds of runs per cell (the fastest run of each kind is reported)
    :param reference: run the DOPRI5 accuracy references
    :param sample_rate_hz: output sample rate [Hz]
    :param cells: ``preset:condition:rpm`` names to run, or None for every paper cell; the
        gearbox cells (:data:`GEARBOX_CELLS`, e.g. ``gearbox_4:wot:1800``) run when named
    :param progress: optional callback(message)
    """
    say = progress or (lambda message: None)
    chosen = _chosen_cells(cells)
    scenarios = [scenario for _, _, _, scenario, _ in chosen]
    longest = max(WINDOW_CYCLES / scenario.firing_hz for scenario in scenarios)
    if duration_s < longest * (1.0 - 1e-9):
        msg = (f'is shorter than one analysis window ({WINDOW_CYCLES} firing cycles, '
               f'{longest:.3g} s at the slowest cell chosen)')
        raise ParameterError('--duration', duration_s, msg)
    jit = {engine: warm_up(engine) for engine in ('exact', 'dopri5')}
    say('JIT ready in ' + ', '.join(f'{k} {v:.2f} s' for k, v in jit.items()))
    report_cells = []
    for label, condition, rpm, scenario, loose in chosen:
        entry = bench_cell(scenario, duration_s=duration_s, repeat=repeat,
                           reference=reference, sample_rate_hz=sample_rate_hz)
        entry.update({'preset': label, 'condition': condition, 'rpm': rpm,
                      'loose_pairs': loose,
                      'exact_s_per_simulated_s': 1.0 / entry['exact']['real_time_factor']})
        report_cells.append(entry)
        say(_cell_line(entry))
    goals = [c for c in report_cells if c['preset'] not in GEARBOX_CELLS] or report_cells
    worst = min(goals, key=lambda c: c['exact']['real_time_factor'])  # the paper's cells
    slowest = min(goals, key=lambda c: c['speedup'])
    report = {
        'duration_s': duration_s, 'sample_rate_hz': sample_rate_hz, 'repeat': repeat,
        'jit_ready_s': jit, 'cells': report_cells,
        'worst_real_time_factor': worst['exact']['real_time_factor'],
        'worst_cell': f"{worst['preset']} {worst['condition']} {worst['rpm']:.0f}",
        'worst_coarse_real_time_factor': min(c['coarse']['real_time_factor']
                                             for c in goals),
        'worst_cpu_real_time_factor': min(c['exact']['cpu_real_time_factor']
                                          for c in goals),
        'rtf_goal': RTF_GOAL, 'rtf_goal_met': worst['exact']['real_time_factor'] >= RTF_GOAL,
        'worst_speedup': slowest['speedup'],
        'worst_speedup_cell': f"{slowest['preset']} {slowest['condition']} "
                              f"{slowest['rpm']:.0f}",
        'speedup_goal': SPEEDUP_GOAL, 'speedup_goal_met': slowest['speedup'] >= SPEEDUP_GOAL,
    }
    gearbox = [c for c in report_cells if c['preset'] in GEARBOX_CELLS]
    if gearbox:
        report['gearbox_scaling'] = gearbox_scaling(gearbox)
    if reference:
        errors = [max(c['accuracy']['exact']['engaged_rel_error'],
                      c['accuracy']['exact']['unloaded_rel_error'])
                  for c in report_cells if c['accuracy']['no_impact']]
        report.update({
            'accuracy_goal': ACCURACY_GOAL,
            'worst_accuracy_error': max(errors) if errors else None,
            'accuracy_goal_met': all(e <= ACCURACY_GOAL for e in errors),
            'impact_types_agree': all(c['accuracy']['exact']['impact_agrees']
                                      for c in report_cells),
            'rattling_means_within_spread': all(
                s['within'] for c in report_cells
                for s in c['accuracy'].get('rattling_spread', {}).values())})
        checks = [c['accuracy']['smoothing_check'][gear] for c in report_cells
                  if 'smoothing_check' in c['accuracy'] for gear in ('engaged', 'unloaded')]
        if checks:
            report['smoothing_check'] = {
                'factor': SHARPER_SMOOTHING, 'rtol': SHARPER_RTOL,
                'worst_gap': max(c['gap'] for c in checks),
                'worst_gap_at_preset_smoothing': max(c['gap_at_preset_smoothing']
                                                     for c in checks),
                'within_two_standard_errors': all(c['within'] for c in checks)}
    return report


def gearbox_scaling(cells: Sequence[dict]) -> list:
    """Return how the exact engine's cost grows with the loose pairs, per condition and speed.

    Within each group of gearbox cells of one condition and speed, each cell's seconds per
    simulated second are set against those of the cell with the fewest loose pairs: the
    growth is at most linear where ``t(n) / t(n0) <= n / n0``.  Beside it, the events the
    engine handled per simulated second (each loose gear impacts at its own rate) and the
    cost per event [µs], which stays flat where the engine's work grows with the events.

    :param cells: the gearbox cells' bench entries (``loose_pairs``,
        ``exact_s_per_simulated_s``, ``condition``, ``rpm`` and the exact engine's
        ``solver.events_per_s``, if there)
    :return: one entry per group: ``condition``, ``rpm``, ``rows`` (``loose_pairs``,
        ``s_per_simulated_s``, ``ratio``, ``linear_bound``, ``events_per_s``,
        ``us_per_event``) and ``at_most_linear``
    """
    groups = {}
    for cell in cells:
        groups.setdefault((cell['condition'], cell['rpm']), []).append(cell)
    scaling = []
    for (condition, rpm), group in groups.items():
        group = sorted(group, key=lambda c: c['loose_pairs'])
        base = group[0]
        rows = []
        for c in group:
            events = sum(((c.get('exact') or {}).get('solver') or {}).get(
                'events_per_s', {}).values())
            rows.append({'loose_pairs': c['loose_pairs'],
                         's_per_simulated_s': c['exact_s_per_simulated_s'],
                         'ratio': c['exact_s_per_simulated_s'] / base['exact_s_per_simulated_s'],
                         'linear_bound': c['loose_pairs'] / max(base['loose_pairs'], 1),
                         'events_per_s': events,
                         'us_per_event': 1e6 * c['exact_s_per_simulated_s'] / events
                         if events else None})
        scaling.append({'condition': condition, 'rpm': rpm, 'rows': rows,
                        'at_most_linear': all(r['ratio'] <= r['linear_bound'] for r in rows)})
    return scaling


def scaling_line(group: dict) -> str:
    """Return one line of :func:`gearbox_scaling`: each cell's cost and ratio, and the verdict."""
    figures = '; '.join(f"{r['loose_pairs']} loose: {r['s_per_simulated_s']:.4f} s "
                        f"({r['ratio']:.2f}x, linear {r['linear_bound']:g}x"
                        + (f", {r['events_per_s']:.0f} events/s, {r['us_per_event']:.1f} "
                           'us per event' if r['us_per_event'] else '') + ')'
                        for r in group['rows'])
    return (f"gearbox cost, {group['condition']} {group['rpm']:.0f} rpm, exact s per simulated "
            f's: {figures}; at most linear in the loose pairs: '
            f"{'met' if group['at_most_linear'] else 'NOT met'}")


def _cell_line(entry: dict) -> str:
    e, d, c = entry['exact'], entry['dopri5'], entry['coarse']
    line = (f"{entry['preset']:16s} {entry['condition']:5s} {entry['rpm']:5.0f} rpm  "
            f"exact RTF {e['real_time_factor']:6.1f} (CPU {e['cpu_real_time_factor']:6.1f})  "
            f"dopri5 {d['real_time_factor']:5.1f}  speedup {entry['speedup']:5.1f}  "
            f"coarse {c['real_time_factor']:6.1f}")
    accuracy = entry.get('accuracy')
    if accuracy:
        if accuracy['no_impact']:
            err = max(accuracy['exact']['engaged_rel_error'],
                      accuracy['exact']['unloaded_rel_error'])
            line += f'  P-P vs rtol 1e-9 {100 * err:.3f} %'
        else:
            spread = accuracy['rattling_spread']['unloaded']
            line += (f"  mean P-P {spread['exact_mean']:.0f} in [{spread['low']:.0f}, "
                     f"{spread['high']:.0f}]: {'yes' if spread['within'] else 'NO'}")
            if not spread['within']:
                line += f' ({100 * _outside(spread):.2f} % outside)'
            check = accuracy['smoothing_check']
            near = check['unloaded']
            line += (f"; dopri5 at sigma_c {check['clutch_smoothing']:g} "
                     f"{near['dopri5_mean']:.0f} (gap {100 * near['gap']:.3f} %, "
                     f"{100 * near['gap_at_preset_smoothing']:.3f} % at the preset's)")
        same = 'same' if accuracy['exact']['impact_agrees'] else 'DIFFERS'
        line += f"  impact {e['impact']} ({same})"
    return line


def _outside(spread: dict) -> float:
    """Return how far the exact mean lies outside DOPRI5's spread, relative to the edge."""
    value, lo, hi = spread['exact_mean'], spread['low'], spread['high']
    edge = lo if value < lo else hi
    return abs(value - edge) / abs(edge) if edge else math.inf


def events_line(entry: dict) -> str:
    """Return a cell's exact-engine work: events per simulated second by kind, modes."""
    solver = entry['exact']['solver']
    rates = ', '.join(f'{k} {v:.0f}' for k, v in solver['events_per_s'].items() if v)
    return (f"  {entry['preset']:16s} {entry['condition']:5s} {entry['rpm']:5.0f}: events/s "
            f"{rates or 'none'}; modes {solver['modes_visited']}; "
            f"{solver['matrix_vector_products'] / max(entry['exact']['wall_s'], 1e-300):.3g} "
            'matrix-vector products per wall second')


def sample_rate_study(preset: str = 'clutch_a', condition: str = 'wot', rpm: float = 1800.0, *,
                      rates=(12.5e3, 25e3, 50e3, 100e3, 200e3, 400e3), duration_s: float = 1.0,
                      engine: str = 'exact') -> list:
    """Return the P-P at rising sample rates, to show convergence of the impact peaks."""
    scenario = build_scenario(preset, condition, rpm)
    rows = []
    for rate in rates:
        r = simulate(scenario, engine=engine, duration_s=duration_s,
                     options=EngineOptions(sample_rate_hz=rate))
        rows.append({'sample_rate_hz': rate,
                     'engaged_pp_m_s2': r.engaged.pp_acceleration_m_s2,
                     'unloaded_pp_m_s2': r.unloaded.pp_acceleration_m_s2})
    return rows


def summary_lines(report: dict) -> list:
    """Return the bench's closing lines: the worst cells against the goals, then each cell's work.

    :param report: :func:`run_bench`'s report (with ``sample_rate_study`` if it was run)
    """
    lines = [
        f"worst real-time factor of the exact engine at {report['sample_rate_hz']:g} Hz "
        f"output over the whole run: {report['worst_real_time_factor']:.1f} "
        f"({report['worst_cell']}; CPU time {report['worst_cpu_real_time_factor']:.1f}); "
        f"goal >= {report['rtf_goal']:g}: {'met' if report['rtf_goal_met'] else 'NOT met'}",
        f"worst speedup over dopri5 in the same run {report['worst_speedup']:.1f} "
        f"({report['worst_speedup_cell']}); goal >= {report['speedup_goal']:g}: "
        f"{'met' if report['speedup_goal_met'] else 'NOT met'}",
        'coarse outside the analysed windows: worst real-time factor '
        f"{report['worst_coarse_real_time_factor']:.1f}"]
    if 'worst_accuracy_error' in report:
        worst = report['worst_accuracy_error']
        lines.append(
            'accuracy vs dopri5 rtol 1e-9: worst P-P error on no-impact cells '
            f"{'-' if worst is None else f'{100 * worst:.3f} %'} (goal <= "
            f"{100 * report['accuracy_goal']:g} %: "
            f"{'met' if report['accuracy_goal_met'] else 'NOT met'}); impact types "
            f"{'identical' if report['impact_types_agree'] else 'DIFFER'}; rattling means "
            f"{'within' if report['rattling_means_within_spread'] else 'NOT within'} "
            "dopri5's spread over rtol 1e-6..1e-9")
    check = report.get('smoothing_check')
    if check:
        lines.append(
            f"smoothing check on rattling cells: dopri5 with sigma_c x {check['factor']:g} "
            f"(rtol {check['rtol']:g}) lies within {100 * check['worst_gap']:.3f} % of the "
            f"exact means ({100 * check['worst_gap_at_preset_smoothing']:.3f} % at the "
            "preset's sigma_c), "
            + ('all within 2 standard errors: the gap is the smoothing'
               if check['within_two_standard_errors'] else 'NOT all within 2 standard errors'))
    lines += [scaling_line(group) for group in report.get('gearbox_scaling', [])]
    lines += [events_line(cell) for cell in report['cells']]
    lines += [f"  sample rate {row['sample_rate_hz']:8.0f} Hz: P-P engaged "
              f"{row['engaged_pp_m_s2']:.5g}, unloaded {row['unloaded_pp_m_s2']:.5g} m/s^2"
              for row in report.get('sample_rate_study', [])]
    return lines


def _spread(values: Sequence[float]) -> str:
    """Return the range of a figure over the rounds, ``lo-hi`` (one value: itself)."""
    lo, hi = min(values), max(values)
    return f'{lo:.1f}' if len(values) == 1 else f'{lo:.1f}-{hi:.1f}'


def page_lines(report: dict) -> list:
    """Return the Markdown body of the engine bench's dated page.

    :param report: :func:`run_bench`'s report
    """
    from rattle_sim.bench.page import markdown_table

    rounds = report['repeat']
    lines = [f"Each cell runs {report['duration_s']:g} s simulated from the static point, every "
             f"sample recorded at {report['sample_rate_hz']:g} Hz, in {rounds} round"
             f"{'s' if rounds != 1 else ''}: the exact engine and dopri5 (rtol 1e-6) "
             'alternately, then the exact engine recording only the last '
             f'{STATISTICS_WINDOWS} windows ("coarse"). A real-time factor is simulated '
             "seconds per second of the engine's own work; the best round counts, and the "
             'spread is the range over the rounds.', '', '## Real-time factors', '']
    rows = []
    for cell in report['cells']:
        e, d, c = cell['exact'], cell['dopri5'], cell['coarse']
        rows.append([f"{cell['preset']} {cell['condition']} {cell['rpm']:.0f}",
                     f"{e['real_time_factor']:.1f}", _spread(e['real_time_factors']),
                     f"{e['cpu_real_time_factor']:.1f}", f"{d['real_time_factor']:.1f}",
                     _spread(d['real_time_factors']), f"{cell['speedup']:.1f}",
                     f"{c['real_time_factor']:.1f}", _spread(c['real_time_factors']),
                     e['impact']])
    lines += markdown_table(['cell', 'exact', 'exact, spread', 'exact, CPU time', 'dopri5',
                             'dopri5, spread', 'speedup', 'coarse', 'coarse, spread',
                             'impact'], rows)
    if any('accuracy' in cell for cell in report['cells']):
        lines += ['', '## Accuracy against dopri5 at rtol 1e-9', '']
        rows = []
        for cell in report['cells']:
            accuracy = cell['accuracy']
            same = 'same' if accuracy['exact']['impact_agrees'] else 'DIFFERS'
            if accuracy['no_impact']:
                error = max(accuracy['exact']['engaged_rel_error'],
                            accuracy['exact']['unloaded_rel_error'])
                figure = f'P-P error {100 * error:.3f} %'
            else:
                spread = accuracy['rattling_spread']['unloaded']
                near = accuracy['smoothing_check']['unloaded']
                figure = (f"mean P-P {spread['exact_mean']:.0f}, dopri5's spread over rtol "
                          f"1e-6..1e-9 [{spread['low']:.0f}, {spread['high']:.0f}]; at sigma_c "
                          f"x {SHARPER_SMOOTHING:g}: {near['dopri5_mean']:.0f} (gap "
                          f"{100 * near['gap']:.3f} %)")
            rows.append([f"{cell['preset']} {cell['condition']} {cell['rpm']:.0f}",
                         f"{cell['exact']['impact']} ({same})", figure])
        lines += markdown_table(['cell', 'impact type', 'unloaded pair'], rows)
    for group in report.get('gearbox_scaling', []):
        lines += ['', f"## Gearbox cost, {group['condition']} {group['rpm']:.0f} rpm", '',
                  "The exact engine's seconds per simulated second (best round) against the "
                  'cell with the fewest loose pairs; at most linear where the ratio stays '
                  'within the ratio of loose pairs. The events (contacts, separations, '
                  'sticks, breakaways, grazes) per simulated second, and the cost per '
                  'event.', '']
        rows = [[r['loose_pairs'], f"{r['s_per_simulated_s']:.4f}", f"{r['ratio']:.2f}",
                 f"{r['linear_bound']:g}", 'yes' if r['ratio'] <= r['linear_bound'] else 'NO',
                 f"{r['events_per_s']:.0f}",
                 '-' if r['us_per_event'] is None else f"{r['us_per_event']:.2f}"]
                for r in group['rows']]
        lines += markdown_table(['loose pairs', 'exact s per simulated s', 'ratio',
                                 'linear bound', 'within', 'events per simulated s',
                                 'µs per event'], rows)
    lines += ['', '## Summary', '', '```text'] + summary_lines(report) + ['```']
    return lines
