"""The integration loop of a live simulation: paced chunks on a thread of their own.

A :class:`LiveRunner` advances a :class:`~rattle_sim.live.simulation.LiveSimulation`
one chunk at a time, each when the :class:`~rattle_sim.live.pacing.Pacer` says it is
due.  A chunk is one publish period of simulated time, or several where that is
still short in wall time (faster than real time, or running free; see
:func:`periods_per_chunk`), so that the loop never wakes more often than about
once per wall millisecond.  At each chunk boundary the runner first takes the
inputs that have arrived (a callback: the node takes its subscriptions' queues),
so the newest inputs apply from that chunk on; then it integrates, hands the
chunk's sample rows to the diagnostics window and to a callback with the publish
stamps the chunk holds (the node publishes a message set per stamp), and stops on
a stop request, at ``duration_s`` or on a failure.  It always ends by requesting
a stop itself, so that whoever waits for the stop request (the node's main
thread) learns that the simulation ended.

Stamps are counted in whole publish periods from an anchor, ``t = anchor + k P``,
so that they do not drift with rounding.
"""

import math
import sys
import threading
import time
from typing import Callable, Union

import numpy as np

from rattle_sim.errors import RattleSimError
from rattle_sim.live.control import Control, PAUSE, RESET, RESUME, STEP
from rattle_sim.live.pacing import Pacer
from rattle_sim.live.simulation import LiveSimulation
from rattle_sim.live.threads import name_this_thread
from rattle_sim.live.window import CycleWindow

__all__ = ['CHUNK_WALL_S', 'FREE_RUNNING_CHUNK_S', 'JOIN_TIMEOUT_S', 'LiveRunner',
           'periods_per_chunk', 'SWITCH_INTERVAL_S', 'THREAD_NAME']

#: Python's thread switch interval while a runner runs [s]: the default 5 ms would let
#: another thread (the executor, the recorder's feeder) hold the GIL for several 1 ms chunks.
SWITCH_INTERVAL_S = 2e-4

#: The integration thread's name (in Python and for the operating system).
THREAD_NAME = 'rattle_loop'

#: Default longest wait for the loop to end [s].
JOIN_TIMEOUT_S = 10.0

#: Wall time a paced chunk lasts at least by default, where the publish period allows [s]
#: (the node's ``loop_period_s``): inputs are taken, and a chunk's messages leave, once per
#: chunk, and each chunk costs about 0.1 ms of CPU whatever its length.
CHUNK_WALL_S = 4e-3

#: Simulated time of a chunk while running free or stepping [s].
FREE_RUNNING_CHUNK_S = 0.02

#: Longest wait of a paused loop before it takes the inputs that arrived [s].
PARK_S = 0.02


def periods_per_chunk(period_s: float, real_time_factor: float, sample_dt: float,
                      chunk_wall_s: float = CHUNK_WALL_S) -> int:
    """Return the publish periods one chunk spans.

    As many as last about ``chunk_wall_s`` of wall time (at least one), and
    :data:`FREE_RUNNING_CHUNK_S` worth while running free.  Only a period that is a whole
    number of samples is batched: the messages of a batched chunk are its sample rows at
    the stamps.

    :param period_s: publish period [s of simulated time]
    :param real_time_factor: simulated seconds per wall second; 0 runs free
    :param sample_dt: the integrator's sample interval [s]
    :param chunk_wall_s: wall time a paced chunk lasts at least [s]
    """
    samples = period_s / sample_dt
    if abs(samples - round(samples)) > 1e-9 * max(samples, 1.0):
        return 1
    span = FREE_RUNNING_CHUNK_S if real_time_factor <= 0.0 else chunk_wall_s * real_time_factor
    return max(1, int(span / period_s + 1e-9))


