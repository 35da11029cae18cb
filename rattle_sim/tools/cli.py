"""The ``rattle-sim`` command line: thin verbs over the numerical core.

Every subcommand returns an exit code: 0 on success, 1 when a run fails, 2
for bad arguments or parameters (with a one-line message naming the field).
"""

import argparse
import json
from pathlib import Path
import sys
from typing import Sequence, Union

import numpy as np
import yaml

from rattle_sim import __version__
from rattle_sim.errors import (
    exit_code, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, OutputError, ParameterError, RattleSimError)
from rattle_sim.model import schema, units
from rattle_sim.model.conditions import CONDITIONS
from rattle_sim.model.presets import INERTIA_READINGS, PRESET_NAMES
from rattle_sim.tools.args import schema_value as _value

__all__ = ['build_parser', 'main']


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


#: Most local Dask workers per CPU core that ``--workers`` accepts (the cells are CPU-bound).
WORKERS_PER_CORE = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr, with exit code 2."""

    def error(self, message: str):
        """Print ``prog: error: message`` on one line and exit with EXIT_USAGE."""
        self.exit(EXIT_USAGE, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def _plot_file(text: str) -> str:
    """Return ``text`` if it names an image file matplotlib can write (by its suffix)."""
    from matplotlib.backend_bases import FigureCanvasBase
    formats = FigureCanvasBase.get_supported_filetypes()
    path = Path(text)
    if path.suffix.lower().lstrip('.') not in formats:
        raise argparse.ArgumentTypeError(f'must end in an image format '
                                         f'({", ".join(sorted(formats))}), got {text!r}')
    if any(parent.exists() and not parent.is_dir() for parent in path.parents):
        raise argparse.ArgumentTypeError(f'its folder is a file, got {text!r}')
    return text


def _finite_number(text: str) -> float:
    """Return ``text`` as a finite float (an argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be a number, got {text!r}') from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be finite, got {text!r}')
    return value


def _fraction(text: str) -> float:
    """Return ``text`` as a step fraction in [1e-4, 1] (an argparse type)."""
    value = _finite_number(text)
    if not 1e-4 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f'must lie in [0.0001, 1], got {text!r}')
    return value


