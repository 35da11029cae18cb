"""ROS-free tests of the live layer: LiveSimulation, Pacer, CycleWindow and LiveRunner."""

import math
import threading
import time

import numpy as np
import pytest

from rattle_sim.errors import ControlError, ParameterError
from rattle_sim.live.pacing import injected_delays, Pacer, process_age_s, TEST_DELAYS_ENV
from rattle_sim.live.runner import CHUNK_WALL_S, LiveRunner, periods_per_chunk
from rattle_sim.live.simulation import LiveSimulation
from rattle_sim.live.window import CycleWindow
from rattle_sim.ros.parameters import NodeParameters
from rattle_sim.ros.shutdown import StopRequest
from rattle_sim.solve.engines import DEFAULT_ENGINE
from rattle_sim.solve.trace import TraceSpec


class FakeClock:
    """A wall clock that moves only when told to (or when a FakeStop waits)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class FakeStop:
    """A stop event whose wait() advances the fake clock instead of sleeping."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.waits = []

    def is_set(self) -> bool:
        return False

    def wait(self, timeout: float) -> bool:
        self.waits.append(timeout)
        self.clock.now += timeout
        return False


@pytest.fixture(scope='module')
def live() -> LiveSimulation:
    """Return a clutch_c live simulation (shared: tests only read it or reset its inputs)."""
    return LiveSimulation('clutch_c', rpm=1800.0, throttle=1.0)


# Pacer ---------------------------------------------------------------------------------------

def _paced(period: float = 1e-3, rtf: float = 1.0, limit: float = 0.25):
    clock = FakeClock()
    stop = FakeStop(clock)
    pacer = Pacer(period, rtf, max_catch_up_s=limit, clock=clock, sleep=stop.wait)
    pacer.reset(0.0)
    return pacer, clock, stop


def test_ticks_on_time_wait_for_their_due_time_and_are_never_late():
    pacer, clock, stop = _paced()
    start = clock.now
    for k in range(1, 11):
        clock.now += 2e-4  # the chunk's work
        assert pacer.wait_for(k * 1e-3, stop)
        assert clock.now == pytest.approx(start + k * 1e-3)
    assert stop.waits == pytest.approx([8e-4] * 10)
    assert pacer.missed == 0 and pacer.drops == 0
    assert pacer.lateness() == (0.0, 0.0)


def test_a_short_stall_is_caught_up_without_drift():
    """A 0.1 s stall (below max_catch_up_s) is caught up: the schedule stays anchored."""
    pacer, clock, stop = _paced(limit=0.25)
    start = clock.now
    for k in range(1, 11):
        pacer.wait_for(k * 1e-3, stop)
    clock.now += 0.1  # a stall after tick 10
    waited_before = len(stop.waits)
    k = 11
    while pacer.wait_for(k * 1e-3, stop) and len(stop.waits) == waited_before:
        k += 1
    # Ticks 11 .. 110 were due before the end of the stall (1000.010 + 0.1): they ran back to
    # back; those more than a period late (11 .. 108, give or take rounding) are missed.
    assert k == pytest.approx(111, abs=1)
    assert 97 <= pacer.missed <= 99
    assert pacer.drops == 0 and pacer.dropped_s == 0.0
    assert clock.now == pytest.approx(start + k * 1e-3)  # back on the original schedule


def test_a_long_stall_drops_behind_instead_of_bursting():
    """A 1 s stall (beyond max_catch_up_s) re-anchors the schedule: no run of late ticks."""
    pacer, clock, stop = _paced(limit=0.25)
    for k in range(1, 11):
        pacer.wait_for(k * 1e-3, stop)
    clock.now += 1.0
    pacer.wait_for(11e-3, stop)
    assert pacer.drops == 1
    assert pacer.dropped_s == pytest.approx(1.0 - 1e-3)
    assert pacer.missed == 1
    before = clock.now
    for k in range(12, 22):  # every later tick waits its full period again
        pacer.wait_for(k * 1e-3, stop)
    assert stop.waits[-10:] == pytest.approx([1e-3] * 10)
    assert clock.now == pytest.approx(before + 10e-3)
    assert pacer.missed == 1


