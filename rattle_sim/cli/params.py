"""``rattle-sim params``: the fully resolved SI parameter set of a scenario."""

import argparse

from rattle_sim.cli import common
from rattle_sim.errors import EXIT_OK

NAME = 'params'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('params', help='print the fully resolved SI parameter set',
                       description='Print every resolved parameter in SI, with each '
                                   "coupling's damping coefficient and static operating point.")
    common.add_scenario_arguments(p)
    p.add_argument('--format', choices=('yaml', 'json'), default='yaml', help='output format')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the fully resolved SI parameter set."""
    import yaml

    from rattle_sim.model.scenario import describe
    data = describe(common.scenario(args))
    if args.format == 'json':
        common.print_json(data)
    else:
        print(yaml.safe_dump(common.plain(data), sort_keys=False), end='')
    return EXIT_OK
