"""Dated benchmark pages: ``docs/benchmarks/<bench>-<date>.md``, written by the benches.

A page names the machine (processor, cores, memory, Python, the load average at
the start and the end), the date, the exact command and then the bench's own
tables, so that a figure can be traced to how it was taken.  Nothing else writes
these pages.
"""

import datetime
import os
from pathlib import Path
import platform
import shlex
import sys
import time
from typing import Optional, Sequence

__all__ = ['machine_lines', 'markdown_table', 'speed_probe_s', 'write_page']

#: Steps of the interpreter speed probe (a plain Python loop).
PROBE_STEPS = 3_000_000


def _processor() -> str:
    try:
        with open('/proc/cpuinfo') as info:
            for line in info:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> str:
    try:
        pages, size = os.sysconf('SC_PHYS_PAGES'), os.sysconf('SC_PAGE_SIZE')
        return f'{pages * size / 2 ** 30:.0f} GiB'
    except (ValueError, OSError, AttributeError):
        return 'unknown'


def speed_probe_s(rounds: int = 3) -> float:
    """Return the best of ``rounds`` timings of a fixed Python loop [s of wall time].

    The host of a virtual machine runs it slower in some spells than in others, whatever
    the guest's load; a page gives the probe at its start and end, so that its figures
    can be set against the spell they were taken in.
    """
    best = float('inf')
    for _ in range(rounds):
        start, total = time.perf_counter(), 0
        for k in range(PROBE_STEPS):
            total += k
        best = min(best, time.perf_counter() - start)
    return best


def machine_lines(load_start: Sequence[float], load_end: Sequence[float],
                  speed_start: Optional[float] = None,
                  speed_end: Optional[float] = None) -> list:
    """Return the page's machine facts as Markdown list items."""
    def load(values) -> str:
        return ', '.join(f'{v:.2f}' for v in values)
    lines = [f'- Processor: {_processor()}, {os.cpu_count()} logical cores, {_memory_gib()}',
             f'- {platform.system()} {platform.release()}, Python {platform.python_version()}',
             f'- Load average (1, 5, 15 min) at the start: {load(load_start)}; at the end: '
             f'{load(load_end)}']
    if speed_start is not None and speed_end is not None:
        lines.append(f'- Speed probe (a {PROBE_STEPS:,}-step Python loop, best of 3; lower is '
                     f'faster): {speed_start:.3f} s at the start, {speed_end:.3f} s at the end')
    return lines


def markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> list:
    """Return the lines of a Markdown table."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows]
    return lines


def write_page(directory: Path, bench: str, title: str, body: Sequence[str], *,
               load_start: Sequence[float], load_end: Sequence[float],
               argv: Sequence[str] = None, speed_start: Optional[float] = None,
               speed_end: Optional[float] = None) -> Path:
    """Write ``<directory>/<bench>-<today>.md``; return its path.

    :param directory: where the pages live (``docs/benchmarks``)
    :param bench: the bench's name, the first word of the file name
    :param title: the page's heading
    :param body: the bench's own lines (tables, notes on the method)
    :param load_start: the load average when the bench started
    :param load_end: and when it ended
    :param argv: the command line (default: this process's)
    :param speed_start: :func:`speed_probe_s` when the bench started [s]
    :param speed_end: and when it ended [s]
    """
    today = datetime.date.today().isoformat()
    command = ' '.join(shlex.quote(a) for a in (argv or [Path(sys.argv[0]).name] + sys.argv[1:]))
    lines = [f'# {title} ({today})', '', f'Command: `{command}`', '', 'Machine:', '']
    lines += machine_lines(load_start, load_end, speed_start, speed_end) + [''] + list(body)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f'{bench}-{today}.md'
    path.write_text('\n'.join(lines).rstrip() + '\n')
    return path