def test_max_catch_up_zero_never_catches_up():
    pacer, clock, stop = _paced(limit=0.0)
    pacer.wait_for(1e-3, stop)
    clock.now += 5e-4 + 1e-3  # tick 2 starts half a period late
    pacer.wait_for(2e-3, stop)
    assert pacer.drops == 1 and pacer.dropped_s == pytest.approx(5e-4)


def test_lateness_median_and_99th_percentile():
    """99 ticks on time and one 0.2 s late: median 0, p99 0.002 s (linear interpolation)."""
    pacer, clock, stop = _paced(limit=1.0)
    for k in range(1, 100):
        pacer.wait_for(k * 1e-3, stop)
    clock.now += 0.2 + 1e-3
    pacer.wait_for(100e-3, stop)
    median, p99 = pacer.lateness()
    assert median == 0.0
    # sorted lateness: 99 zeros then 0.2; rank 0.99 * 99 = 98.01 -> 0.01 * 0.2
    assert p99 == pytest.approx(0.002)


def test_running_free_never_waits_and_has_no_lateness():
    pacer, clock, stop = _paced(rtf=0.0)
    for k in range(1, 100):
        assert pacer.wait_for(k * 1e-3, stop)
    assert stop.waits == [] and pacer.missed == 0
    assert all(math.isnan(v) for v in pacer.lateness())


def test_half_real_time_spaces_ticks_twice_the_period_apart():
    pacer, clock, stop = _paced(rtf=0.5)
    start = clock.now
    for k in range(1, 6):
        pacer.wait_for(k * 1e-3, stop)
    assert clock.now == pytest.approx(start + 10e-3)


def test_achieved_factor_from_recorded_progress():
    clock = FakeClock()
    pacer = Pacer(1e-3, 1.0, clock=clock)
    for k in range(11):
        pacer.record(k * 0.05)
        clock.now += 0.1  # 0.05 s simulated per 0.1 s wall
    assert pacer.achieved_factor() == pytest.approx(0.5)


def test_a_set_stop_ends_the_wait():
    pacer = Pacer(1.0, 1.0)
    pacer.reset(0.0)
    stop = threading.Event()
    stop.set()
    assert not pacer.wait_for(10.0, stop)  # returns at once instead of sleeping 10 s


def test_injected_delays_parse_only_well_formed_entries():
    env = {TEST_DELAYS_ENV: 'chunk=0.002, shutdown=1.5,bad=x,neg=-1,nan=nan'}
    assert injected_delays(env) == {'chunk': 0.002, 'shutdown': 1.5}
    assert injected_delays({}) == {}


def test_process_age_is_positive():
    age = process_age_s()
    assert math.isnan(age) or age > 0.0


# LiveSimulation --------------------------------------------------------------------------------

def test_bad_inputs_are_refused_and_leave_the_inputs_unchanged(live):
    live.set_throttle(0.4)
    for bad in (float('nan'), float('inf'), -0.1, 1.01):
        with pytest.raises(ParameterError):
            live.set_throttle(bad)
    assert live.inputs.throttle == 0.4
    with pytest.raises(ParameterError):
        live.set_engine_speed(float('nan'))
    live.set_throttle(1.0)


def test_engine_speed_outside_the_tables_is_clamped(live):
    assert live.set_engine_speed(5000.0) is True
    assert live.inputs.rpm == 3000.0
    assert live.set_engine_speed(2400.0) is False
    assert live.firing_hz == pytest.approx(80.0)  # 4 cylinders, 4 strokes: 2 firings per rev
    live.set_engine_speed(1800.0)


