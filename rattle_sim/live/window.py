"""The diagnostics window of a live trace: its last N firing cycles, thread-safe.

The integration thread appends every chunk of sample rows; another thread
asks for the metrics (:class:`rattle_sim.solve.trace.WindowMetrics`) of the
last ``cycles`` firing cycles.  The window spans firing cycles, not seconds,
so its length follows the engine speed; enough samples are kept for the
window at the lowest firing frequency, so that a drop in speed finds them.
"""

import threading
from typing import Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.solve.trace import RollingWindow, TraceSpec, WindowMetrics

__all__ = ['CycleWindow']


class CycleWindow:
    """The last ``cycles`` firing cycles of a live trace, and their metrics on demand.

    :param spec: the trace spec of the driveline
    :param cycles: firing cycles in the window (at least 1)
    :param firing_hz: the lowest firing frequency the window will be asked for [Hz]
    """

    def __init__(self, spec: TraceSpec, cycles: int, firing_hz: float) -> None:
        self._lock = threading.Lock()
        self.cycles = self._checked(cycles)
        self.lowest_firing_hz = float(firing_hz)
        self._window = RollingWindow(spec, self.cycles / self.lowest_firing_hz)

    @staticmethod
    def _checked(cycles: int) -> int:
        if isinstance(cycles, bool) or int(cycles) != cycles or cycles < 1:
            raise ParameterError('diagnostics_window_cycles', cycles, 'must be an integer >= 1')
        return int(cycles)

    def set_cycles(self, cycles: int) -> None:
        """Change the number of firing cycles in the window (from the next metrics on)."""
        cycles = self._checked(cycles)
        with self._lock:
            self.cycles = cycles

    def add(self, rows: np.ndarray) -> None:
        """Append a chunk of sample rows (times ascending, after the previous chunk's)."""
        with self._lock:
            self._window.keep_s = self.cycles / self.lowest_firing_hz
            self._window.add(rows)

    def metrics(self, firing_hz: float) -> Union[WindowMetrics, None]:
        """Return the metrics of the last ``cycles`` cycles at ``firing_hz`` [Hz], or None.

        None means that no sample has arrived yet.  Before a whole window has
        been simulated, the metrics cover what there is.
        """
        with self._lock:
            return self._window.metrics(firing_hz, self.cycles / float(firing_hz))
