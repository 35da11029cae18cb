"""Today's presets are the two-pair gearbox: every paper cell's steady state as recorded.

``test/data/paper_steady_reference.json`` holds what ``rattle-sim reproduce`` finds in
each cell of Tables 4, 6 and 8 with each engine, recorded from main before the gearbox
generalisation (``test/data/record_paper_steady.py``, the command in the file).
"""

import json
import math
from pathlib import Path

import pytest

from rattle_sim.paper.tables import paper_cells, run_cell

REFERENCE = json.loads((Path(__file__).parents[1] / 'data' /
                        'paper_steady_reference.json').read_text('utf-8'))

#: Largest relative difference from the recorded value.
RTOL = 1e-9


def _flat(value, prefix=''):
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _flat(item, f'{prefix}.{key}')
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from _flat(item, f'{prefix}[{i}]')
    else:
        yield prefix, value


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
        got = dict(_flat({k: simulated[k] for k in want['simulated']}))
        expected = dict(_flat(want['simulated']))
        where = f'{cell.preset} {cell.condition} {cell.rpm:g}'
        assert got.keys() == expected.keys(), where
        for key, value in expected.items():
            if isinstance(value, float):
                assert math.isclose(got[key], value, rel_tol=RTOL, abs_tol=0.0), \
                    f'{where} {key}: {got[key]!r} != {value!r}'
            else:
                assert got[key] == value, f'{where} {key}'