def test_half_throttle_blends_the_wot_and_coast_phasors(live):
    wot, coast = live.engine.wot_profile(1800.0), live.engine.coast_profile(1800.0)
    live.throttle = 0.5
    mixed = live.profile()
    live.throttle = 1.0
    assert mixed.mean == pytest.approx(0.5 * (wot.mean + coast.mean))
    for i in range(min(wot.n_harmonics, coast.n_harmonics)):
        expected = 0.5 * (wot.phasors[i] + coast.phasors[i])
        assert abs(mixed.phasors[i] - expected) < 1e-9 * max(1.0, abs(expected))


def test_a_throttle_ramp_moves_at_one_over_ramp_s():
    sim = LiveSimulation('clutch_c', throttle=1.0, ramp_s=2.0)
    sim.set_throttle(0.0)
    sim.advance(0.01)
    assert sim.throttle == pytest.approx(1.0 - 0.01 / 2.0)
    sim.advance(0.02)
    assert sim.throttle == pytest.approx(1.0 - 0.02 / 2.0)
    assert sim.condition == 'mixed'


def test_outputs_are_the_static_state_then_the_last_samples():
    sim = LiveSimulation('clutch_c')
    position, velocity, effort, accel = sim.outputs(None)
    np.testing.assert_array_equal(effort, [sim.scenario.static_forces])
    np.testing.assert_array_equal(accel, [[0.0, 0.0]])
    rows = sim.advance(2e-3)
    layout = sim.stepper.layout
    position, velocity, effort, accel = sim.outputs(rows)
    assert rows[-1, 0] == pytest.approx(2e-3)
    np.testing.assert_array_equal(position, [rows[-1, 1:1 + layout.n]])
    np.testing.assert_array_equal(effort, [[rows[-1, layout.column(n, 'force')]
                                            for n in layout.names]])
    assert accel[0, 1] == rows[-1, layout.column('unloaded_mesh', 'accel')]


def test_a_tip_out_reverses_the_mean_clutch_torque():
    """WOT drives the clutch forward; after a tip-out to coast its mean torque turns negative."""
    sim = LiveSimulation('clutch_a', rpm=3000.0, throttle=1.0)
    column = sim.stepper.layout.column('clutch_damper', 'force')
    wot = sim.advance(0.05)[:, column]
    sim.set_throttle(0.0)
    sim.advance(0.08)
    coast = sim.advance(0.13)[:, column]  # 5 firing cycles, from 3 cycles after the tip-out
    assert wot.mean() > 0.0 > coast.mean()
    assert sim.condition == 'coast'
    assert sim.lowest_firing_hz == pytest.approx(60.0)  # 1800 rpm


def test_headline_names_the_preset_engine_and_damping(live):
    line = live.headline()
    assert line.startswith('clutch_c at 1800 rpm') and f'engine {DEFAULT_ENGINE}' in line
    assert 'clutch_damper=' in line


# CycleWindow ---------------------------------------------------------------------------------

def _rows(spec: TraceSpec, t: np.ndarray, amplitude: np.ndarray, firing_hz: float) -> np.ndarray:
    """Rows whose engaged-mesh acceleration is amplitude * sin(2 pi f t), always in contact."""
    layout = spec.layout
    rows = np.zeros((len(t), layout.width))
    rows[:, 0] = t
    for role, hb in zip(('engaged_mesh', 'unloaded_mesh'), spec.half_backlash):
        rows[:, layout.role_column(role, 'delta')] = 2.0 * hb
    rows[:, layout.role_column('engaged_mesh', 'accel')] = \
        amplitude * np.sin(2.0 * np.pi * firing_hz * t + 0.3)
    return rows


