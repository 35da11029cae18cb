"""``rattle-sim study``: a design study on Dask; the built-in studies; the five guidelines."""

import argparse

from rattle_sim.cli import common
from rattle_sim.errors import EXIT_INTERRUPTED, EXIT_OK

NAME = 'study'


def add_parser(sub) -> None:
    """Register the verb and its options."""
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
    common.add_study_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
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
            options = common.study_options(args)
            findings, runs = api.run_guidelines(args.study, **options)
            if args.json:
                common.print_json({'guidelines': [f.to_dict() for f in findings],
                                   'studies': {r.spec.name: str(r.outcome.out) for r in runs}})
            else:
                engines = sorted({c.settings.engine for r in runs for c in r.cells})
                print(format_report(findings, engine=', '.join(engines)))
            return EXIT_OK
        if not args.study:
            raise InputError('study: give a STUDY (a study file or a built-in name), '
                             '--list or --guidelines')
        study = api.run(args.study, resume=args.resume, **common.study_options(args))
    except StudyInterrupted as exc:
        o = exc.outcome
        common.stderr(f'rattle-sim: interrupted: {len(o.records)} of {o.total} cells done, '
                      f'kept in {o.out}; rerun with --resume to finish')
        return EXIT_INTERRUPTED
    if args.json:
        common.print_json(study.outcome.to_dict())
    else:
        print(api.summary(study))
    return EXIT_FAILURE if study.outcome.failed else EXIT_OK
