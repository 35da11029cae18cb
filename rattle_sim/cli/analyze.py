"""``rattle-analyze``: the rattle of a recorded bag, segment by segment (streamed).

See :mod:`rattle_sim.ros.analysis` for how a bag is split and measured.
"""

import json
import os
import sys
from typing import Sequence, Union

from rattle_sim.cli.args import OneLineParser, schema_value
from rattle_sim.errors import BagError, EXIT_OK, EXIT_TRUNCATED, EXIT_USAGE, RattleSimError
from rattle_sim.model.schema import BandHz, WindowCycles
from rattle_sim.ros.analysis import analyze_bag, DEFAULT_CYCLES, format_table, MAX_CYCLES
from rattle_sim.ros.analysis import state_line

__all__ = ['build_parser', 'main']


def _print(text: str) -> bool:
    """Print to stdout; return False if the reader went away (``| head``)."""
    try:
        print(text, flush=True)
        return True
    except BrokenPipeError:
        # Point stdout at /dev/null so that the interpreter's final flush stays quiet.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return False


def build_parser() -> OneLineParser:
    """Return the argument parser of ``rattle-analyze``."""
    parser = OneLineParser(
        prog='rattle-analyze',
        description='Offline rattle analysis of a rattle_sim bag: split it by condition '
                    '(WOT / coast) using the recorded throttle and report, per segment, the '
                    'P-P mesh accelerations and impact types over its last window. The bag is '
                    'streamed (memory does not grow with its length). A bag that is not '
                    'finalised (cut, killed, a full disk) is analysed up to its last complete '
                    'record, labelled with the time it covers; so is a bag whose node died or '
                    'whose recording failed, and the exit code is then '
                    f'{EXIT_TRUNCATED}.',
        epilog=f'exit codes: {EXIT_OK} complete recording analysed, {EXIT_TRUNCATED} incomplete '
               'recording (truncated or not finalised, the node died, or the recording failed) '
               f'analysed up to its end, {EXIT_USAGE} bad option or unreadable bag')
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--plot', metavar='DIR', help='write one PNG per segment into DIR')
    parser.add_argument('--cycles', type=schema_value(WindowCycles), default=DEFAULT_CYCLES,
                        metavar='N', help=f'firing cycles per window, 1..{MAX_CYCLES} '
                                          f'(default: {DEFAULT_CYCLES})')
    parser.add_argument('--band-hz', type=schema_value(BandHz), default=None, metavar='HZ',
                        help='also report P-P after a zero-phase low-pass at HZ, below the '
                             'Nyquist frequency of the recorded samples (a measurement band, '
                             'e.g. 1000), as rattle-sim run --band-hz')
    return parser


def main(argv: Union[Sequence[str], None] = None) -> int:
    """Run ``rattle-analyze``; return the exit code."""
    args = build_parser().parse_args(argv)
    try:
        report = analyze_bag(args.bag, cycles=args.cycles, plot_dir=args.plot,
                             band_hz=args.band_hz)
    except RattleSimError as exc:
        print(f'rattle-analyze: error: {exc}', file=sys.stderr)
        return EXIT_USAGE if isinstance(exc, BagError) else exc.exit_code
    text = json.dumps(report, indent=2) if args.json else format_table(report)
    if not _print(text):
        return EXIT_OK
    for path in report['plots']:
        print(f'wrote {path}', file=sys.stderr)
    if report['gaps']:
        print(f"rattle-analyze: warning: the recorded state has {report['gaps']} gap(s) "
              '(the recorder dropped samples)', file=sys.stderr)
    if not report['complete']:
        print(f'rattle-analyze: warning: {state_line(report)}', file=sys.stderr)
        return EXIT_TRUNCATED
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