def test_the_window_spans_the_last_cycles_and_follows_the_speed(live):
    spec = TraceSpec.from_driveline(live.scenario.driveline)
    f = 60.0
    window = CycleWindow(spec, 2, f / 2, sample_rate_hz=4000 * f / 10.0)  # 2 cycles at f / 2
    assert window.metrics(f) is None
    t = np.arange(1, 4001) * (10.0 / f) / 4000  # 10 cycles, 400 samples per cycle
    amplitude = np.where(t < 7.0 / f - 1e-9, 5.0, 1.0)  # the last 3 cycles: amplitude 1
    for chunk in np.array_split(np.arange(len(t)), 40):
        window.add(_rows(spec, t[chunk], amplitude[chunk], f))
    two = window.metrics(f)
    assert two.engaged.pp_acceleration_m_s2 == pytest.approx(2.0, rel=1e-3)
    dt = t[1] - t[0]
    assert two.end_s == pytest.approx(t[-1])
    assert two.start_s == pytest.approx(t[-1] - 2 / f, abs=1.01 * dt)  # 2 cycles, to a sample
    # At half the firing frequency the same two cycles last twice as long: 4 of the old ones,
    # which reach back into the amplitude-5 part.
    assert window.metrics(f / 2).engaged.pp_acceleration_m_s2 == pytest.approx(10.0, rel=1e-3)
    window.set_cycles(3)
    assert window.metrics(f).engaged.pp_acceleration_m_s2 == pytest.approx(2.0, rel=1e-3)
    window.set_cycles(4)
    assert window.metrics(f).engaged.pp_acceleration_m_s2 == pytest.approx(10.0, rel=1e-3)
    with pytest.raises(ParameterError):
        window.set_cycles(0)


# LiveRunner ----------------------------------------------------------------------------------

def _window(sim: LiveSimulation, cycles: int) -> CycleWindow:
    return CycleWindow(TraceSpec.from_driveline(sim.scenario.driveline), cycles, sim.firing_hz,
                       sample_rate_hz=1.0 / sim.sample_dt)


def _run(sim: LiveSimulation, pacer: Pacer, **kwargs) -> tuple:
    """Run a runner to its end; return it, its chunks and the stop request."""
    chunks, stop = [], StopRequest()
    runner = LiveRunner(sim, pacer, _window(sim, 1), stop=stop,
                        on_chunk=lambda rows, stamps, index: chunks.append(
                            (None if rows is None else rows.copy(), list(stamps), index)),
                        **kwargs)
    runner.start()
    assert stop.wait(60.0) and runner.join(10.0)
    return runner, chunks, stop


@pytest.mark.parametrize('period, rtf, wall, expected', [
    (1e-3, 1.0, 1e-3, 1), (1e-3, 0.5, 1e-3, 1), (1e-3, 10.0, 1e-3, 10), (1e-4, 1.0, 1e-3, 10),
    (1e-3, 0.0, 1e-3, 20), (1e-3, 1.0, 4e-3, 4), (1e-3, 0.5, 4e-3, 2), (1e-3, 0.1, 4e-3, 1),
    (1e-3, 0.0, 4e-3, 20), (2.5e-3, 1.0, 4e-3, 1),
    (1.0 / 300.0, 10.0, 1e-3, 1),  # 333.3 samples a period: each stamp needs the stepper's state
])
def test_a_chunk_spans_its_wall_time_of_periods_on_the_sample_grid(period, rtf, wall, expected):
    assert periods_per_chunk(period, rtf, 1e-5, wall) == expected


def test_the_default_chunk_is_the_loop_period_of_the_node():
    assert periods_per_chunk(1e-3, 1.0, 1e-5) == round(CHUNK_WALL_S / 1e-3)
    assert NodeParameters().loop_period_s == CHUNK_WALL_S


