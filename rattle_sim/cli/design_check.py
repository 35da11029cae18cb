"""``rattle-sim design-check``: whether a clutch is rattle-free, and the guidelines it violates."""

import argparse

from rattle_sim.cli import common
from rattle_sim.errors import EXIT_INTERRUPTED, EXIT_OK

NAME = 'design-check'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('design-check', help='is a clutch rattle-free? which guidelines does '
                                            'it violate?',
                       description='Run a clutch at WOT and coast over 1800-3000 rpm (a study '
                                   'on Dask), say where it rattles and which design '
                                   'guidelines it violates. Exit 0: rattle-free; 3: it '
                                   'rattles; 1: a cell failed.')
    p.add_argument('preset', metavar='PRESET', help='a preset YAML file or a preset name')
    p.add_argument('--resume', action='store_true',
                   help='reuse the finished cells in --out; compute only the missing ones')
    common.add_study_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Check a clutch: rattle-free (exit 0) or rattling (exit 3), and guideline violations."""
    from rattle_sim.errors import EXIT_FAILURE, EXIT_RATTLE
    from rattle_sim.studies import api
    from rattle_sim.studies.design_check import format_check
    from rattle_sim.studies.runner import StudyInterrupted
    try:
        check, study = api.run_design_check(args.preset, resume=args.resume,
                                            **common.study_options(args))
    except StudyInterrupted as exc:
        common.stderr(f'rattle-sim: interrupted; finished cells kept in {exc.outcome.out}')
        return EXIT_INTERRUPTED
    if args.json:
        data = check.to_dict()
        data['out'] = str(study.outcome.out)
        common.print_json(data)
    else:
        print(format_check(check))
        for path in study.figures:
            print(f'figure: {path}')
    if check.failed:
        return EXIT_FAILURE
    return EXIT_OK if check.rattle_free else EXIT_RATTLE
