"""The argument types of the command line: values checked by the one schema, errors in one line.

Every value a tool takes passes through a pydantic type (the bounds of
:mod:`rattle_sim.model.schema`, or :func:`rattle_sim.model.schema.quantity` for a
tool's own option), so a bad option is refused with one line on stderr naming
the option, the value and the accepted range, and exit code 2
(:data:`rattle_sim.errors.EXIT_USAGE`), instead of argparse's usage block.  The
paths a tool writes are checked before any work: a figure's format by its
suffix, a folder that a file stands in the way of.
"""

import argparse
import math
import os
from pathlib import Path
import sys
from typing import Callable

import pydantic

from rattle_sim.errors import EXIT_USAGE
from rattle_sim.model.schema import integer, quantity

__all__ = ['bounded_float', 'bounded_int', 'cpu_cores', 'finite_number', 'OneLineParser',
           'output_folder', 'plot_file', 'schema_value']


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``prog: error: ...``) and exit 2."""

    def error(self, message: str) -> None:
        """Print ``message`` on one line, pointing at ``--help``, and exit with code 2."""
        print(f'{self.prog}: error: {message} (see {self.prog} --help)', file=sys.stderr)
        sys.exit(EXIT_USAGE)


def schema_value(kind) -> Callable[[str], object]:
    """Return an argparse ``type=`` that parses a value of the schema type ``kind``."""
    adapter = pydantic.TypeAdapter(kind)

    def parse(text: str):
        value = text
        for read in (int, float):
            try:
                value = read(text)
                break
            except ValueError:
                pass
        try:
            return adapter.validate_python(value)
        except pydantic.ValidationError as exc:
            reason = exc.errors(include_url=False)[0]['msg']
            reason = reason[len('Value error, '):] if reason.startswith('Value error, ') \
                else reason
            raise argparse.ArgumentTypeError(f'{reason}, got {text!r}') from None
    return parse


def bounded_float(lo: float, hi: float) -> Callable[[str], float]:
    """Return an argparse type: a finite number in ``[lo, hi]``."""
    return schema_value(quantity(lo, hi))


def bounded_int(lo: int, hi: int) -> Callable[[str], int]:
    """Return an argparse type: a whole number in ``[lo, hi]``."""
    return schema_value(quantity(lo, hi, parse=integer))


def finite_number(text: str) -> float:
    """Return ``text`` as a finite float (an argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be a number, got {text!r}') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be finite, got {text!r}')
    return value


def plot_file(text: str) -> str:
    """Return ``text`` if it names an image file matplotlib can write (by its suffix)."""
    from matplotlib.backend_bases import FigureCanvasBase
    formats = FigureCanvasBase.get_supported_filetypes()
    path = Path(text)
    if path.suffix.lower().lstrip('.') not in formats:
        raise argparse.ArgumentTypeError(f'must end in an image format '
                                         f'({", ".join(sorted(formats))}), got {text!r}')
    if any(parent.exists() and not parent.is_dir() for parent in path.parents):
        raise argparse.ArgumentTypeError(f'its folder is a file, got {text!r}')
    return text


def output_folder(text: str) -> str:
    """Return ``text`` if a folder can be made there: refuse a file, or a path under a file."""
    path = Path(text)
    blocker = next((p for p in (path, *path.parents) if os.path.lexists(p) and not p.is_dir()),
                   None)
    if blocker is not None:
        where = '' if blocker == path else f' ({str(blocker)!r} is a file)'
        what = 'is a file, not a folder' if blocker == path else 'cannot be a folder'
        raise argparse.ArgumentTypeError(f'{text!r} {what}{where}')
    return text


def cpu_cores() -> int:
    """Return the number of CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1