def test_the_runner_delivers_contiguous_chunks_and_every_stamp_up_to_the_duration():
    """Free-running chunks of 20 periods: every 1 ms stamp once, its row the sample there."""
    sim = LiveSimulation('clutch_c')
    lines = []
    runner, chunks, stop = _run(sim, Pacer(1e-3, 0.0), duration_s=0.0305, log=lines.append)
    assert chunks[0][0] is None and list(chunks[0][1]) == [0.0] and chunks[0][2] is None
    stamps = np.concatenate([s for _, s, _ in chunks[1:]])  # lists of floats
    np.testing.assert_allclose(stamps, np.append(np.arange(1, 31) * 1e-3, 0.0305), atol=1e-15)
    assert [len(s) for _, s, _ in chunks[1:]] == [20, 10, 1]  # 30.5 ms: a chunk of its own
    for rows, stamps, index in chunks[1:-1]:
        np.testing.assert_allclose(rows[index, 0], stamps, rtol=0, atol=1e-12)
    assert chunks[-1][2] is None  # 30.5 ms lies between two samples
    t = np.concatenate([rows[:, 0] for rows, _, _ in chunks[1:]])
    assert np.allclose(np.diff(t), 1e-5) and t[-1] <= 0.0305
    assert runner.failure is None and stop.reason == 'the simulation ended'
    assert lines == ['reached duration_s = 0.0305 s']
    assert runner.summary().startswith('simulated 0.030 s in ')  # 0.0305 s, to 3 places
    assert runner.window.metrics(sim.firing_hz).end_s == pytest.approx(t[-1])


@pytest.mark.parametrize('chunk_s', [1e-3, 2e-2])
def test_the_published_sample_at_a_chunk_end_is_the_stepper_state_there(chunk_s):
    """The exact engine's sample row at a stamp is its state there, bit for bit."""
    sim = LiveSimulation('clutch_a')
    for k in range(1, 11):
        rows = sim.advance(k * round(chunk_s * 1e5) * 1e-5)
        sampled = sim.outputs(rows, np.array([len(rows) - 1]))
        for from_row, from_state in zip(sampled, sim.outputs(rows)):
            np.testing.assert_array_equal(from_row, from_state)


def test_a_failure_on_the_thread_stops_the_runner_with_its_reason():
    sim = LiveSimulation('clutch_c')
    stop, calls = StopRequest(), []

    def on_chunk(rows, stamps, index):
        calls.append(rows)
        if len(calls) == 3:
            raise RuntimeError('publisher gone')
    runner = LiveRunner(sim, Pacer(1e-3, 0.0), _window(sim, 1), on_chunk=on_chunk, stop=stop)
    runner.start()
    assert stop.wait(60.0) and runner.join(10.0)
    assert runner.failure == "RuntimeError('publisher gone')"
    assert stop.reason == 'the simulation failed'


def test_inputs_are_taken_before_each_chunk():
    sim = LiveSimulation('clutch_c')
    taken = []
    _run(sim, Pacer(1e-3, 0.0), duration_s=0.06, take_inputs=lambda: taken.append(sim.t))
    assert taken == pytest.approx([0.0, 0.02, 0.04])  # 0.05 s is the end of the third


def test_configure_applies_run_time_settings():
    sim = LiveSimulation('clutch_c')
    pacer = Pacer(1e-3, 1.0)
    window = _window(sim, 20)
    runner = LiveRunner(sim, pacer, window, on_chunk=lambda *chunk: None, stop=StopRequest())
    runner.configure(throttle=0.25, engine_rpm=2400, throttle_ramp_s=3.0,
                     diagnostics_window_cycles=5, duration_s=2.0, real_time_factor=0.5,
                     publish_rate_hz=500.0, max_catch_up_s=0.1)
    assert (sim.inputs.throttle, sim.inputs.rpm, sim.ramp_s) == (0.25, 2400.0, 3.0)
    assert (window.cycles, runner.duration_s) == (5, 2.0)
    assert (pacer.real_time_factor, pacer.period_s, pacer.max_catch_up_s) == (0.5, 2e-3, 0.1)
    runner.configure(real_time_factor=2.0)
    assert (pacer.real_time_factor, pacer.period_s) == (2.0, 2e-3)
    with pytest.raises(ParameterError):
        runner.configure(throttle=float('nan'))


# Control: pause, resume, step, reset -------------------------------------------------------

