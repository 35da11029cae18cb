"""Today's presets are the two-pair gearbox: every paper cell as recorded before it existed.

``test/data/paper_cells_reference.json`` holds, for each cell of Tables 4, 6 and 8 and
each engine, a short run's metrics and last sample row, recorded from main before the
gearbox generalisation (the command is in the file, ``test/data/record_paper_cells.py``).
"""

import pytest
from recorded import assert_as_recorded, load

from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.simulate import simulate

REFERENCE = load('paper_cells_reference.json')


def _cell_id(cell: dict) -> str:
    return f"table{cell['table']}-{cell['preset']}-{cell['condition']}-{cell['rpm']:.0f}-" \
           f"{cell['engine']}"


@pytest.mark.parametrize('cell', REFERENCE['cells'], ids=_cell_id)
def test_paper_cell_is_the_recorded_one_within_1e_9(cell: dict) -> None:
    """Each pair's P-P, impact type, contact statistics and the last state are as recorded."""
    scenario = build_scenario(cell['preset'], cell['condition'], cell['rpm'])
    result = simulate(scenario, engine=cell['engine'], duration_s=REFERENCE['duration_s'],
                      options=EngineOptions(sample_rate_hz=REFERENCE['sample_rate_hz']))
    d = result.to_dict()
    got = {'metrics': {k: d[k] for k in cell['metrics']},
           'last_row': [float(v) for v in result.samples[-1]],
           'columns': result.layout.column_names()}
    want = {k: cell[k] for k in ('metrics', 'last_row', 'columns')}
    assert_as_recorded(got, want)
