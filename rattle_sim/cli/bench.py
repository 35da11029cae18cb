"""``rattle-sim bench``: the engines side by side, or the node, recording or studies."""

import argparse
import os
from pathlib import Path

from rattle_sim.cli import common
from rattle_sim.cli.args import output_folder, schema_value as value
from rattle_sim.errors import EXIT_OK, ParameterError
from rattle_sim.model import schema

NAME = 'bench'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('bench', help='both engines side by side: real-time factor, work, '
                                     'accuracy',
                       description='Benchmark the exact and the dopri5 engine alternately, '
                                   'cell by cell, on one core with a warm JIT: real-time '
                                   'factor at the uniform output rate, the speedup, the '
                                   'coarse figure, events and modes, and the accuracy '
                                   'against dopri5 at rtol 1e-9.')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--duration', type=value(schema.SimulatedDuration), default=10.0,
                   metavar='S', help='simulated seconds per run (default: 10)')
    p.add_argument('--repeat', type=value(schema.Repeat), default=1, metavar='N',
                   help='rounds of runs per cell (each engine alternately, then the coarse run); '
                        'the fastest run of each counts (default: 1)')
    p.add_argument('--cells', metavar='LIST',
                   help='comma-separated preset:condition:rpm, e.g. clutch_a:wot:1800 '
                        '(default: every paper cell); the gearbox cells gearbox_1, gearbox_2 '
                        'and gearbox_4 (five_speed in 3rd with 1, 2 or 4 loose pairs, e.g. '
                        'gearbox_4:wot:1800) run when named')
    p.add_argument('--no-reference', action='store_true',
                   help='skip the dopri5 accuracy references (rtol 1e-9; rtol 1e-7 and 1e-8 '
                        'too on rattling cells, and the smoothing check there: sigma_c x 10 '
                        'at rtol 1e-8)')
    p.add_argument('--sample-rates', action='store_true',
                   help='also show P-P convergence with rising sample rate')
    p.add_argument('--node', action='store_true',
                   help='benchmark the ROS node instead, case by case against its targets: '
                        'CPU per thread at real time (recording off and on, with a '
                        'subscriber, and with a 1 ms loop period), the integration loop '
                        'piece by piece, free-running speed, /throttle streams at 1 and 10 '
                        'kHz, a 1000-harmonic profile, start-up, lock-step stepping, both '
                        'engines (about 8 minutes; --cases picks some)')
    p.add_argument('--cases', metavar='LIST',
                   help='with --node: comma-separated cases (start_up, real_time, '
                        'real_time_subscribed, real_time_1ms_loop, real_time_recording, '
                        'loop_pieces, free_running, free_running_recording, throttle_1khz, '
                        'throttle_1khz_sweep, throttle_10khz, profile_1000, lockstep, '
                        'engines)')
    p.add_argument('--baseline', metavar='SIM_NODE',
                   help='with --node: also run every case with this sim_node executable '
                        '(another install) first, and show both')
    p.add_argument('--markdown', metavar='DIR', type=output_folder,
                   help='also write the dated benchmark page DIR/<bench>-<date>.md (bench: '
                        'engines, node, record or study), with the machine, the command and '
                        'the spread (DIR: docs/benchmarks)')
    p.add_argument('--study', action='store_true',
                   help='benchmark studies instead: cells per minute of the fixed 24-cell '
                        'study with 1 and 2 Dask workers, and the scaling; no-impact cells '
                        'by shooting against 10-s runs; the mostly quiet map bench_map '
                        'with and without shooting')
    p.add_argument('--record', action='store_true',
                   help='benchmark recording instead: MB and CPU s per simulated s of the node '
                        'and its bag writer, the real-time factor the writer sustains, and '
                        'the peak memory of rattle-analyze and rattle-replay on a 10-minute '
                        'recording')
    common.add_engine(p, coarse=False, purpose='with --sample-rates: the engine of the sample-'
                                               'rate study (the bench itself runs both)')
    p.set_defaults(func=run)