class LiveRunner:
    """Run a live simulation in soft real time on a thread of its own.

    :param sim: the live simulation
    :param pacer: its pacing against the wall clock (its period is the chunk length)
    :param window: the diagnostics window that every chunk is added to
    :param on_chunk: called after each chunk as ``on_chunk(rows, stamps, index)``: its
        sample rows (valid until the next call), its publish stamps [s] (an array) and
        the index of the sample row at each stamp, or None where a stamp falls between
        samples (then the chunk has one stamp, its end, and the stepper's state is
        published); and once with ``(None, [t0], None)`` for the initial state
    :param take_inputs: called at each chunk boundary, before the chunk is integrated (and
        while paused; in a step only at its start, so that a step's outputs follow from the
        inputs that arrived before it)
    :param on_reset: called after a reset, before the initial state is handed on
    :param paused: start paused: the simulation advances only when stepped
    :param stop: the stop request (``is_set()``, ``wait(timeout)``, ``request(reason)``)
    :param duration_s: simulated time after which the loop ends [s]; 0 runs until stopped
    :param log: called with a line of information (the first state, the duration reached)
    :param chunk_delay_s: extra wall time slept after every chunk [s] (tests: a slow loop)
    :param chunk_wall_s: wall time a paced chunk lasts at least, where the publish period
        allows [s] (see :func:`periods_per_chunk`)
    """

    def __init__(self, sim: LiveSimulation, pacer: Pacer, window: CycleWindow, *,
                 on_chunk: Callable, stop,
                 take_inputs: Callable[[], None] = lambda: None, duration_s: float = 0.0,
                 log: Callable[[str], None] = lambda line: None,
                 chunk_delay_s: float = 0.0, on_reset: Callable[[], None] = lambda: None,
                 paused: bool = False, chunk_wall_s: float = CHUNK_WALL_S) -> None:
        self.sim, self.pacer, self.window = sim, pacer, window
        self.on_chunk, self.stop, self.log = on_chunk, stop, log
        self.take_inputs, self.on_reset = take_inputs, on_reset
        #: Whether the simulation waits for steps (see :meth:`pause`).
        self.paused = bool(paused)
        #: Where other threads ask to pause, resume, step or reset.
        self.control = Control()
        self.duration_s = float(duration_s)
        self.chunk_delay_s = float(chunk_delay_s)
        self.chunk_wall_s = float(chunk_wall_s)
        #: Why the loop failed (one line), or None.
        self.failure: Union[str, None] = None
        self.wall_start = time.monotonic()
        self.wall_end: Union[float, None] = None
        self._anchor, self._k = sim.t, 0
        self._buffer = None
        self._pacing = {}  # pacing settings to apply at the next chunk boundary
        self._grid_key, self._grid = None, None  # the chunk's periods at a pace, cached
        #: Resets so far.
        self.resets = 0
        self._simulated_before = 0.0  # simulated time before the last reset [s]
        self._thread = threading.Thread(target=self._run, name=THREAD_NAME,
                                        daemon=True)

    def start(self) -> None:
        """Start the loop on its thread (and shorten the interpreter's thread switch interval)."""
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self.wall_start = time.monotonic()
        self._thread.start()

    def join(self, timeout: Union[float, None] = JOIN_TIMEOUT_S) -> bool:
        """Wait for the loop to end (after a stop request); return True if it has."""
        if self._thread.ident is not None:
            self._thread.join(timeout)
        return not self._thread.is_alive()

    def pause(self, timeout: float = JOIN_TIMEOUT_S) -> float:
        """Stop the simulation at its next chunk boundary; return the simulated time there [s].

        Paused, nothing is integrated or published; inputs are still taken (and counted)
        and apply from the next step or the resumption on.
        """
        return self.control.ask(PAUSE, timeout=timeout)

    def resume(self, timeout: float = JOIN_TIMEOUT_S) -> float:
        """Run on in real time (the pacing re-anchored at now); return the simulated time [s]."""
        return self.control.ask(RESUME, timeout=timeout)

    def step(self, periods: int, timeout: float = 600.0) -> float:
        """Advance a paused simulation by ``periods`` publish periods as fast as it goes.

        Every period's message set is handed on, as when running; the inputs that
        arrived before the step apply from its start.  Return the simulated time after
        it [s].

        :raises ControlError: while the simulation runs (pause it first)
        """
        return self.control.ask(STEP, periods, timeout=timeout)

    def reset(self, timeout: float = JOIN_TIMEOUT_S) -> float:
        """Start again at t = 0 from the static point of the current inputs; return 0.0."""
        return self.control.ask(RESET, timeout=timeout)

    def configure(self, *, throttle: Union[float, None] = None,
                  engine_rpm: Union[float, None] = None,
                  throttle_ramp_s: Union[float, None] = None,
                  diagnostics_window_cycles: Union[int, None] = None,
                  duration_s: Union[float, None] = None,
                  real_time_factor: Union[float, None] = None,
                  publish_rate_hz: Union[float, None] = None,
                  max_catch_up_s: Union[float, None] = None) -> None:
        """Apply changed settings (the node's run-time parameters); None leaves one as it is.

        :param throttle: target throttle 0..1
        :param engine_rpm: engine speed [rev/min] (clamped to the tables)
        :param throttle_ramp_s: time for the throttle to travel 0 -> 1 [s]
        :param diagnostics_window_cycles: firing cycles in the diagnostics window
        :param duration_s: simulated time after which the loop ends [s]; 0 never
        :param real_time_factor: simulated seconds per wall second; 0 runs free
        :param publish_rate_hz: chunks per simulated second [Hz]
        :param max_catch_up_s: largest delay that is caught up [s]
        :raises ParameterError: for a value the simulation refuses
        """
        if throttle is not None:
            self.sim.set_throttle(throttle)
        if engine_rpm is not None:
            self.sim.set_engine_speed(engine_rpm)
        if throttle_ramp_s is not None:
            self.sim.set_ramp(throttle_ramp_s)
        if diagnostics_window_cycles is not None:
            self.window.set_cycles(diagnostics_window_cycles)
        if duration_s is not None:
            self.duration_s = float(duration_s)
        pacing = {'real_time_factor': real_time_factor, 'max_catch_up_s': max_catch_up_s,
                  'period_s': None if publish_rate_hz is None else 1.0 / publish_rate_hz}
        pacing = {name: value for name, value in pacing.items() if value is not None}
        if pacing:
            if self._thread.is_alive():
                self._pacing = {**self._pacing, **pacing}  # the loop applies it
            else:
                self._repace(pacing)

    def _repace(self, pacing: dict) -> None:
        """Apply new pacing settings and re-anchor the schedule and the stamps at now."""
        self.pacer.reset(self.sim.t, **pacing)
        self._anchor, self._k = self.sim.t, 0

    def _run(self) -> None:
        name_this_thread(THREAD_NAME)
        try:
            self._loop()
        except Exception as exc:  # an integration failure, or one of the callback
            self.failure = str(exc) if isinstance(exc, RattleSimError) else repr(exc)
        finally:
            self.wall_end = time.monotonic()
            self.control.close('the simulation failed' if self.failure else
                               'the node is shutting down')
            self.stop.request('the simulation failed' if self.failure else
                              'the simulation ended')

    def _loop(self) -> None:
        sim, pacer = self.sim, self.pacer
        pacer.reset(sim.t)
        if not self.paused:  # in lock-step nothing is published before a step or a reset
            self.on_chunk(None, [sim.t], None)  # the initial (static) state, at once
        while not self.stop.is_set():
            request = self.control.take(PARK_S if self.paused else 0.0)
            if request is not None:
                self._serve(request)
                continue
            if 0.0 < self.duration_s <= sim.t + 1e-12:
                self.log(f'reached duration_s = {self.duration_s:g} s')
                return
            if self.paused:
                self.take_inputs()  # counted now, applied from the next step on
                continue
            stamps, samples = self._next_stamps(pacer.real_time_factor)
            if not pacer.wait_for(stamps[-1], self.stop):
                return
            self.take_inputs()
            self._chunk(stamps, samples)

    def _chunk(self, stamps: list, samples) -> None:
        """Integrate to the last stamp and hand the chunk on."""
        t_end = stamps[-1]
        rows = self.sim.advance(t_end, out=self._rows_buffer(t_end))
        self.pacer.record(t_end)
        self.window.add(rows)
        self.on_chunk(rows, stamps, self._sample_index(rows, samples))
        if self.chunk_delay_s > 0.0:
            time.sleep(self.chunk_delay_s)

    def _serve(self, request) -> None:
        """Serve a control request on the loop's thread."""
        sim = self.sim
        if request.kind == PAUSE:
            self.paused = True
        elif request.kind == RESUME:
            if self.paused:
                self.paused = False
                self._repace({})  # no burst to make up for the pause
        elif request.kind == STEP:
            if not self.paused:
                self.control.serve(request, refused='the simulation is running: pause it '
                                                    'first (~/pause), or start it paused '
                                                    '(start_paused)')
                return
            self.take_inputs()  # what arrived before the step applies from its start
            remaining = request.periods
            while remaining > 0 and not self.stop.is_set() and not (
                    0.0 < self.duration_s <= sim.t + 1e-12):
                stamps, samples = self._next_stamps(0.0, limit=remaining)
                self._chunk(stamps, samples)
                remaining -= len(stamps)
        elif request.kind == RESET:
            self._simulated_before += sim.t
            self.resets += 1
            sim.reset()
            self.window.clear()
            self._repace({})
            self.on_reset()
            self.on_chunk(None, [sim.t], None)
        self.control.serve(request, t=sim.t)

    def _next_stamps(self, real_time_factor: float, limit: Union[int, None] = None) -> tuple:
        """Return the next chunk's publish stamps [s] and sample numbers, and count them.

        :param real_time_factor: the pace the chunk runs at (0: as fast as it goes)
        :param limit: the most periods the chunk may span

        On the sample grid a stamp is the time of its sample ``k``, ``k dt`` as the
        engines write it (so that the chunk to it holds it); between samples it is
        ``anchor + k P`` and has no sample number (None).
        """
        if self._pacing:
            pacing, self._pacing = self._pacing, {}
            self._repace(pacing)
        period, dt = self.pacer.period_s, self.sim.sample_dt
        key = (period, real_time_factor, dt)
        if key != self._grid_key:  # the grid of this pace, worked out once
            per_period = period / dt
            on_grid = abs(per_period - round(per_period)) <= 1e-9 * max(per_period, 1.0)
            self._grid = (periods_per_chunk(period, real_time_factor, dt, self.chunk_wall_s),
                          round(per_period) if on_grid else None)
            self._grid_key = key
        count, per_period = self._grid
        if limit is not None:
            count = min(count, limit)
        k = self._k
        if per_period is not None:
            first = round(self._anchor / dt)
            samples = [first + j * per_period for j in range(k + 1, k + count + 1)]
            stamps = [j * dt for j in samples]
        else:
            samples = None
            stamps = [self._anchor + j * period for j in range(k + 1, k + count + 1)]
        if self.duration_s > 0.0:
            end = self.duration_s + 1e-6 * dt  # a stamp on duration_s's grid time is its end
            if stamps[-1] > end:
                # the stamps before the end, or the end alone (which may fall between samples)
                keep = sum(1 for t in stamps if t < end)
                if keep:
                    stamps, samples = stamps[:keep], samples and samples[:keep]
                else:
                    stamps, samples = [self.duration_s], None
        self._k += len(stamps)
        return stamps, samples

    def _rows_buffer(self, t_end: float) -> np.ndarray:
        """Return a row buffer that holds the chunk to ``t_end`` (reused between chunks)."""
        need = self.sim.stepper.row_capacity(t_end)
        if self._buffer is None or len(self._buffer) < need:
            self._buffer = np.empty((2 * need, self.sim.stepper.layout.width))
        return self._buffer

    def _sample_index(self, rows: np.ndarray, samples) -> Union[list, None]:
        """Return the index of the row of each sample number, or None (no sample numbers)."""
        if samples is None or not len(rows):
            return None
        first = round(float(rows[0, 0]) / self.sim.sample_dt)
        index = [k - first for k in samples]
        return index if index[0] >= 0 and index[-1] < len(rows) else None

    def summary(self) -> str:
        """Return a one-line account of the run so far."""
        wall = (self.wall_end or time.monotonic()) - self.wall_start
        t, pacer = self._simulated_before + self.sim.t, self.pacer
        median, p99 = pacer.lateness()
        paced = '' if math.isnan(median) else (
            f', chunk lateness median {1e3 * median:.3f} ms, p99 {1e3 * p99:.3f} ms, late '
            f'chunks {100.0 * pacer.late / max(pacer.ticks, 1):.2f} %, fell behind '
            f'{pacer.drops} times ({pacer.dropped_s:.3f} s)')
        runs = f' in {self.resets + 1} runs' if self.resets else ''
        return (f'simulated {t:.3f} s{runs} in {wall:.3f} s wall (real-time factor '
                f'{t / wall if wall > 0 else 0.0:.3f}), missed deadlines {pacer.missed}' + paced)