def _point_count(text: str) -> int:
    """Return ``text`` as a whole number of branch points in [2, 10000] (an argparse type)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be a whole number, got {text!r}') from None
    if not 2 <= value <= 10000:
        raise argparse.ArgumentTypeError(f'must lie in [2, 10000], got {text!r}')
    return value


def _add_scenario_arguments(parser: argparse.ArgumentParser, *, preset_required: bool = True,
                            default_condition: str = 'wot') -> None:
    parser.add_argument('--preset', required=preset_required, metavar='P',
                        help=f'preset name ({", ".join(PRESET_NAMES)}) or a YAML preset file')
    parser.add_argument('--condition', choices=CONDITIONS, default=default_condition,
                        help='wot: wide-open throttle; coast: tip-out with the clutch stopper '
                             f'(default: {default_condition})')
    parser.add_argument('--rpm', type=_value(schema.EngineSpeedRpm), default=None, metavar='R',
                        help='engine speed [rev/min] (default: 1800 for wot, 3000 for coast)')
    parser.add_argument('--damping-ratio', type=_value(schema.DampingRatio), default=None,
                        metavar='Z',
                        help="damping ratio per coupling (default: the preset's, 0.124; the "
                             'unloaded mesh uses 0.2 Z)')
    parser.add_argument('--inertia-reading', choices=INERTIA_READINGS, default='corrected',
                        help='corrected: swap the two mislabelled inertias (MODEL_NOTES §2); '
                             'as_printed: use the labels as printed')


def _scenario(args: argparse.Namespace):
    from rattle_sim.model.scenario import build_scenario
    rpm = args.rpm if args.rpm is not None else (1800.0 if args.condition == 'wot' else 3000.0)
    scenario = build_scenario(args.preset, args.condition, rpm,
                              damping_ratio=args.damping_ratio,
                              inertia_reading=args.inertia_reading)
    for note in scenario.notes:
        _stderr(f'warning: {note}')
    return scenario


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f'not JSON serializable: {type(value).__name__}')


def _print_json(data) -> None:
    print(json.dumps(data, indent=2, default=_json_default))


def _damping_line(scenario) -> str:
    names = scenario.driveline.coupling_names
    parts = [f'{name}={c:.4g}' for name, c in zip(names, scenario.damping)]
    return f'damping (zeta={scenario.damping_ratio:g}): ' + ', '.join(parts)


def cmd_params(args: argparse.Namespace) -> int:
    """Print the fully resolved SI parameter set."""
    from rattle_sim.model.scenario import describe
    data = describe(_scenario(args))
    if args.format == 'json':
        _print_json(data)
    else:
        print(yaml.safe_dump(json.loads(json.dumps(data, default=_json_default)),
                             sort_keys=False), end='')
    return EXIT_OK


def cmd_modes(args: argparse.Namespace) -> int:
    """Print natural frequencies and mode shapes; optionally plot them with the mobility."""
    from rattle_sim.model.linear import mobility, modes
    scenario = _scenario(args)
    result = modes(scenario)
    if args.json:
        data = result.to_dict()
        data.update({'preset': scenario.preset.name, 'condition': scenario.condition,
                     'rpm': scenario.rpm})
        _print_json(data)
    else:
        print(f'{scenario.preset.name}, {scenario.condition} at {scenario.rpm:g} rpm '
              f'({scenario.driveline.coupling_names[0]} stage stiffness '
              f'{units.nm_per_rad_to_kgfm_per_deg(scenario.stiffness[0]):.4g} kgf m/deg)')
        names = result.inertia_names
        print(f"{'mode':>4} {'f [Hz]':>10}  {'dominant coupling':<18} " +
              ' '.join(f'{n[:13]:>13}' for n in names))
        for i, f in enumerate(result.frequencies_hz):
            shape = ' '.join(f'{v:13.4f}' for v in result.shapes[:, i])
            print(f'{i + 1:4d} {f:10.2f}  {result.dominant_coupling(i):<18} {shape}')
    if args.plot:
        from rattle_sim.tools.plots import plot_modes
        freqs = np.logspace(0, 4, 800)
        path = plot_modes(result, freqs, mobility(scenario, freqs), args.plot,
                          title=f'{scenario.preset.name} {scenario.condition} '
                                f'{scenario.rpm:g} rpm')
        _stderr(f'wrote {path}')
    return EXIT_OK


def _progress(quiet: bool):
    if quiet:
        return None

    def report(fraction: float, message: str) -> None:
        _stderr(f'[{100.0 * min(fraction, 1.0):5.1f} %] {message}')
    return report


def _steady(args: argparse.Namespace):
    from rattle_sim.solve.simulate import SteadyState
    return SteadyState(cycles=args.cycles, tolerance=args.tolerance,
                       max_duration_s=args.max_duration)


def _check_run(args: argparse.Namespace, scenario) -> None:
    """Refuse a band above the Nyquist frequency, or a window of too many samples.

    :raises ParameterError: naming the option, if ``--band-hz`` is not below half the
        sample rate or a window holds more than
        :data:`~rattle_sim.model.schema.WINDOW_SAMPLES_MAX` samples
    """
    if args.band_hz is not None and not args.band_hz < 0.5 * args.sample_rate:
        raise ParameterError('--band-hz', args.band_hz, 'must lie below the Nyquist frequency '
                             f'{0.5 * args.sample_rate:g} Hz of --sample-rate')
    window_s = min(args.cycles / scenario.firing_hz,
                   args.duration if args.duration is not None else args.max_duration)
    samples = window_s * args.sample_rate
    if samples > schema.WINDOW_SAMPLES_MAX:
        raise ParameterError('--cycles', args.cycles, f'a window of {window_s:.4g} s at '
                             f'--sample-rate {args.sample_rate:g} Hz holds {samples:.3g} '
                             f'samples, more than {schema.WINDOW_SAMPLES_MAX:g}; lower '
                             '--cycles or --sample-rate')


def _engine_options(args: argparse.Namespace):
    from rattle_sim.solve.engines import EngineOptions
    return EngineOptions(sample_rate_hz=args.sample_rate, rtol=args.rtol)


def cmd_run(args: argparse.Namespace) -> int:
    """Find one scenario's steady state (shooting or simulation), or simulate it, and report."""
    from rattle_sim.orbits.steady import steady_state
    from rattle_sim.solve.warming import warm_up
    scenario = _scenario(args)
    _check_run(args, scenario)
    if not args.quiet:
        _stderr(_damping_line(scenario))
    jit_s = warm_up(args.engine, log=None if args.quiet else _stderr)
    if not args.quiet:
        _stderr(f'JIT ready in {jit_s:.2f} s')
    result = steady_state(scenario, method=args.method, engine=args.engine,
                          duration_s=args.duration, steady=_steady(args),
                          options=_engine_options(args), coarse=args.coarse,
                          band_hz=args.band_hz, progress=_progress(args.quiet))
    data = result.to_dict()
    data['jit_ready_s'] = jit_s
    if args.json:
        _print_json(data)
    else:
        print(_run_summary(result))
    if args.plot:
        from rattle_sim.tools.plots import plot_rattle
        path = plot_rattle(result.samples, result.layout,
                           (scenario.half_backlash('engaged_mesh'),
                            scenario.half_backlash('unloaded_mesh')), args.plot,
                           title=f'{scenario.preset.name} {scenario.condition} '
                                 f'{scenario.rpm:g} rpm (last {result.window_s:.3f} s)')
        _stderr(f'wrote {path}')
    return EXIT_OK


