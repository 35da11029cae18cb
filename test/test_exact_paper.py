"""The exact engine against the smoothed model (DOPRI5) on every cell of the paper's tables.

The references are DOPRI5 runs of the paper's smoothed laws (sigma_c = 1e3, sigma_g =
1e10): at rtol 1e-9 for the P-P of each no-impact cell and the impact type of every
cell, and at rtol 1e-6 .. 1e-9 for the spread of a rattling cell's mean P-P.  The suite
runs 2 s per quiet cell and 5 s per rattling one (the smoothed and the exact static points
differ by less than a smoothing width, and both runs start at rest); ``rattle-sim bench``
makes the same comparison over 10 s.
"""

import math

import numpy as np
import pytest

from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.engines import EngineOptions, make_stepper
from rattle_sim.solve.trace import Impact, TraceSpec, window_metrics
from rattle_sim.tools.reproduce import paper_cells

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
