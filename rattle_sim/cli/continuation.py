"""``rattle-sim continue``: the periodic orbit followed over a parameter, grazing and stability."""

import argparse

from rattle_sim.cli import common
from rattle_sim.cli.args import bounded_float, bounded_int, finite_number, plot_file
from rattle_sim.cli.args import schema_value as value
from rattle_sim.errors import EXIT_OK, OutputError
from rattle_sim.model import schema

NAME = 'continue'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('continue', help='follow the periodic orbit over a parameter: grazing '
                                        'and stability loss',
                       description='Continue the periodic orbit of a preset (pseudo-arclength, '
                                   'secant predictor, exact monodromy) over the engine speed '
                                   'or any number of the preset, detect and locate grazing of '
                                   'the gear meshes (the onset of rattle) and multipliers '
                                   'crossing the unit circle (fold, period doubling, '
                                   'Neimark-Sacker); print the table and draw the diagram.')
    common.add_scenario_arguments(p)
    p.add_argument('--param', required=True, metavar='PATH',
                   help='rpm, or a preset path in the study-file syntax, e.g. '
                        "clutch.hysteresis_kgfm[3] (in the preset's units)")
    p.add_argument('--from', dest='start', type=finite_number, required=True, metavar='A',
                   help='first value (its orbit by shooting from the static point)')
    p.add_argument('--to', dest='stop', type=finite_number, required=True, metavar='B',
                   help='last value')
    p.add_argument('--step', type=bounded_float(1e-4, 1.0), default=0.05, metavar='F',
                   help='first step as a fraction of the range (default: 0.05)')
    p.add_argument('--max-points', type=bounded_int(2, 10000), default=200, metavar='N',
                   help='most orbits on the branch (default: 200)')
    p.add_argument('--sample-rate', type=value(schema.SampleRateHz), default=1e5, metavar='HZ',
                   help="output sample rate of each orbit's window [Hz] (default: 100000)")
    p.add_argument('--plot', type=plot_file, metavar='FILE.png',
                   help='bifurcation diagram (default: continuation/<preset>_<condition>_'
                        '<param>.png)')
    p.add_argument('--no-plot', action='store_true', help='draw no diagram')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')
    p.set_defaults(func=run, rtol=1e-6)


def run(args: argparse.Namespace) -> int:
    """Follow a preset's periodic orbit over a parameter: table, diagram, events."""
    from rattle_sim.orbits.continuation import ContinuationOptions, continue_orbit
    from rattle_sim.solve.warming import warm_up
    from rattle_sim.orbits import bifurcation
    from rattle_sim.plots.branch import plot_branch
    family = bifurcation.family(args.preset, args.condition, args.param, start=args.start,
                                stop=args.stop, rpm=args.rpm, damping_ratio=args.damping_ratio,
                                inertia_reading=args.inertia_reading)
    for note in family(args.start).notes:
        common.stderr(f'warning: {note}')
    warm_up('exact', log=common.stderr)
    settings = ContinuationOptions(step=args.step, max_points=args.max_points)
    branch = continue_orbit(family, args.start, args.stop, parameter=args.param,
                            options=common.engine_options(args), settings=settings,
                            progress=None if args.quiet else common.stderr)
    title = (f'{args.preset}, {args.condition}' +
             (f' at {args.rpm:g} rpm' if args.rpm is not None else '') +
             f': periodic orbit over {args.param} from {args.start:g} to {args.stop:g}')
    path = failure = None
    if not args.no_plot:
        target = args.plot or bifurcation.default_plot_path(args.preset, args.condition,
                                                            args.param)
        try:
            path = plot_branch(branch, target, title=title)
        except OutputError as exc:  # the branch is printed all the same, then the error
            failure = exc
    if args.json:
        data = branch.to_dict()
        data.update({'preset': args.preset, 'condition': args.condition, 'rpm': args.rpm,
                     'figure': str(path) if path else None})
        common.print_json(data)
    else:
        print(bifurcation.format_branch(branch, title=title))
        if path:
            print(f'figure: {path}')
    if failure is not None:
        raise failure
    return EXIT_OK
