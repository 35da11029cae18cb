"""``rattle-sim calibrate``: unknown parameters fitted to measured P-P and impact types."""

import argparse
from pathlib import Path
import sys

from rattle_sim.cli import common
from rattle_sim.cli.args import output_folder
from rattle_sim.cli.args import schema_value as value
from rattle_sim.errors import EXIT_INTERRUPTED, EXIT_OK
from rattle_sim.model import schema

NAME = 'calibrate'


def add_parser(sub) -> None:
    """Register the verb and its options."""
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
    p.add_argument('--out', metavar='DIR', default=None, type=output_folder,
                   help='output folder (default: calibrations/<name>/)')
    p.add_argument('--resume', action='store_true',
                   help='reuse the cells computed by an earlier run into --out')
    common.add_cluster_arguments(p)
    p.add_argument('--engine', choices=ENGINE_NAMES, default=None,
                   help="integration engine (default: the targets' options.engine, else the "
                        'default engine)')
    p.add_argument('--duration', type=value(schema.SimulatedDuration), default=None,
                   metavar='S',
                   help="fixed simulated seconds per cell (default: the targets', else run "
                        'each cell to steady state)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.add_argument('--quiet', action='store_true', help='no progress lines on stderr')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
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
        common.stderr(f'rattle-sim: interrupted: the cells computed so far are kept under '
                      f'{Path(exc.outcome.out).parent}; rerun with --resume to reuse them')
        return EXIT_INTERRUPTED
    if args.json:
        common.print_json(to_dict(calibration))
    else:
        print(format_text(calibration))
    return EXIT_OK if calibration.ok else EXIT_FAILURE
