"""``rattle-sim reproduce``: every cell of the paper's Tables 4, 6 and 8 beside the model."""

import argparse

from rattle_sim.cli import common
from rattle_sim.errors import EXIT_OK

NAME = 'reproduce'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('reproduce', help="the paper's Tables 4, 6 and 8 beside the model",
                       description='Simulate every cell of Tables 4, 6 and 8 to steady state '
                                   "and print the paper's and the simulated values.")
    p.add_argument('--json', action='store_true', help='print the cells as JSON')
    p.add_argument('--markdown', action='store_true',
                   help='with --json: print the markdown table too (without --json it is '
                        'what reproduce prints)')
    common.add_steady(p)
    common.add_engine(p)
    common.add_method(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run every cell of the paper's Tables 4, 6 and 8 and compare."""
    from rattle_sim.paper.tables import markdown_table, reproduce
    from rattle_sim.solve.warming import warm_up
    warm_up(args.engine, log=common.stderr)

    def progress(i, total, cell):
        if not args.quiet:
            common.stderr(f'[{i + 1}/{total}] {cell.preset} {cell.condition} {cell.rpm:g} rpm')
    records = reproduce(progress=progress, steady=common.steady(args), engine=args.engine,
                        coarse=args.coarse, method=args.method)
    if args.json:
        common.print_json(records)
    if args.markdown or not args.json:
        print(markdown_table(records))
    return EXIT_OK
