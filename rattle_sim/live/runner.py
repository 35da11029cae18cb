"""The integration loop of a live simulation: paced chunks on a thread of their own.

A :class:`LiveRunner` advances a :class:`~rattle_sim.live.simulation.LiveSimulation`
one chunk (one publish period of simulated time) at a time, each when the
:class:`~rattle_sim.live.pacing.Pacer` says it is due, hands every chunk's
sample rows to the diagnostics window and to a callback (the node publishes
there), and stops on a stop request, at ``duration_s`` or on a failure.  It
always ends by requesting a stop itself, so that whoever waits for the stop
request (the node's main thread) learns that the simulation ended.
"""

import math
import sys
import threading
import time
from typing import Callable, Union

import numpy as np

from rattle_sim.errors import RattleSimError
from rattle_sim.live.pacing import Pacer
from rattle_sim.live.simulation import LiveSimulation
from rattle_sim.live.window import CycleWindow

__all__ = ['JOIN_TIMEOUT_S', 'LiveRunner', 'SWITCH_INTERVAL_S']

#: Python's thread switch interval while a runner runs [s]: the default 5 ms would let
#: another thread (the executor, the recorder's feeder) hold the GIL for several 1 ms chunks.
SWITCH_INTERVAL_S = 2e-4

#: Default longest wait for the loop to end [s].
JOIN_TIMEOUT_S = 10.0


class LiveRunner:
    """Run a live simulation in soft real time on a thread of its own.

    :param sim: the live simulation
    :param pacer: its pacing against the wall clock (its period is the chunk length)
    :param window: the diagnostics window that every chunk is added to
    :param on_chunk: called with each chunk's sample rows after the chunk (and once
        with None for the initial state, before the first chunk)
    :param stop: the stop request (``is_set()``, ``wait(timeout)``, ``request(reason)``)
    :param duration_s: simulated time after which the loop ends [s]; 0 runs until stopped
    :param log: called with a line of information (the first state, the duration reached)
    :param chunk_delay_s: extra wall time slept after every chunk [s] (tests: a slow loop)
    """

    def __init__(self, sim: LiveSimulation, pacer: Pacer, window: CycleWindow, *,
                 on_chunk: Callable[[Union[np.ndarray, None]], None], stop,
                 duration_s: float = 0.0, log: Callable[[str], None] = lambda line: None,
                 chunk_delay_s: float = 0.0) -> None:
        self.sim, self.pacer, self.window = sim, pacer, window
        self.on_chunk, self.stop, self.log = on_chunk, stop, log
        self.duration_s = float(duration_s)
        self.chunk_delay_s = float(chunk_delay_s)
        #: Why the loop failed (one line), or None.
        self.failure: Union[str, None] = None
        self.wall_start = time.monotonic()
        self.wall_end: Union[float, None] = None
        self._thread = threading.Thread(target=self._run, name='rattle_sim_integrator',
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
        if (real_time_factor, publish_rate_hz, max_catch_up_s) != (None, None, None):
            self.pacer.reset(self.sim.t, real_time_factor=real_time_factor,
                             period_s=None if publish_rate_hz is None else 1.0 / publish_rate_hz,
                             max_catch_up_s=max_catch_up_s)

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # an integration failure, or one of the callback
            self.failure = str(exc) if isinstance(exc, RattleSimError) else repr(exc)
        finally:
            self.wall_end = time.monotonic()
            self.stop.request('the simulation failed' if self.failure else
                              'the simulation ended')

    def _loop(self) -> None:
        sim, pacer = self.sim, self.pacer
        pacer.reset(sim.t)
        self.on_chunk(None)  # the initial (static) state, at once
        while not self.stop.is_set():
            if 0.0 < self.duration_s <= sim.t + 1e-12:
                self.log(f'reached duration_s = {self.duration_s:g} s')
                return
            t_next = sim.t + pacer.period_s
            if self.duration_s > 0.0:
                t_next = min(t_next, self.duration_s)
            if not pacer.wait_for(t_next, self.stop):
                return
            rows = sim.advance(t_next)
            pacer.record(sim.t)
            self.window.add(rows)
            self.on_chunk(rows)
            if self.chunk_delay_s > 0.0:
                time.sleep(self.chunk_delay_s)

    def summary(self) -> str:
        """Return a one-line account of the run so far."""
        wall = (self.wall_end or time.monotonic()) - self.wall_start
        t = self.sim.t
        median, p99 = self.pacer.lateness()
        lateness = '' if math.isnan(median) else \
            f', chunk lateness median {1e3 * median:.3f} ms, p99 {1e3 * p99:.3f} ms'
        return (f'simulated {t:.3f} s in {wall:.3f} s wall (real-time factor '
                f'{t / wall if wall > 0 else 0.0:.3f}), missed deadlines {self.pacer.missed}'
                + lateness)
