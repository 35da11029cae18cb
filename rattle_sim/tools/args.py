"""Command-line arguments of the bag tools: bounded values, and errors in one line.

``rattle-analyze`` and ``rattle-replay`` refuse a bad option with one line on
stderr naming the option, the value and the accepted range, and exit code 2
(:data:`rattle_sim.errors.EXIT_USAGE`), instead of argparse's usage block.
"""

import argparse
import math
import sys

from rattle_sim.errors import EXIT_USAGE

__all__ = ['bounded_float', 'bounded_int', 'OneLineParser']


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``prog: error: ...``) and exit 2."""

    def error(self, message: str) -> None:
        """Print ``message`` on one line, pointing at ``--help``, and exit with code 2."""
        print(f'{self.prog}: error: {message} (see --help)', file=sys.stderr)
        sys.exit(EXIT_USAGE)


def bounded_float(lo: float, hi: float):
    """Return an argparse type: a finite number in ``[lo, hi]``."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(f'must be a number in [{lo:g}, {hi:g}], got {text!r}')
        return value
    return parse


def bounded_int(lo: int, hi: int):
    """Return an argparse type: a whole number in ``[lo, hi]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f'must be a whole number in [{lo}, {hi}], got '
                                             f'{text!r}')
        return value
    return parse
