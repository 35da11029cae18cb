"""The steady state that ``reproduce`` reports is the one a long run reaches (issue 8).

The slow transients of these drivelines (the drive-shaft mode near 7 Hz, whose modal
damping is below 1 %, and the creep of the damper's mean deflection inside its hysteresis
band) pass a comparison of two adjacent windows long before they have died out.  The
reference here is independent of the detector: the same model run for a fixed 20 s,
whose last 20 firing cycles are past every transient (10 s to 20 s moves them < 0.2 %).
"""

import pytest

from rattle_sim.model.scenario import build_scenario
from rattle_sim.paper.tables import paper_cells, run_cell
from rattle_sim.solve.simulate import simulate

#: Quiet cells with the slowest approach to their steady state (clutch A WOT 3000 still
#: carried 5 % of transient when the adjacent-window detector stopped it at 0.6 s).
CELLS = [('clutch_a', 'wot', 3000.0), ('clutch_c', 'coast', 3000.0), ('dmf', 'coast', 3000.0)]


@pytest.mark.slow
@pytest.mark.parametrize('preset,condition,rpm', CELLS)
def test_reproduce_pp_of_a_quiet_cell_is_within_1_percent_of_a_20_s_run(
        preset: str, condition: str, rpm: float) -> None:
    """P-P of both gear pairs from ``reproduce`` lie within 1 % of a 20-s run's last window."""
    cell = next(c for c in paper_cells() if (c.preset, c.condition, c.rpm) ==
                (preset, condition, rpm))
    reference = simulate(build_scenario(preset, condition, rpm), duration_s=20.0)
    # the simulation's detector, and the default (auto: the orbit by shooting, accepted)
    for method, kind in (('simulate', 'quiet'), ('auto', 'periodic')):
        simulated = run_cell(cell, method=method)['simulated']
        assert simulated['converged'] and simulated['steady_state']['kind'] == kind, method
        assert simulated['steady_state']['method'] == ('simulate' if kind == 'quiet'
                                                       else 'shooting')
        assert simulated['impact'] == 'no-impact'
        for gear in ('engaged', 'unloaded'):
            got = simulated[gear]['pp_acceleration_m_s2']
            expected = getattr(reference, gear).pp_acceleration_m_s2
            assert got == pytest.approx(expected, rel=0.01), (method, gear)
        if method == 'simulate':
            # it needed more than one decay time of the slowest mode, and much less than 20 s
            assert simulated['steady_state']['decay_s'] < simulated['simulated_s'] < 15.0
