"""The exact engine against the smoothed model (DOPRI5) on every cell of the paper's tables.

The references are DOPRI5 runs of the paper's smoothed laws (sigma_c = 1e3, sigma_g =
1e10): at rtol 1e-9 for the P-P of each no-impact cell and the impact type of every
cell, and at rtol 1e-6 .. 1e-9 for the spread of a rattling cell's mean P-P (and once
with sigma_c ten times the paper's, for the share of the smoothing in the gap).  The suite
runs 2 s per quiet cell and 5 s per rattling one (the smoothed and the exact static points
differ by less than a smoothing width, and both runs start at rest); ``rattle-sim bench``
makes the same comparison over 10 s.
"""

import math

import numpy as np
import pytest

from rattle_sim.model.scenario import build_scenario
from rattle_sim.paper.tables import paper_cells
from rattle_sim.solve.engines import EngineOptions, make_stepper
from rattle_sim.solve.trace import Impact, TraceSpec, window_metrics

DURATION_S = 2.0
RATTLING_DURATION_S = 5.0
CYCLES = 20
#: Windows at the end of a rattling run whose P-P statistics are compared.
LAST_WINDOWS = 10
SPREAD_RTOLS = (1e-6, 1e-7, 1e-8, 1e-9)

CELLS = [(c.preset, c.condition, c.rpm) for c in paper_cells()]

#: The cells that rattle (Tables 4 and 6; clutch B in coast as the model has it).
RATTLING = [c for c in CELLS if c in {('clutch_a', 'wot', 1800.0), ('clutch_a', 'coast', 3000.0),
                                      ('clutch_b', 'coast', 3000.0)}]


def _windows(engine: str, cell: tuple, rtol: float = 1e-6,
             duration_s: float = DURATION_S) -> list:
    """Return the metrics of every 20-cycle window of a run of ``engine``."""
    scenario = build_scenario(*cell)
    stepper = make_stepper(engine, scenario, EngineOptions(rtol=rtol))
    spec = TraceSpec.from_driveline(scenario.driveline)
    window = CYCLES / scenario.firing_hz
    return [window_metrics(stepper.advance(k * window), spec, scenario.firing_hz)
            for k in range(1, int(math.floor(duration_s / window + 1e-9)) + 1)]


@pytest.fixture(scope='module')
def runs() -> dict:
    """Return the runs, by cell and engine, computed once for the module."""
    return {}


def _run(runs: dict, cell: tuple, engine: str, rtol: float = 1e-6) -> list:
    key = (cell, engine, rtol if engine == 'dopri5' else None)
    if key not in runs:
        duration = RATTLING_DURATION_S if cell in RATTLING else DURATION_S
        runs[key] = _windows(engine, cell, rtol, duration)
    return runs[key]


@pytest.mark.slow
@pytest.mark.parametrize('cell', CELLS, ids=lambda c: f'{c[0]}-{c[1]}-{c[2]:.0f}')
def test_impact_type_is_dopri5s_and_quiet_pp_within_1_percent(runs: dict,
                                                              cell: tuple) -> None:
    """Every cell: the same impact type; a no-impact cell: P-P within 1 % (last window)."""
    exact = _run(runs, cell, 'exact')[-1]
    reference = _run(runs, cell, 'dopri5', 1e-9)[-1]
    assert exact.impact == reference.impact
    if reference.impact == Impact.NONE:
        for gear in ('engaged', 'unloaded'):
            got = getattr(exact, gear).pp_acceleration_m_s2
            want = getattr(reference, gear).pp_acceleration_m_s2
            assert got == pytest.approx(want, rel=0.01), gear


@pytest.mark.slow
@pytest.mark.parametrize('cell', RATTLING, ids=lambda c: f'{c[0]}-{c[1]}-{c[2]:.0f}')
def test_rattling_mean_pp_lies_within_dopri5s_own_spread_over_tolerances(runs: dict,
                                                                         cell: tuple) -> None:
    """Rattle is chaotic: its mean P-P is compared with DOPRI5's across rtol 1e-6 .. 1e-9.

    DOPRI5's spread is the hull of each tolerance's mean +- 2 standard errors over the
    last windows; the exact engine's mean over the same windows must lie within it.
    """
    exact = _run(runs, cell, 'exact')[-LAST_WINDOWS:]
    assert all(w.impact != Impact.NONE for w in exact)
    for gear in ('engaged', 'unloaded'):
        lo, hi = math.inf, -math.inf
        for rtol in SPREAD_RTOLS:
            values = [getattr(w, gear).pp_acceleration_m_s2
                      for w in _run(runs, cell, 'dopri5', rtol)[-LAST_WINDOWS:]]
            mean = float(np.mean(values))
            error = float(np.std(values, ddof=1)) / math.sqrt(len(values))
            lo, hi = min(lo, mean - 2.0 * error), max(hi, mean + 2.0 * error)
        mean = float(np.mean([getattr(w, gear).pp_acceleration_m_s2 for w in exact]))
        assert lo <= mean <= hi, f'{gear}: {mean:.0f} not in [{lo:.0f}, {hi:.0f}]'


@pytest.mark.slow
@pytest.mark.parametrize('cell', RATTLING, ids=lambda c: f'{c[0]}-{c[1]}-{c[2]:.0f}')
def test_the_rattling_gap_to_dopri5_is_the_clutch_smoothing(runs: dict, cell: tuple) -> None:
    """With sigma_c ten times the paper's, DOPRI5's mean P-P closes on the exact engine's.

    The exact engine integrates the limit sigma -> infinity; the smoothed model tends to it
    as sigma_c grows (the tanh friction's viscous band 1/sigma_c narrows).  Over the same
    windows, each gear pair's gap to DOPRI5 at 10 sigma_c (rtol 1e-8) is at most a quarter
    of the gap at the paper's sigma_c (or 1e-4 of the mean).  A defect of the exact engine's
    own would keep a gap as sigma_c grows.
    """
    from rattle_sim.bench.engines import sharper_clutch
    scenario = sharper_clutch(build_scenario(*cell), 10.0)
    stepper = make_stepper('dopri5', scenario, EngineOptions(rtol=1e-8))
    spec = TraceSpec.from_driveline(scenario.driveline)
    window = CYCLES / scenario.firing_hz
    count = int(math.floor(RATTLING_DURATION_S / window + 1e-9))
    near = [window_metrics(stepper.advance(k * window), spec, scenario.firing_hz)
            for k in range(1, count + 1)][-LAST_WINDOWS:]
    exact = _run(runs, cell, 'exact')[-LAST_WINDOWS:]
    paper = _run(runs, cell, 'dopri5', 1e-8)[-LAST_WINDOWS:]
    for gear in ('engaged', 'unloaded'):
        mean_exact, mean_near, mean_paper = (
            float(np.mean([getattr(w, gear).pp_acceleration_m_s2 for w in windows]))
            for windows in (exact, near, paper))
        gap, gap_paper = abs(mean_near - mean_exact), abs(mean_paper - mean_exact)
        assert gap <= max(0.25 * gap_paper, 1e-4 * mean_exact), (
            f'{gear}: gap {gap:.3g} at 10 sigma_c, {gap_paper:.3g} at the paper sigma_c')