def _run_summary(result) -> str:
    """Return the text report of ``rattle-sim run``."""
    scenario, m = result.scenario, result.metrics
    kinds = {'quiet': 'steady (quiet)', 'statistical': 'steady (rattling: statistics)',
             'fixed-duration': 'fixed duration',
             'periodic': 'steady (periodic orbit, by shooting)'}
    kind = kinds.get(result.steady_kind, 'NOT converged')
    lines = [f'{scenario.preset.name}, {scenario.condition} at {scenario.rpm:g} rpm: {kind} '
             f'after {result.simulated_s:.3f} s simulated in {result.wall_s:.3g} s '
             f'(real-time factor {result.real_time_factor:.1f})']
    orbit = result.orbit
    if orbit and orbit.get('newton_iterations') is not None:
        verdict = 'accepted' if orbit['accepted'] else f"not accepted: {orbit['reason']}"
        lines.append(f"  orbit: {orbit['newton_iterations']} Newton iterations, scaled "
                     f"residual {orbit['residual']:.2g}, largest |mu| "
                     f"{orbit['max_multiplier']:.5f} (slowest decay {orbit['decay_s']:.3g} s), "
                     f"contact margin {orbit['contact_margin']:.3g}; {verdict}")
    elif orbit:
        lines.append(f"  orbit: not accepted: {orbit['reason']}")
    stats = result.statistics
    for name, g in (('engaged', m.engaged), ('unloaded', m.unloaded)):
        pp = f'P-P {g.pp_acceleration_m_s2:10.4g} m/s^2'
        if stats:
            pp += f' (mean of {stats["windows"]} windows, sd ' \
                  f'{stats[f"{name}_pp_m_s2"]["std"]:.3g})'
        if g.pp_band_limited_m_s2 is not None:
            pp += f' ({g.pp_band_limited_m_s2:.4g} below {m.band_hz:g} Hz)'
        lines.append(f'  {name:9s} {pp}  {g.impact.value:13s} out of contact '
                     f'{100 * g.out_of_contact_fraction:5.1f} %  impacts/cycle '
                     f'{g.impacts_per_cycle:.2f}')
    lo, hi = m.clutch_deflection_range_rad
    lines.append(f'  clutch twist {np.degrees(lo):.3f} .. {np.degrees(hi):.3f} deg, torque '
                 f'{m.clutch_torque_range_nm[0]:.1f} .. {m.clutch_torque_range_nm[1]:.1f} N m'
                 + (f', on the stopper {100 * m.stopper_contact_fraction:.1f} %'
                    if m.stopper_contact_fraction else ''))
    lines.append('  solver: ' + _solver_summary(result.solver, result.simulated_s))
    return '\n'.join(lines)


def _solver_summary(solver: dict, simulated_s: float) -> str:
    """Return the engine's settings and work on one line (events per simulated second)."""
    parts = []
    for key, value in solver.items():
        if key in ('events', 'modes'):
            continue
        if key == 'events_per_s':
            rates = ', '.join(f'{kind} {rate:.0f}' for kind, rate in value.items() if rate)
            parts.append(f'events/s: {rates or "none"}')
        elif isinstance(value, float):
            parts.append(f'{key} {value:g}')
        else:
            parts.append(f'{key} {value}')
    return ', '.join(parts)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run every cell of the paper's Tables 4, 6 and 8 and compare."""
    from rattle_sim.solve.warming import warm_up
    from rattle_sim.tools.reproduce import markdown_table, reproduce
    warm_up(args.engine, log=_stderr)

    def progress(i, total, cell):
        if not args.quiet:
            _stderr(f'[{i + 1}/{total}] {cell.preset} {cell.condition} {cell.rpm:g} rpm')
    records = reproduce(progress=progress, steady=_steady(args), engine=args.engine,
                        coarse=args.coarse, method=args.method)
    if args.json:
        _print_json(records)
    if args.markdown or not args.json:
        print(markdown_table(records))
    return EXIT_OK


