"""The diagnostics window of a live trace: its last N firing cycles, thread-safe.

The integration thread appends every chunk of sample rows; another thread
asks for the metrics (:class:`rattle_sim.solve.trace.WindowMetrics`) of the
last ``cycles`` firing cycles.  The window spans firing cycles, not seconds,
so its length follows the engine speed; enough samples are kept for the
window at the lowest firing frequency, so that a drop in speed finds them.

The samples are copied into a ring buffer sized for that window, so that a
chunk costs one copy of its rows and the integrator may reuse its row buffer;
the metrics copy the window out under the lock and compute outside it.
"""

import math
import threading
from typing import Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.solve.trace import last_window, TraceSpec, window_metrics, WindowMetrics

__all__ = ['CycleWindow']

#: Rows kept beyond the window at the lowest firing frequency (a sample's rounding).
SPARE_ROWS = 2


class CycleWindow:
    """The last ``cycles`` firing cycles of a live trace, and their metrics on demand.

    :param spec: the trace spec of the driveline
    :param cycles: firing cycles in the window (at least 1)
    :param firing_hz: the lowest firing frequency the window will be asked for [Hz]
    :param sample_rate_hz: the rate of the rows that will be added [Hz]
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    """

    def __init__(self, spec: TraceSpec, cycles: int, firing_hz: float, *,
                 sample_rate_hz: float, band_hz: Union[float, None] = None) -> None:
        self._lock = threading.Lock()
        self.spec = spec
        self.band_hz = band_hz
        self.lowest_firing_hz = float(firing_hz)
        self.sample_rate_hz = float(sample_rate_hz)
        self.cycles = self._checked(cycles)
        self._ring = np.empty((self._capacity(self.cycles), spec.layout.width))
        self._end = 0      # rows written in all (the next row goes to _end % capacity)

    @staticmethod
    def _checked(cycles: int) -> int:
        if isinstance(cycles, bool) or int(cycles) != cycles or cycles < 1:
            raise ParameterError('diagnostics_window_cycles', cycles, 'must be an integer >= 1')
        return int(cycles)

    def _capacity(self, cycles: int) -> int:
        return int(math.ceil(cycles / self.lowest_firing_hz * self.sample_rate_hz)) + SPARE_ROWS

    def set_cycles(self, cycles: int) -> None:
        """Change the number of firing cycles in the window (from the next metrics on)."""
        cycles = self._checked(cycles)
        with self._lock:
            kept = self._ordered()
            self.cycles = cycles
            self._ring = np.empty((self._capacity(cycles), self._ring.shape[1]))
            self._end = 0
            self._append(kept)

    def clear(self) -> None:
        """Forget every sample (the trace starts again)."""
        with self._lock:
            self._end = 0

    def add(self, rows: np.ndarray) -> None:
        """Append a chunk of sample rows (times ascending, after the previous chunk's)."""
        with self._lock:
            self._append(rows)

    def _append(self, rows: np.ndarray) -> None:
        capacity = self._ring.shape[0]
        rows = rows[-capacity:]
        m = len(rows)
        start = self._end % capacity
        first = min(m, capacity - start)
        self._ring[start:start + first] = rows[:first]
        self._ring[:m - first] = rows[first:]
        self._end += m

    def _ordered(self, last: Union[int, None] = None) -> np.ndarray:
        """Return a copy of the kept rows, oldest first (only the ``last`` ones if given)."""
        capacity = self._ring.shape[0]
        count = min(self._end, capacity, capacity if last is None else last)
        start = (self._end - count) % capacity
        if start + count <= capacity:
            return self._ring[start:start + count].copy()
        return np.concatenate((self._ring[start:], self._ring[:start + count - capacity]))

    def metrics(self, firing_hz: float) -> Union[WindowMetrics, None]:
        """Return the metrics of the last ``cycles`` cycles at ``firing_hz`` [Hz], or None.

        None means that no sample has arrived yet.  Before a whole window has
        been simulated, the metrics cover what there is.
        """
        with self._lock:
            if not self._end:
                return None
            length = self.cycles / float(firing_hz)
            rows = self._ordered(int(math.ceil(length * self.sample_rate_hz)) + SPARE_ROWS)
        return window_metrics(last_window(rows, length), self.spec, firing_hz,
                              band_hz=self.band_hz)
