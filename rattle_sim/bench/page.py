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
from typing import Sequence

__all__ = ['machine_lines', 'markdown_table', 'write_page']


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


def machine_lines(load_start: Sequence[float], load_end: Sequence[float]) -> list:
    """Return the page's machine facts as Markdown list items."""
    def load(values) -> str:
        return ', '.join(f'{v:.2f}' for v in values)
    return [f'- Processor: {_processor()}, {os.cpu_count()} logical cores, {_memory_gib()}',
            f'- {platform.system()} {platform.release()}, Python {platform.python_version()}',
            f'- Load average (1, 5, 15 min) at the start: {load(load_start)}; at the end: '
            f'{load(load_end)}']


def markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> list:
    """Return the lines of a Markdown table."""
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |' for row in rows]
    return lines


def write_page(directory: Path, bench: str, title: str, body: Sequence[str], *,
               load_start: Sequence[float], load_end: Sequence[float],
               argv: Sequence[str] = None) -> Path:
    """Write ``<directory>/<bench>-<today>.md``; return its path.

    :param directory: where the pages live (``docs/benchmarks``)
    :param bench: the bench's name, the first word of the file name
    :param title: the page's heading
    :param body: the bench's own lines (tables, notes on the method)
    :param load_start: the load average when the bench started
    :param load_end: and when it ended
    :param argv: the command line (default: this process's)
    """
    today = datetime.date.today().isoformat()
    command = ' '.join(shlex.quote(a) for a in (argv or [Path(sys.argv[0]).name] + sys.argv[1:]))
    lines = [f'# {title} ({today})', '', f'Command: `{command}`', '', 'Machine:', '']
    lines += machine_lines(load_start, load_end) + [''] + list(body)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f'{bench}-{today}.md'
    path.write_text('\n'.join(lines).rstrip() + '\n')
    return path