def _node_bench(args: argparse.Namespace) -> int:
    from rattle_sim.tools.bench_page import write_page
    from rattle_sim.tools.node_bench import CASES, page_lines, run_node_bench
    cases = [c.strip() for c in args.cases.split(',')] if args.cases else list(CASES)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        raise ParameterError('cases', args.cases, f'unknown case {unknown[0]!r}; choose from '
                             f'{", ".join(CASES)}')
    say = (lambda m: None) if args.json else print
    baseline = None
    if args.baseline:
        say(f'baseline: {args.baseline}')
        baseline = run_node_bench(cases=cases, executable=args.baseline, progress=say)
        say('this install:')
    report = run_node_bench(cases=cases, progress=say)
    if args.markdown:
        path = write_page(Path(args.markdown), 'node', 'Node bench: sim_node as users run it',
                          page_lines(report, baseline),
                          load_start=(baseline or report)['load_average_start'],
                          load_end=report['load_average_end'])
        say(f'page: {path}')
    if args.json:
        _print_json({'report': report, 'baseline': baseline} if baseline else report)
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    """Benchmark both engines on every paper cell (or the node, recording or studies)."""
    if args.record:
        from rattle_sim.tools.record_bench import run_record_bench
        report = run_record_bench(progress=(lambda m: None) if args.json else print)
        if args.json:
            _print_json(report)
        return EXIT_OK
    from rattle_sim.tools.bench import events_line, run_bench, sample_rate_study
    if args.study:
        from rattle_sim.studies.bench import format_map_bench, format_study_bench
        from rattle_sim.studies.bench import quiet_cells_bench, run_map_bench, run_study_bench
        say = None if args.json else print
        report = run_study_bench(progress=say)
        if not args.json:
            print(format_study_bench(report))
        report['quiet_cells'] = quiet_cells_bench()
        report['map'] = run_map_bench(progress=say)
        if args.json:
            _print_json(report)
        else:
            print(format_map_bench(report['map'], report['quiet_cells']))
        return EXIT_OK
    if args.node:
        return _node_bench(args)
    if args.repeat < 1:
        raise ParameterError('repeat', args.repeat, 'must be at least 1')
    cells = [c.strip() for c in args.cells.split(',')] if args.cells else None
    try:
        report = run_bench(duration_s=args.duration, repeat=args.repeat,
                           reference=not args.no_reference, cells=cells,
                           progress=None if args.json else print)
    except ParameterError:
        raise
    except ValueError as exc:
        raise ParameterError('cells', args.cells, str(exc)) from None
    if args.sample_rates:
        report['sample_rate_study'] = sample_rate_study(engine=args.engine)
    if args.json:
        _print_json(report)
        return EXIT_OK
    print(f"worst real-time factor of the exact engine at {report['sample_rate_hz']:g} Hz "
          f"output over the whole run: {report['worst_real_time_factor']:.1f} "
          f"({report['worst_cell']}; CPU time {report['worst_cpu_real_time_factor']:.1f}); "
          f"goal >= {report['rtf_goal']:g}: {'met' if report['rtf_goal_met'] else 'NOT met'}")
    print(f"worst speedup over dopri5 in the same run {report['worst_speedup']:.1f} "
          f"({report['worst_speedup_cell']}); goal >= {report['speedup_goal']:g}: "
          f"{'met' if report['speedup_goal_met'] else 'NOT met'}")
    print('coarse outside the analysed windows: worst real-time factor '
          f"{report['worst_coarse_real_time_factor']:.1f}")
    if 'worst_accuracy_error' in report:
        worst = report['worst_accuracy_error']
        print(f'accuracy vs dopri5 rtol 1e-9: worst P-P error on no-impact cells '
              f"{'-' if worst is None else f'{100 * worst:.3f} %'} (goal <= "
              f"{100 * report['accuracy_goal']:g} %: "
              f"{'met' if report['accuracy_goal_met'] else 'NOT met'}); impact types "
              f"{'identical' if report['impact_types_agree'] else 'DIFFER'}; rattling means "
              f"{'within' if report['rattling_means_within_spread'] else 'NOT within'} "
              "dopri5's spread over rtol 1e-6..1e-9")
    check = report.get('smoothing_check')
    if check:
        print(f"smoothing check on rattling cells: dopri5 with sigma_c x {check['factor']:g} "
              f"(rtol {check['rtol']:g}) lies within {100 * check['worst_gap']:.3f} % of the "
              f"exact means ({100 * check['worst_gap_at_preset_smoothing']:.3f} % at the "
              "preset's sigma_c), "
              + ('all within 2 standard errors: the gap is the smoothing'
                 if check['within_two_standard_errors'] else 'NOT all within 2 standard errors'))
    for cell in report['cells']:
        print(events_line(cell))
    for row in report.get('sample_rate_study', []):
        print(f"  sample rate {row['sample_rate_hz']:8.0f} Hz: P-P engaged "
              f"{row['engaged_pp_m_s2']:.5g}, unloaded {row['unloaded_pp_m_s2']:.5g} m/s^2")
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    """Live demo: WOT, tip-out, coast for each clutch; record, analyse, compare."""
    from rattle_sim.tools.demo import run_demo
    presets = tuple(p.strip() for p in args.presets.split(',') if p.strip())
    return run_demo(presets=presets, rpm=args.rpm, runs_dir=Path(args.runs_dir))


def cmd_overview(args: argparse.Namespace) -> int:
    """Offline overview: the clutch_a modes and a summary of every preset."""
    from rattle_sim.model.linear import modes
    from rattle_sim.model.scenario import build_scenario
    for condition, rpm in (('wot', 1800.0), ('coast', 3000.0)):
        result = modes(build_scenario('clutch_a', condition, rpm))
        i = result.mode_of('clutch_damper')
        print(f'clutch_a {condition:5s} {rpm:g} rpm: clutch mode '
              f'{result.frequencies_hz[i]:.1f} Hz; all modes ' +
              ', '.join(f'{f:.1f}' for f in result.frequencies_hz) + ' Hz')
    print()
    print(f"{'preset':16s} {'condition':9s} {'rpm':>5s} {'T_C static':>12s} "
          f"{'twist':>9s} {'stage k':>14s} {'clutch mode':>12s}")
    for name in PRESET_NAMES:
        for condition, rpm in (('wot', 1800.0), ('wot', 3000.0), ('coast', 3000.0)):
            s = build_scenario(name, condition, rpm)
            m = modes(s)
            j = 1 if s.driveline.name == 'dmf' else 0
            print(f'{name:16s} {condition:9s} {rpm:5.0f} '
                  f'{units.nm_to_kgfm(s.static_forces[j]):8.2f} kgfm '
                  f'{np.degrees(s.static_deflections[0]):7.2f}° '
                  f'{units.nm_per_rad_to_kgfm_per_deg(s.stiffness[0]):7.3f} kgfm/° '
                  f'{m.frequencies_hz[m.mode_of(s.driveline.coupling_names[0])]:9.1f} Hz')
    return EXIT_OK