def _node(args: argparse.Namespace) -> int:
    from rattle_sim.bench.node import CASES, page_lines, run_node_bench
    cases = [c.strip() for c in args.cases.split(',')] if args.cases else list(CASES)
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        raise ParameterError('cases', args.cases, f'unknown case {unknown[0]!r}; choose from '
                             f'{", ".join(CASES)}')
    say = (lambda m: None) if args.json else print
    started = _started(args)
    baseline = None
    if args.baseline:
        say(f'baseline: {args.baseline}')
        baseline = run_node_bench(cases=cases, executable=args.baseline, progress=say)
        say('this install:')
    report = run_node_bench(cases=cases, progress=say)
    if args.markdown:
        _page(args, 'node', 'Node bench: sim_node as users run it', page_lines(report, baseline),
              started)
    if args.json:
        common.print_json({'report': report, 'baseline': baseline} if baseline else report)
    return EXIT_OK


def _started(args: argparse.Namespace) -> dict:
    """Return the load average and, for a page, the speed probe at a bench's start."""
    from rattle_sim.bench.page import speed_probe_s
    return {'load': os.getloadavg(), 'speed': speed_probe_s() if args.markdown else None}


def _page(args: argparse.Namespace, bench: str, title: str, body: list,
          started: dict) -> None:
    """Write the dated page ``<--markdown>/<bench>-<date>.md`` and say where it is."""
    from rattle_sim.bench.page import speed_probe_s, write_page
    path = write_page(Path(args.markdown), bench, title, body, load_start=started['load'],
                      load_end=os.getloadavg(), argv=getattr(args, 'argv', None),
                      speed_start=started['speed'], speed_end=speed_probe_s())
    if not args.json:
        print(f'page: {path}')


def _record(args: argparse.Namespace) -> int:
    from rattle_sim.bench.record import page_lines, run_record_bench
    started = _started(args)
    report = run_record_bench(progress=(lambda m: None) if args.json else print)
    if args.markdown:
        _page(args, 'record', 'Record bench: what recording costs', page_lines(report),
              started)
    if args.json:
        common.print_json(report)
    return EXIT_OK


def _study(args: argparse.Namespace) -> int:
    from rattle_sim.bench.study import format_map_bench, format_study_bench, page_lines
    from rattle_sim.bench.study import quiet_cells_bench, run_map_bench, run_study_bench
    started = _started(args)
    say = None if args.json else print
    report = run_study_bench(progress=say)
    if not args.json:
        print(format_study_bench(report))
    report['quiet_cells'] = quiet_cells_bench()
    report['map'] = run_map_bench(progress=say)
    if not args.json:
        print(format_map_bench(report['map'], report['quiet_cells']))
    if args.markdown:
        _page(args, 'study', 'Study bench: cells per minute, shooting and the map',
              page_lines(report), started)
    if args.json:
        common.print_json(report)
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    """Benchmark both engines on every paper cell (or the node, recording or studies)."""
    if args.record:
        return _record(args)
    if args.study:
        return _study(args)
    if args.node:
        return _node(args)
    from rattle_sim.bench.engines import page_lines, run_bench, sample_rate_study
    from rattle_sim.bench.engines import summary_lines
    if args.repeat < 1:
        raise ParameterError('repeat', args.repeat, 'must be at least 1')
    cells = [c.strip() for c in args.cells.split(',')] if args.cells else None
    started = _started(args)
    report = run_bench(duration_s=args.duration, repeat=args.repeat,
                       reference=not args.no_reference, cells=cells,
                       progress=None if args.json else print)
    if args.sample_rates:
        report['sample_rate_study'] = sample_rate_study(engine=args.engine)
    if not args.json:
        for line in summary_lines(report):
            print(line)
    if args.markdown:
        _page(args, 'engines', "Engine bench: the exact engine and dopri5 on the paper's cells",
              page_lines(report), started)
    if args.json:
        common.print_json(report)
    return EXIT_OK
