"""Today's presets are the two-pair gearbox: every paper cell's steady state as recorded.

``test/data/paper_steady_reference.json`` holds what ``rattle-sim reproduce`` finds in
each cell of Tables 4, 6 and 8 with each engine, recorded from main before the gearbox
generalisation (``test/data/record_paper_steady.py``, the command in the file).
"""

import pytest
from recorded import assert_as_recorded, load

from rattle_sim.paper.tables import paper_cells, run_cell

REFERENCE = load('paper_steady_reference.json')


@pytest.mark.slow
@pytest.mark.parametrize('engine', ['exact', 'dopri5'])
def test_every_paper_cell_reaches_the_recorded_steady_state_within_1e_9(engine: str) -> None:
    """P-P and impact type per pair, clutch ranges, statistics: as recorded, all 12 cells."""
    recorded = [c for c in REFERENCE['cells'] if c['engine'] == engine]
    cells = paper_cells()
    assert [(c.preset, c.condition, c.rpm) for c in cells] == [
        (c['preset'], c['condition'], c['rpm']) for c in recorded]
    for cell, want in zip(cells, recorded):
        simulated = run_cell(cell, engine=engine)['simulated']
        got = {k: simulated[k] for k in want['simulated']}
        assert_as_recorded(got, want['simulated'], f'{cell.preset} {cell.condition} {cell.rpm:g}')
