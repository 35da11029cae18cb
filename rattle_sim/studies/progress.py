"""The progress line of a running study: cells done of total, rate and ETA, on stderr.

On a terminal the line is redrawn in place after every cell; into a file or
a pipe a new line is written at most every :data:`LOG_INTERVAL_S` seconds and
when the study ends, so that logs stay short.
"""

import sys
import time
from typing import TextIO, Union

__all__ = ['Progress', 'format_duration']

#: Least time between two progress lines when stderr is not a terminal [s].
LOG_INTERVAL_S = 5.0


def format_duration(seconds: float) -> str:
    """Return ``seconds`` as ``1h02m``, ``3m05s`` or ``42s``."""
    seconds = max(0, int(round(seconds)))
    if seconds >= 3600:
        return f'{seconds // 3600}h{seconds % 3600 // 60:02d}m'
    if seconds >= 60:
        return f'{seconds // 60}m{seconds % 60:02d}s'
    return f'{seconds}s'


class Progress:
    """Report the progress of a study.

    :param name: study name
    :param total: number of cells in the study
    :param reused: cells taken from the store (already done)
    :param stream: where to write (default stderr); None writes nothing
    """

    def __init__(self, name: str, total: int, reused: int = 0, *,
                 stream: Union[TextIO, None] = sys.stderr) -> None:
        self.name = name
        self.total = total
        self.reused = reused
        self.computed = 0
        self.failed = 0
        self.stream = stream
        self.start = time.monotonic()
        self._last = 0.0
        self._tty = bool(stream is not None and getattr(stream, 'isatty', lambda: False)())
        self._drawn = False

    @property
    def done(self) -> int:
        """Return the cells done so far (reused ones included)."""
        return self.reused + self.computed

    def line(self) -> str:
        """Return the progress line: done of total, rate (cells per minute) and ETA."""
        elapsed = time.monotonic() - self.start
        rate = 60.0 * self.computed / elapsed if elapsed > 0 and self.computed else 0.0
        remaining = self.total - self.done
        eta = format_duration(60.0 * remaining / rate) if rate > 0 else '?'
        text = (f'[{self.name}] {self.done}/{self.total} cells '
                f'({100.0 * self.done / max(self.total, 1):.0f} %), {rate:.1f} cells/min, '
                f'ETA {eta if remaining else "0s"}')
        if self.failed:
            text += f', {self.failed} failed'
        return text

    def _write(self, text: str, *, final: bool = False) -> None:
        if self.stream is None:
            return
        if self._tty:
            self.stream.write('\r\033[K' + text + ('\n' if final else ''))
            self._drawn = not final
        else:
            self.stream.write(text + '\n')
        self.stream.flush()

    def note(self, message: str) -> None:
        """Write a message on a line of its own (e.g. a failed cell), keeping the bar."""
        if self.stream is None:
            return
        if self._drawn:
            self.stream.write('\r\033[K')
            self._drawn = False
        self.stream.write(message + '\n')
        self.stream.flush()
        if self._tty:
            self._write(self.line())

    def cell_done(self, *, failed: bool = False) -> None:
        """Count one computed cell and redraw (or log) the line."""
        self.computed += 1
        self.failed += int(failed)
        now = time.monotonic()
        if self._tty or now - self._last >= LOG_INTERVAL_S or self.done == self.total:
            self._last = now
            self._write(self.line(), final=self.done == self.total)

    def begin(self, message: str) -> None:
        """Write the opening line (what runs where)."""
        self.note(message)
        self.start = time.monotonic()

    def end(self) -> None:
        """End the line on a terminal (after an interruption)."""
        if self._drawn and self.stream is not None:
            self.stream.write('\n')
            self.stream.flush()
            self._drawn = False
