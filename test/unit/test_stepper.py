"""The stepper base: both engines keep one output grid, one row count and one time."""

import math

import numpy as np
import pytest

from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.dopri import DopriStepper
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.exact import ExactStepper
from rattle_sim.solve.stepper import Stepper

#: A coarse output grid keeps the runs short.
RATE_HZ = 10_000.0
DT = 1.0 / RATE_HZ

ENGINES = [ExactStepper, DopriStepper]


@pytest.fixture(scope='module')
def scenario():
    return build_scenario('clutch_c', 'wot', 1800.0)


def _edges(k: int) -> list:
    """Return end times at the edges of sample ``k``: on it, a float below and above."""
    on = k * DT
    return [on, math.nextafter(on, -math.inf), math.nextafter(on, math.inf),
            on - 1e-10 * DT, on + 1e-10 * DT, on + 0.5 * DT]


def test_the_last_sample_is_the_engines_own_test_of_a_sample_time() -> None:
    """last_sample(t) is the largest k with k * dt <= t, also where t / dt rounds wrong."""
    stepper = Stepper.__new__(Stepper)
    stepper.sample_dt = 0.1
    for t_end in (0.3, 0.7, 2.9, 3.0, 1e-9, 0.0):
        k = stepper.last_sample(t_end)
        assert k * 0.1 <= t_end < (k + 1) * 0.1
    assert stepper.last_sample(0.3) == 2            # 3 * 0.1 = 0.30000000000000004 > 0.3
    assert stepper.last_sample(3 * 0.1) == 3
    assert stepper.last_sample(-1e-3) == -1


@pytest.mark.parametrize('engine', ENGINES)
def test_row_capacity_is_the_rows_advance_returns_at_the_edges_of_a_sample(
        engine, scenario) -> None:
    """Each advance returns the samples due up to t_end, in order: row_capacity of them.

    From a time between samples, the end times sit on a sample time, a float below and
    above it, and within the exact engine's snap to its grid (1e-9 of a step) on either
    side; then once more on from there.
    """
    for k in (3, 12, 41):
        for t_end in _edges(k):
            stepper = engine(scenario, EngineOptions(sample_rate_hz=RATE_HZ))
            stepper.advance((k - 1.5) * DT)
            for end in (t_end, t_end + 2.5 * DT):
                first = stepper.k_next
                due = stepper.last_sample(end) - first + 1
                assert stepper.row_capacity(end) == max(due, 1)
                rows = stepper.advance(end)
                indices = np.rint(rows[:, 0] / DT).astype(int).tolist()
                assert indices == list(range(first, first + due)), (k, end)
                assert np.all(rows[:, 0] <= end)
                assert stepper.k_next == first + due and stepper.t == end


@pytest.mark.parametrize('engine', ENGINES)
def test_a_sample_just_after_an_unrecorded_stretch_is_the_next_row(engine, scenario) -> None:
    """advance(record=False) to a hair before a sample time leaves that sample to come next.

    The exact engine's state then sits on the grid time past t_end (within its snap):
    the sample there is the first row of the next advance, not lost.
    """
    stepper = engine(scenario, EngineOptions(sample_rate_hz=RATE_HZ))
    t_end = 25 * DT - 1e-11 * DT
    assert stepper.advance(t_end, record=False).shape == (0, stepper.layout.width)
    assert stepper.k_next == 25 and stepper.t == t_end
    rows = stepper.advance(30 * DT)
    assert np.rint(rows[:, 0] / DT).astype(int).tolist() == [25, 26, 27, 28, 29, 30]


@pytest.mark.parametrize('engine', ENGINES)
def test_both_engines_keep_their_counters_in_the_base(engine, scenario) -> None:
    """The base's counters() names each entry of counts; the engines count their work."""
    stepper = engine(scenario, EngineOptions(sample_rate_hz=RATE_HZ))
    assert isinstance(stepper, Stepper) and len(stepper.counts) == len(engine.COUNTERS)
    stepper.advance(0.01)
    counters = stepper.counters()
    key = 'steps' if engine is ExactStepper else 'nstep'
    assert counters[key] == int(stepper.counts[engine.COUNTERS.index(key)]) > 0