def cmd_continue(args: argparse.Namespace) -> int:
    """Follow a preset's periodic orbit over a parameter: table, diagram, events."""
    from rattle_sim.orbits.continuation import ContinuationOptions, continue_orbit
    from rattle_sim.solve.warming import warm_up
    from rattle_sim.tools import bifurcation
    family = bifurcation.family(args.preset, args.condition, args.param, start=args.start,
                                stop=args.stop, rpm=args.rpm, damping_ratio=args.damping_ratio,
                                inertia_reading=args.inertia_reading)
    for note in family(args.start).notes:
        _stderr(f'warning: {note}')
    warm_up('exact', log=_stderr)
    settings = ContinuationOptions(step=args.step, max_points=args.max_points)
    branch = continue_orbit(family, args.start, args.stop, parameter=args.param,
                            options=_engine_options(args), settings=settings,
                            progress=None if args.quiet else _stderr)
    title = (f'{args.preset}, {args.condition}' +
             (f' at {args.rpm:g} rpm' if args.rpm is not None else '') +
             f': periodic orbit over {args.param} from {args.start:g} to {args.stop:g}')
    path = failure = None
    if not args.no_plot:
        target = args.plot or bifurcation.default_plot_path(args.preset, args.condition,
                                                            args.param)
        try:
            path = bifurcation.plot_branch(branch, target, title=title)
        except OutputError as exc:  # the branch is printed all the same, then the error
            failure = exc
    if args.json:
        data = branch.to_dict()
        data.update({'preset': args.preset, 'condition': args.condition, 'rpm': args.rpm,
                     'figure': str(path) if path else None})
        _print_json(data)
    else:
        print(bifurcation.format_branch(branch, title=title))
        if path:
            print(f'figure: {path}')
    if failure is not None:
        raise failure
    return EXIT_OK


def _study_options(args: argparse.Namespace) -> dict:
    return {'out': args.out, 'workers': args.workers, 'scheduler': args.scheduler,
            'engine': args.engine, 'duration_s': args.duration, 'band_hz': args.band_hz,
            'method': args.method,
            'stream': None if args.quiet else sys.stderr, 'plots': not args.no_plots}


def cmd_study(args: argparse.Namespace) -> int:
    """Run a design study on Dask; list the built-in studies; or report the guidelines."""
    from rattle_sim.errors import EXIT_FAILURE, InputError
    from rattle_sim.studies import api
    from rattle_sim.studies.runner import StudyInterrupted
    if args.list:
        print(api.list_text())
        return EXIT_OK
    try:
        if args.guidelines:
            from rattle_sim.studies.guidelines import format_report
            options = _study_options(args)
            findings, runs = api.run_guidelines(args.study, **options)
            if args.json:
                _print_json({'guidelines': [f.to_dict() for f in findings],
                             'studies': {r.spec.name: str(r.outcome.out) for r in runs}})
            else:
                engines = sorted({c.settings.engine for r in runs for c in r.cells})
                print(format_report(findings, engine=', '.join(engines)))
            return EXIT_OK
        if not args.study:
            raise InputError('study: give a STUDY (a study file or a built-in name), '
                             '--list or --guidelines')
        study = api.run(args.study, resume=args.resume, **_study_options(args))
    except StudyInterrupted as exc:
        o = exc.outcome
        _stderr(f'rattle-sim: interrupted: {len(o.records)} of {o.total} cells done, kept in '
                f'{o.out}; rerun with --resume to finish')
        return EXIT_INTERRUPTED
    if args.json:
        _print_json(study.outcome.to_dict())
    else:
        print(api.summary(study))
    return EXIT_FAILURE if study.outcome.failed else EXIT_OK


