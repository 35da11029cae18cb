"""Today's presets are the two-pair gearbox: every paper cell as recorded before it existed.

``test/data/paper_cells_reference.json`` holds, for each cell of Tables 4, 6 and 8 and
each engine, a short run's metrics and last sample row, recorded from main before the
gearbox generalisation (the command is in the file, ``test/data/record_paper_cells.py``).
"""

import json
import math
from pathlib import Path

import pytest

from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.simulate import simulate

REFERENCE = json.loads((Path(__file__).parents[1] / 'data' /
                        'paper_cells_reference.json').read_text('utf-8'))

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
    flat_got, flat_want = dict(_flat(got)), dict(_flat(want))
    assert flat_got.keys() == flat_want.keys()
    for key, expected in flat_want.items():
        value = flat_got[key]
        if isinstance(expected, float):
            assert math.isclose(value, expected, rel_tol=RTOL, abs_tol=0.0), \
                f'{key}: {value!r} != {expected!r}'
        else:
            assert value == expected, key
