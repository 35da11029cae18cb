"""Soft real-time pacing: simulated time against the wall clock, with a bounded catch-up.

Tick ``k`` of a :class:`Pacer` is due at wall time ``anchor + k * period / rtf``.
A tick that starts late runs at once, and so do the ticks after it until the
schedule is met again: short delays are caught up and simulated time does not
drift.  A long delay is not: once a tick is more than ``max_catch_up_s`` late,
the pacer gives the delay up and re-anchors its schedule at the present
(it *drops behind* wall time), because running at several times real speed to
catch up would hand every ``/clock`` consumer a burst of simulated time.

Every tick's lateness is kept, so that its median and 99th percentile can be
reported.
"""

import bisect
from collections import deque
import math
import os
import threading
import time
from typing import Callable, Mapping, Union

import numpy as np

__all__ = ['DEFAULT_MAX_CATCH_UP_S', 'injected_delays', 'LATENESS_TICKS', 'Pacer', 'process_age_s',
           'SHORT_WAIT_S', 'TEST_DELAYS_ENV']

#: Default largest delay that is caught up [s of wall time].
DEFAULT_MAX_CATCH_UP_S = 0.25

#: Waits up to this long sleep plainly, longer ones wait on the stop request [s of wall time]
#: (a stop is then noticed within one such wait).
SHORT_WAIT_S = 0.02

#: Ticks whose lateness makes up the median and the 99th percentile.
LATENESS_TICKS = 2000

#: Environment variable of the test-only delays (see :func:`injected_delays`).
TEST_DELAYS_ENV = 'RATTLE_SIM_TEST_DELAYS'


def _wall_of(entry: tuple) -> float:
    return entry[0]


class Pacer:
    """Soft real-time pacing of simulated time against the wall clock.

    :param period_s: simulated time per tick [s]
    :param real_time_factor: simulated seconds per wall second; 0 runs free
    :param max_catch_up_s: largest lateness that is caught up [s of wall time];
        a later tick re-anchors the schedule instead (0: never catch up)
    :param clock: the wall clock [s] (``time.monotonic``; a test passes its own)
    :param sleep: sleeps a short wait [s] (``time.sleep``; a test passes its own)
    """

    def __init__(self, period_s: float, real_time_factor: float = 1.0, *,
                 max_catch_up_s: float = DEFAULT_MAX_CATCH_UP_S,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.period_s = float(period_s)
        self.real_time_factor = float(real_time_factor)
        self.max_catch_up_s = float(max_catch_up_s)
        self.clock = clock
        self.sleep = sleep
        #: Paced ticks so far.
        self.ticks = 0
        #: Ticks that started after they were due (the one before took too long).
        self.late = 0
        #: Ticks that started more than one period late.
        self.missed = 0
        #: Times the schedule was given up and re-anchored (delays beyond max_catch_up_s).
        self.drops = 0
        #: Wall time given up by those re-anchorings [s].
        self.dropped_s = 0.0
        self._anchor_wall = clock()
        self._anchor_sim = 0.0
        self._history = deque(maxlen=4096)
        self._lateness = deque(maxlen=LATENESS_TICKS)

    def reset(self, sim_time: float, *, period_s: Union[float, None] = None,
              real_time_factor: Union[float, None] = None,
              max_catch_up_s: Union[float, None] = None) -> None:
        """Re-anchor at ``sim_time`` [s], optionally with a new period, rate or catch-up limit."""
        if period_s is not None:
            self.period_s = float(period_s)
        if real_time_factor is not None:
            self.real_time_factor = float(real_time_factor)
        if max_catch_up_s is not None:
            self.max_catch_up_s = float(max_catch_up_s)
        self._anchor_wall = self.clock()
        self._anchor_sim = float(sim_time)

    def due(self, sim_time: float) -> float:
        """Return the wall time at which simulated time ``sim_time`` is due [s]."""
        return self._anchor_wall + (sim_time - self._anchor_sim) / self.real_time_factor

    def wait_for(self, sim_time: float, stop: threading.Event) -> bool:
        """Wait until the tick that ends at ``sim_time`` [s] is due; False if ``stop`` was set.

        :param sim_time: simulated time at the end of the tick [s]
        :param stop: an event whose ``wait(timeout)`` sleeps and returns True once set
        """
        if self.real_time_factor <= 0.0:
            return not stop.is_set()
        due = self.due(sim_time)
        now = self.clock()
        late = now - due
        self.ticks += 1
        if late < 0.0:
            self._lateness.append(0.0)
            if -late <= SHORT_WAIT_S:
                self.sleep(-late)  # a plain sleep: half the CPU of an event's timed wait
            elif stop.wait(-late):
                return False
            return not stop.is_set()
        self._lateness.append(late)
        self.late += 1
        if late > self.period_s / self.real_time_factor:
            self.missed += 1
        if late > self.max_catch_up_s:
            self.drops += 1
            self.dropped_s += late
            self._anchor_wall, self._anchor_sim = now, float(sim_time)
        return not stop.is_set()

    def record(self, sim_time: float) -> None:
        """Note that ``sim_time`` [s] was reached now (for the achieved real-time factor)."""
        self._history.append((self.clock(), sim_time))

    def achieved_factor(self, span_s: float = 1.0) -> float:
        """Return simulated / wall time over about the last ``span_s`` wall seconds."""
        history = list(self._history)  # a snapshot: the integration thread appends
        if len(history) < 2:
            return 0.0
        wall_end, sim_end = history[-1]
        first = bisect.bisect_left(history, wall_end - span_s, key=_wall_of)
        wall, sim = history[min(first, len(history) - 1)]
        if wall_end - wall <= 0.0:
            return 0.0
        return (sim_end - sim) / (wall_end - wall)

    def lateness(self) -> tuple:
        """Return the (median, 99th percentile) lateness of the recent ticks [s].

        A tick that was waited for has lateness 0; (nan, nan) before the first
        paced tick (and while running free).
        """
        values = np.fromiter(list(self._lateness), dtype=float)
        if not values.size:
            return (math.nan, math.nan)
        median, p99 = np.percentile(values, [50.0, 99.0])
        return (float(median), float(p99))


def process_age_s() -> float:
    """Return seconds since this process started (Linux /proc; NaN elsewhere)."""
    try:
        with open('/proc/self/stat') as stat, open('/proc/uptime') as uptime:
            fields = stat.read().rsplit(')', 1)[1].split()
            start = int(fields[19]) / os.sysconf('SC_CLK_TCK')
            return float(uptime.read().split()[0]) - start
    except (OSError, ValueError, IndexError):
        return float('nan')


def injected_delays(environ: Mapping[str, str] = os.environ) -> dict:
    """Return the delays [s] that tests inject into the node, from ``RATTLE_SIM_TEST_DELAYS``.

    The variable holds ``name=seconds`` pairs separated by commas: ``chunk``
    sleeps after every integration chunk (an artificially slow loop),
    ``shutdown`` sleeps at the start of shutdown (a slow shutdown).  It is for
    tests only; a malformed entry is ignored.
    """
    delays = {}
    for item in environ.get(TEST_DELAYS_ENV, '').split(','):
        name, _, value = item.partition('=')
        try:
            seconds = float(value)
        except ValueError:
            continue
        if math.isfinite(seconds) and seconds > 0.0:
            delays[name.strip()] = seconds
    return delays