def cmd_design_check(args: argparse.Namespace) -> int:
    """Check a clutch: rattle-free (exit 0) or rattling (exit 3), and guideline violations."""
    from rattle_sim.errors import EXIT_FAILURE, EXIT_RATTLE
    from rattle_sim.studies import api
    from rattle_sim.studies.design_check import format_check
    from rattle_sim.studies.runner import StudyInterrupted
    try:
        check, study = api.run_design_check(args.preset, resume=args.resume,
                                            **_study_options(args))
    except StudyInterrupted as exc:
        _stderr(f'rattle-sim: interrupted; finished cells kept in {exc.outcome.out}')
        return EXIT_INTERRUPTED
    if args.json:
        data = check.to_dict()
        data['out'] = str(study.outcome.out)
        _print_json(data)
    else:
        print(format_check(check))
        for path in study.figures:
            print(f'figure: {path}')
    if check.failed:
        return EXIT_FAILURE
    return EXIT_OK if check.rattle_free else EXIT_RATTLE


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit parameters to measured P-P and impact types; write calibrated presets."""
    from rattle_sim.calibration import api
    from rattle_sim.calibration.report import format_text, to_dict
    from rattle_sim.errors import EXIT_FAILURE, InputError
    from rattle_sim.studies.runner import StudyInterrupted
    if args.list:
        from rattle_sim.calibration.targets import builtin_targets
        shipped = builtin_targets()
        width = max(len(name) for name in shipped)
        print('\n'.join(f'{name:{width}s}  {text}' for name, text in shipped.items()))
        return EXIT_OK
    if not args.targets:
        raise InputError('calibrate: give TARGETS (a targets file or a shipped name) or --list')
    try:
        calibration = api.calibrate(args.targets, out=args.out, workers=args.workers,
                                    scheduler=args.scheduler, resume=args.resume,
                                    engine=args.engine, duration_s=args.duration,
                                    stream=None if args.quiet else sys.stderr)
    except StudyInterrupted as exc:
        _stderr(f'rattle-sim: interrupted: the cells computed so far are kept under '
                f'{Path(exc.outcome.out).parent}; rerun with --resume to reuse them')
        return EXIT_INTERRUPTED
    if args.json:
        _print_json(to_dict(calibration))
    else:
        print(format_text(calibration))
    return EXIT_OK if calibration.ok else EXIT_FAILURE


def _add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    from rattle_sim.tools.args import bounded_int, cpu_cores
    most = WORKERS_PER_CORE * cpu_cores()
    p.add_argument('--workers', type=bounded_int(1, most), default=None, metavar='N',
                   help=f'worker processes of the local Dask cluster, 1..{most} '
                        f'({WORKERS_PER_CORE} per core here; default: one per core; never '
                        'more than the cells to compute)')
    p.add_argument('--scheduler', metavar='ADDRESS', default=None,
                   help='use an existing Dask cluster, e.g. tcp://host:8786 (see the README)')


def _add_study_arguments(p: argparse.ArgumentParser) -> None:
    from rattle_sim.solve.engines import ENGINE_NAMES
    from rattle_sim.tools.args import output_folder
    p.add_argument('--out', metavar='DIR', default=None, type=output_folder,
                   help='output folder (default: studies/<name>/)')
    _add_cluster_arguments(p)
    p.add_argument('--engine', choices=ENGINE_NAMES, default=None,
                   help="integration engine (default: the study's, else the default engine)")
    from rattle_sim.orbits.steady import METHODS
    p.add_argument('--method', choices=METHODS, default=None,
                   help="how each cell's steady state is found (default: the study's "
                        'options.method, else auto: shooting where the orbit is stable and '
                        'free of impacts, else simulation)')
    p.add_argument('--duration', type=_value(schema.SimulatedDuration), default=None,
                   metavar='S',
                   help="fixed simulated seconds per cell (default: the study's, else run "
                        'each cell to steady state)')
    p.add_argument('--band-hz', type=_value(schema.BandHz), default=None, metavar='HZ',
                   help="also report each pair's P-P after a zero-phase low-pass at HZ "
                        "(default: the study's options.band_hz, else none)")
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--no-plots', action='store_true', help='draw no figures')
    p.add_argument('--quiet', action='store_true', help='no progress line on stderr')


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``rattle-sim``."""
    parser = _Parser(
        prog='rattle-sim',
        description='Driveline gear-rattle simulator after Yoon & Kim (2015): a 6-DOF '
                    '(7-DOF with a dual-mass flywheel) torsional model with a multi-staged '
                    'clutch damper, gear backlash and drag torques, under WOT and coast.',
        epilog="Units are SI inside; presets are in the paper's units (kgf m, deg). "
               'See the README for the model notes.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)

    p = sub.add_parser('params', help='print the fully resolved SI parameter set',
                       description='Print every resolved parameter in SI, with each '
                                   "coupling's damping coefficient and static operating point.")
    _add_scenario_arguments(p)
    p.add_argument('--format', choices=('yaml', 'json'), default='yaml', help='output format')
    p.set_defaults(func=cmd_params)

    p = sub.add_parser('modes', help='natural frequencies, mode shapes and mobility',
                       description='Linearise at the static operating point (the clutch in '
                                   'the stage it sits in) and solve K v = w^2 M v.')
    _add_scenario_arguments(p)
    p.add_argument('--json', action='store_true',
                   help='print JSON (key natural_frequencies_hz, sorted, in Hz)')
    p.add_argument('--plot', type=_plot_file, metavar='FILE.png',
                   help='draw mode shapes and mobility (Fig. 5)')
    p.set_defaults(func=cmd_modes)

    from rattle_sim.solve.trace import SteadyState

    def add_steady(p):
        p.add_argument('--cycles', type=_value(schema.WindowCycles), default=20, metavar='N',
                       help='firing cycles per steady-state window (default: 20)')
        p.add_argument('--tolerance', type=_value(schema.Tolerance), default=SteadyState.tolerance,
                       help='largest drift of a quiet trace still to come, relative '
                            f'(default: {SteadyState.tolerance:g}); see the README')
        p.add_argument('--max-duration', type=_value(schema.SimulatedDuration),
                       default=SteadyState.max_duration_s, metavar='S',
                       help='stop unconverged after S simulated seconds '
                            f'(default: {SteadyState.max_duration_s:g})')
        p.add_argument('--quiet', action='store_true', help='no progress on stderr')

    def add_engine(p, *, coarse: bool = True):
        from rattle_sim.solve.engines import DEFAULT_ENGINE, ENGINE_NAMES
        p.add_argument('--engine', choices=ENGINE_NAMES, default=DEFAULT_ENGINE,
                       help=f'integration engine (default: {DEFAULT_ENGINE}, the exact '
                            'event-driven sigma -> infinity limit); dopri5 integrates the '
                            "paper's smoothed laws (the reference)")
        if coarse:
            p.add_argument('--coarse', action='store_true',
                           help='record and analyse only the windows the steady-state '
                                'detector needs (faster; same steady state)')

    def add_method(p):
        from rattle_sim.orbits.steady import DEFAULT_METHOD, METHODS
        p.add_argument('--method', choices=METHODS, default=DEFAULT_METHOD,
                       help='how the steady state is found: shooting (the periodic orbit by '
                            'Newton on the exact period map), simulate (from the static '
                            "point to the detector's steady state) or auto (shooting, "
                            'accepted if converged, stable and free of impacts, else '
                            f'simulate; default: {DEFAULT_METHOD})')

    p = sub.add_parser('run', help='simulate one scenario and report rattle metrics',
                       description='Integrate from the static operating point (exact '
                                   'event-driven engine, or DOPRI5) to the steady state, or '
                                   'for --duration seconds; report P-P and impact types.')
    _add_scenario_arguments(p)
    p.add_argument('--duration', type=_value(schema.SimulatedDuration), default=None,
                   metavar='S',
                   help='fixed simulated duration [s] instead of steady-state detection')
    p.add_argument('--rtol', type=_value(schema.RelativeTolerance), default=1e-6,
                   help='relative tolerance of the dopri5 engine (default: 1e-6)')
    p.add_argument('--sample-rate', type=_value(schema.SampleRateHz), default=1e5, metavar='HZ',
                   help='output sample rate [Hz] (default: 100000)')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--plot', type=_plot_file, metavar='FILE.png',
                   help='draw clutch torque and gear relative motions (Fig. 7)')
    p.add_argument('--band-hz', type=_value(schema.BandHz), default=None, metavar='HZ',
                   help='also report P-P after a zero-phase low-pass at HZ (a measurement '
                        "band, e.g. 1000: the paper's quiet-cell P-P hold no mesh ringing)")
    add_steady(p)
    add_engine(p)
    add_method(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser('reproduce', help="the paper's Tables 4, 6 and 8 beside the model",
                       description='Simulate every cell of Tables 4, 6 and 8 to steady state '
                                   "and print the paper's and the simulated values.")
    p.add_argument('--json', action='store_true', help='print the cells as JSON')
    p.add_argument('--markdown', action='store_true', help='print a markdown table')
    add_steady(p)
    add_engine(p)
    add_method(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser('bench', help='both engines side by side: real-time factor, work, '
                                     'accuracy',
                       description='Benchmark the exact and the dopri5 engine alternately, '
                                   'cell by cell, on one core with a warm JIT: real-time '
                                   'factor at the uniform output rate, the speedup, the '
                                   'coarse figure, events and modes, and the accuracy '
                                   'against dopri5 at rtol 1e-9.')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--duration', type=_value(schema.SimulatedDuration), default=10.0,
                   metavar='S', help='simulated seconds per run (default: 10)')
    p.add_argument('--repeat', type=_value(schema.Repeat), default=1, metavar='N',
                   help='rounds of runs per cell (each engine alternately, then the coarse run); '
                        'the fastest run of each counts (default: 1)')
    p.add_argument('--cells', metavar='LIST',
                   help='comma-separated preset:condition:rpm, e.g. clutch_a:wot:1800 '
                        '(default: every paper cell)')
    p.add_argument('--no-reference', action='store_true',
                   help='skip the dopri5 accuracy references (rtol 1e-9; rtol 1e-7 and 1e-8 '
                        'too on rattling cells, and the smoothing check there: sigma_c x 10 '
                        'at rtol 1e-8)')
    p.add_argument('--sample-rates', action='store_true',
                   help='also show P-P convergence with rising sample rate')
    p.add_argument('--node', action='store_true',
                   help='benchmark the ROS node instead, case by case against its targets: '
                        'CPU per thread at real time (recording off and on), free-running '
                        'speed, a /throttle stream at 1 and 10 kHz, a 1000-harmonic profile, '
                        'start-up, both engines (about 6 minutes; --cases picks some)')
    p.add_argument('--cases', metavar='LIST',
                   help='with --node: comma-separated cases (start_up, real_time, '
                        'real_time_recording, free_running, free_running_recording, '
                        'throttle_1khz, throttle_10khz, profile_1000, engines)')
    p.add_argument('--baseline', metavar='SIM_NODE',
                   help='with --node: also run every case with this sim_node executable '
                        '(another install) first, and show both')
    p.add_argument('--markdown', metavar='DIR',
                   help='with --node: write the dated benchmark page DIR/node-<date>.md '
                        '(docs/benchmarks)')
    p.add_argument('--study', action='store_true',
                   help='benchmark studies instead: cells per minute of the fixed 24-cell '
                        'study with 1 and 2 Dask workers, and the scaling; no-impact cells '
                        'by shooting against 10-s runs; the mostly quiet map bench_map '
                        'with and without shooting')
    p.add_argument('--record', action='store_true',
                   help='benchmark recording instead: MB and CPU s per simulated s of the node '
                        'and its bag writer, the real-time factor the writer sustains, and '
                        "rattle-analyze's peak memory on a 120-s recording")
    add_engine(p, coarse=False)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser('continue', help='follow the periodic orbit over a parameter: grazing '
                                        'and stability loss',
                       description='Continue the periodic orbit of a preset (pseudo-arclength, '
                                   'secant predictor, exact monodromy) over the engine speed '
                                   'or any number of the preset, detect and locate grazing of '
                                   'the gear meshes (the onset of rattle) and multipliers '
                                   'crossing the unit circle (fold, period doubling, '
                                   'Neimark-Sacker); print the table and draw the diagram.')
    _add_scenario_arguments(p)
    p.add_argument('--param', required=True, metavar='PATH',
                   help='rpm, or a preset path in the study-file syntax, e.g. '
                        "clutch.hysteresis_kgfm[3] (in the preset's units)")
    p.add_argument('--from', dest='start', type=_finite_number, required=True, metavar='A',
                   help='first value (its orbit by shooting from the static point)')
    p.add_argument('--to', dest='stop', type=_finite_number, required=True, metavar='B',
                   help='last value')
    p.add_argument('--step', type=_fraction, default=0.05, metavar='F',
                   help='first step as a fraction of the range (default: 0.05)')
    p.add_argument('--max-points', type=_point_count, default=200, metavar='N',
                   help='most orbits on the branch (default: 200)')
    p.add_argument('--sample-rate', type=_value(schema.SampleRateHz), default=1e5, metavar='HZ',
                   help="output sample rate of each orbit's window [Hz] (default: 100000)")
    p.add_argument('--plot', type=_plot_file, metavar='FILE.png',
                   help='bifurcation diagram (default: continuation/<preset>_<condition>_'
                        '<param>.png)')
    p.add_argument('--no-plot', action='store_true', help='draw no diagram')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.set_defaults(func=cmd_continue, rtol=1e-6)

    p = sub.add_parser('demo', help="the main job: the paper's tip-out (Fig. 13) live on the "
                                    'node, clutch A against clutch C, recorded and analysed',
                       description='For each clutch: start sim_node in real time at WOT, tip '
                                   'out to coast on /throttle after 2 s, stop after 3 s of '
                                   'coast, record a bag under runs/ and analyse it; then '
                                   "print the clutches' segments side by side with the "
                                   "paper's impact types and draw the unloaded pair around "
                                   'the tip-out.')
    p.add_argument('--presets', default='clutch_a,clutch_c', metavar='LIST',
                   help='comma-separated presets (default: clutch_a,clutch_c)')
    p.add_argument('--rpm', type=_value(schema.EngineSpeedRpm), default=3000.0,
                   help='engine speed [rev/min] (default: 3000, as Fig. 13)')
    p.add_argument('--runs-dir', default='runs', help='where bags and plots go (default: runs)')
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser('overview', help='offline overview: modes and a summary of every preset',
                       description='Clutch modes in WOT and coast and the static operating '
                                   'point of every preset.')
    p.set_defaults(func=cmd_overview)

    p = sub.add_parser('study', help='a design study on Dask: a factorial over preset paths, '
                                     'speeds and conditions',
                       description='Run every cell of a study file (or a built-in study) on '
                                   'Dask distributed, store one row per cell in '
                                   'results.parquet / results.csv under --out, and draw the '
                                   'rattle map and one-factor curves. Exit 1 if a cell failed.')
    p.add_argument('study', nargs='?', metavar='STUDY',
                   help='a study YAML file or a built-in study name (see --list)')
    p.add_argument('--list', action='store_true', help='list the built-in studies')
    p.add_argument('--guidelines', action='store_true',
                   help="judge the paper's five design guidelines on the built-in studies "
                        '(or only on STUDY), reusing stored results')
    p.add_argument('--resume', action='store_true',
                   help='reuse the finished cells in --out; compute only the missing ones')
    _add_study_arguments(p)
    p.set_defaults(func=cmd_study)

    p = sub.add_parser('design-check', help='is a clutch rattle-free? which guidelines does '
                                            'it violate?',
                       description='Run a clutch at WOT and coast over 1800-3000 rpm (a study '
                                   'on Dask), say where it rattles and which design '
                                   'guidelines it violates. Exit 0: rattle-free; 3: it '
                                   'rattles; 1: a cell failed.')
    p.add_argument('preset', metavar='PRESET', help='a preset YAML file or a preset name')
    p.add_argument('--resume', action='store_true',
                   help='reuse the finished cells in --out; compute only the missing ones')
    _add_study_arguments(p)
    p.set_defaults(func=cmd_design_check)

    from rattle_sim.solve.engines import ENGINE_NAMES
    p = sub.add_parser('calibrate', help='fit damping (or any preset value) to measured P-P '
                                         'and impact types',
                       description='Fit the parameters of a targets file (preset paths with '
                                   'bounds) to its measured P-P (log ratios) and impact types '
                                   '(penalties) with scipy least_squares, the cells of each '
                                   'point in parallel on Dask; print the fitted values with '
                                   'their standard errors and a per-cell table, and write the '
                                   'calibrated presets under --out. Exit 1 if an impact type '
                                   'does not match (or a cell failed).')
    p.add_argument('targets', nargs='?', metavar='TARGETS',
                   help='a targets YAML file, or a shipped one by name (see --list)')
    p.add_argument('--list', action='store_true', help='list the shipped targets files')
    from rattle_sim.tools.args import output_folder
    p.add_argument('--out', metavar='DIR', default=None, type=output_folder,
                   help='output folder (default: calibrations/<name>/)')
    p.add_argument('--resume', action='store_true',
                   help='reuse the cells computed by an earlier run into --out')
    _add_cluster_arguments(p)
    p.add_argument('--engine', choices=ENGINE_NAMES, default=None,
                   help="integration engine (default: the targets' options.engine, else the "
                        'default engine)')
    p.add_argument('--duration', type=_value(schema.SimulatedDuration), default=None,
                   metavar='S',
                   help="fixed simulated seconds per cell (default: the targets', else run "
                        'each cell to steady state)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.add_argument('--quiet', action='store_true', help='no progress lines on stderr')
    p.set_defaults(func=cmd_calibrate)
    return parser


def main(argv: Union[Sequence[str], None] = None) -> int:
    """Run ``rattle-sim``; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except RattleSimError as exc:
        _stderr(f'rattle-sim: error: {exc}')
        return exit_code(exc)
    except KeyboardInterrupt:
        _stderr('rattle-sim: interrupted')
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into e.g. head, which has closed
        sys.stderr.close()
        return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
