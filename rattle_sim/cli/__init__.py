"""The ``rattle-sim`` command line: one module per verb over the package's API.

Each verb module (``params``, ``modes``, ``run`` ...) registers its options with
``add_parser`` and runs in ``run(args)``, which returns an exit code: 0 on success,
1 when a run fails, 2 for bad arguments or parameters (one line naming the field),
and the verb's own codes (``design-check``: 3 when the clutch rattles).  A verb
imports what it runs on inside ``run``, so that ``--help`` and the light verbs
start in a fraction of a second.  The argument types are :mod:`rattle_sim.cli.args`,
the options verbs share :mod:`rattle_sim.cli.common`.
"""

import sys
from typing import Sequence, Union

from rattle_sim import __version__
from rattle_sim.cli import bench, calibrate, continuation, demo, design_check, modes, overview
from rattle_sim.cli import params, reproduce, run, study
from rattle_sim.cli.args import OneLineParser
from rattle_sim.cli.common import stderr
from rattle_sim.errors import exit_code, EXIT_INTERRUPTED, EXIT_OK, RattleSimError

__all__ = ['build_parser', 'main', 'VERBS']

#: The verbs, in the order ``--help`` lists them.
VERBS = (params, modes, run, reproduce, bench, continuation, demo, overview, study,
         design_check, calibrate)


def build_parser() -> OneLineParser:
    """Return the argument parser of ``rattle-sim``."""
    parser = OneLineParser(
        prog='rattle-sim',
        description='Driveline gear-rattle simulator after Yoon & Kim (2015): a 6-DOF '
                    '(7-DOF with a dual-mass flywheel) torsional model with a multi-staged '
                    'clutch damper, gear backlash and drag torques, under WOT and coast.',
        epilog="Units are SI inside; presets are in the paper's units (kgf m, deg). "
               'The guides, the reference and the model notes are in docs/.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for verb in VERBS:
        verb.add_parser(sub)
    return parser


def main(argv: Union[Sequence[str], None] = None) -> int:
    """Run ``rattle-sim``; return the exit code."""
    args = build_parser().parse_args(argv)
    args.argv = ['rattle-sim', *(sys.argv[1:] if argv is None else argv)]  # as typed
    try:
        return args.func(args)
    except RattleSimError as exc:
        stderr(f'rattle-sim: error: {exc}')
        return exit_code(exc)
    except KeyboardInterrupt:
        stderr('rattle-sim: interrupted')
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into e.g. head, which has closed
        sys.stderr.close()
        return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