def _controlled(sim: LiveSimulation, **kwargs):
    chunks, stop = [], StopRequest()
    runner = LiveRunner(sim, Pacer(1e-3, 1.0), _window(sim, 1), stop=stop,
                        on_chunk=lambda rows, stamps, index: chunks.append(
                            (None if rows is None else rows.copy(), list(stamps), index)),
                        **kwargs)
    runner.start()
    return runner, chunks, stop


def _published(chunks) -> list:
    """Return (stamp, the sample row there) of every published set after the initial state."""
    return [(t, rows[i].tobytes()) for rows, stamps, index in chunks if rows is not None
            for t, i in zip(stamps, index)]


def test_a_paused_simulation_advances_only_by_its_steps_and_publishes_every_period():
    sim = LiveSimulation('clutch_c')
    runner, chunks, stop = _controlled(sim, paused=True)
    try:
        assert runner.step(3) == pytest.approx(3e-3)
        time.sleep(0.05)
        assert sim.t == pytest.approx(3e-3)  # nothing more while paused
        assert runner.step(45) == pytest.approx(48e-3)
        stamps = [t for t, _ in _published(chunks)]
        np.testing.assert_allclose(stamps, np.arange(1, 49) * 1e-3, atol=1e-15)
    finally:
        stop.request('test')
        runner.join()


def test_two_runs_of_the_same_steps_and_inputs_publish_the_same_bits():
    """Lock-step: the outputs depend on the inputs and the steps only (a rattling cell)."""
    runs = []
    for _ in range(2):
        sim = LiveSimulation('clutch_a', rpm=1800.0)
        runner, chunks, stop = _controlled(sim, paused=True)
        try:
            runner.step(7)
            sim.set_throttle(0.0)  # an input between two steps
            runner.step(60)
            runner.step(1)
        finally:
            stop.request('test')
            runner.join()
        runs.append(_published(chunks))
    assert len(runs[0]) == 68 and runs[0] == runs[1]


def test_a_step_while_running_is_refused_with_a_reason():
    sim = LiveSimulation('clutch_c')
    runner, _, stop = _controlled(sim)
    try:
        with pytest.raises(ControlError, match='pause it first'):
            runner.step(1)
        t = runner.pause()
        time.sleep(0.05)
        assert sim.t == t  # paused where it said
        assert runner.step(2) == pytest.approx(t + 2e-3)
        assert runner.resume() == pytest.approx(t + 2e-3)
        deadline = time.monotonic() + 10.0
        while sim.t < t + 0.05 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sim.t >= t + 0.05  # running again, in real time
    finally:
        stop.request('test')
        runner.join()


def test_a_reset_starts_again_at_zero_from_the_static_point_of_the_current_inputs():
    sim = LiveSimulation('clutch_a', rpm=3000.0)
    resets = []
    runner, chunks, stop = _controlled(sim, paused=True, on_reset=lambda: resets.append(sim.t))
    try:
        runner.step(30)
        sim.set_throttle(0.0)
        assert runner.reset() == 0.0 and resets == [0.0]
        rows, stamps, index = chunks[-1]
        assert rows is None and stamps == [0.0]  # the initial state, published again
        coast = LiveSimulation('clutch_a', rpm=3000.0, throttle=0.0)
        np.testing.assert_allclose(sim.stepper.y, coast.stepper.y, rtol=1e-12, atol=1e-15)
        runner.step(5)
        first = [rows for rows, _, _ in chunks if rows is not None][-1]
        assert first[0, 0] == 0.0 and first[-1, 0] == pytest.approx(5e-3)  # from t = 0 again
        n = len(sim.stepper.layout.names)
        np.testing.assert_allclose(first[0, 1:1 + n], coast.stepper.y[:n], rtol=1e-12)
    finally:
        stop.request('test')
        runner.join()


def test_a_request_to_an_ended_runner_is_refused():
    sim = LiveSimulation('clutch_c')
    runner, _, stop = _controlled(sim, paused=True)
    stop.request('test')
    runner.join()
    with pytest.raises(ControlError, match='shutting down'):
        runner.step(1)
