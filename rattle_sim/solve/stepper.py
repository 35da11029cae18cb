"""The stepper base: what every engine shares, as scipy's ``OdeSolver`` is for its methods.

A stepper holds the relative state of one scenario and advances it on the uniform
output grid: sample ``k`` is the state at ``k * sample_dt``.  :class:`Stepper` owns
the time reached, the grid and the next sample to write, the rows' layout and
buffers (``advance(out=...)``) and the counters; an engine implements its step
(:meth:`Stepper._step_impl`), the change of load and the description of itself.
"""

import math
from typing import Union

import numpy as np

from rattle_sim.solve.trace import SampleLayout

__all__ = ['Stepper']


class Stepper:
    """The stepper interface of every engine, and its bookkeeping.

    * ``t`` [s]: the ``t_end`` of the last advance; ``y``: the state ``[delta, rate]``
      (each engine's);
    * ``layout``: the :class:`~rattle_sim.solve.trace.SampleLayout` of its rows;
    * ``advance(t_end, record=True, out=None)`` integrates to ``t_end`` and returns the
      new samples, those at ``k * sample_dt`` from ``k_next`` up to ``t_end`` (none with
      ``record=False``), in ``out`` where a caller reuses a buffer of
      ``row_capacity(t_end)`` rows;
    * ``set_load(excitation, drag_accel)`` changes the engine torque and drags from the
      current time on, the mechanical state carried over;
    * ``counters()`` and ``describe()`` report its work and settings.

    :param scenario: the resolved scenario
    :param options: :class:`rattle_sim.solve.engines.EngineOptions` (``sample_rate_hz``)
    :ivar k_next: the index of the next output sample to write
    :ivar counts: the counters, named by :attr:`COUNTERS`, int
    """

    #: Engine name, as ``--engine`` spells it.
    name = ''

    #: Names of the entries of ``counts``.
    COUNTERS = ()

    #: The engine writes every sample, recorded or not: its buffer always needs room.
    SAMPLES_UNRECORDED = False

    def __init__(self, scenario, options) -> None:
        self.scenario = scenario
        self.model = scenario.model
        self.layout = SampleLayout.from_driveline(scenario.driveline)
        self.sample_dt = 1.0 / float(options.sample_rate_hz)
        self.t = 0.0
        self.k_next = 0
        self.counts = np.zeros(len(self.COUNTERS), dtype=np.int64)

    @property
    def sample_rate_hz(self) -> float:
        """Return the output sample rate [Hz]."""
        return 1.0 / self.sample_dt

    def last_sample(self, t_end: float) -> int:
        """Return the last output sample at or before ``t_end`` (-1 before the first).

        The largest ``k`` with ``k * sample_dt <= t_end``: the test the engines make.
        """
        dt = self.sample_dt
        k = int(math.floor(t_end / dt))
        while (k + 1) * dt <= t_end:
            k += 1
        while k >= 0 and k * dt > t_end:
            k -= 1
        return k

    def row_capacity(self, t_end: float) -> int:
        """Return the most rows ``advance(t_end)`` can return (the size of an ``out``)."""
        return max(self.last_sample(float(t_end)) - self.k_next + 1, 1)

    def advance(self, t_end: float, *, record: bool = True,
                out: Union[np.ndarray, None] = None) -> np.ndarray:
        """Integrate to ``t_end`` [s] and return the new sample rows, shape (m, width).

        :param t_end: end time [s]
        :param record: False returns no rows (an engine may step coarsely meanwhile)
        :param out: a buffer for the rows, reused by a caller that reads them before the
            next advance (see :meth:`rattle_sim.solve.trace.SampleLayout.rows`); the rows
            returned are then a view of it
        :raises SimulationError: where the engine fails (it says why and where)
        :raises ValueError: if ``out`` cannot hold :meth:`row_capacity` rows
        """
        t_end = float(t_end)
        if not t_end > self.t:
            return np.empty((0, self.layout.width))
        last = self.last_sample(t_end)
        room = max(last - self.k_next + 1, 1) if record or self.SAMPLES_UNRECORDED else 1
        rows = self.layout.rows(room, out)
        count = self._step_impl(t_end, record, rows)
        self.t = t_end
        if not record:
            self.k_next = max(self.k_next, last + 1)
            return rows[:0]
        return rows[:count]

    def counters(self) -> dict:
        """Return the work done so far: each counter of :attr:`COUNTERS`."""
        return {name: int(count) for name, count in zip(self.COUNTERS, self.counts)}

    # what an engine implements --------------------------------------------------------------

    def _step_impl(self, t_end: float, record: bool, rows: np.ndarray) -> int:
        """Integrate from ``t`` to ``t_end``; write the samples from ``k_next``; return them.

        The engine writes its samples into ``rows`` (room for :meth:`row_capacity`, or one
        row where not recorded and the engine writes none), advances ``k_next`` past them,
        counts its work in ``counts`` and raises
        :class:`~rattle_sim.errors.SimulationError` on failure.
        """
        raise NotImplementedError

    def set_load(self, excitation: np.ndarray, drag_accel: np.ndarray) -> None:
        """Change the engine excitation and drags from the current time on."""
        raise NotImplementedError

    def describe(self) -> dict:
        """Return the engine's settings (JSON-ready)."""
        raise NotImplementedError
