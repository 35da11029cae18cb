"""Record every paper cell's short-run results, both engines, as the reference of a test.

Run from the repository root (the values in ``paper_cells_reference.json`` were recorded
from main before the gearbox generalisation, with this very command)::

    .venv/bin/python test/data/record_paper_cells.py > test/data/paper_cells_reference.json

Each cell of Tables 4, 6 and 8 runs :data:`DURATION_S` from its static point with each
engine; the reference keeps its JSON metrics (each pair's P-P, impact type, contact
statistics; the clutch's ranges) and the last sample row.
"""

import json
import sys

from rattle_sim.model.scenario import build_scenario
from rattle_sim.paper.tables import paper_cells
from rattle_sim.solve.engines import EngineOptions
from rattle_sim.solve.simulate import simulate

#: Simulated time of each run [s]: six firing cycles at 1800 rpm, past the first impacts.
DURATION_S = 0.1

#: The engines and their settings (DOPRI5 at its default tolerance).
ENGINES = ('exact', 'dopri5')

#: Output sample rate [Hz] (lower than the default: the reference is about the model).
SAMPLE_RATE_HZ = 2.0e4


def record(cell, engine: str) -> dict:
    """Return the reference of one cell run by ``engine``."""
    scenario = build_scenario(cell.preset, cell.condition, cell.rpm)
    result = simulate(scenario, engine=engine, duration_s=DURATION_S,
                      options=EngineOptions(sample_rate_hz=SAMPLE_RATE_HZ))
    d = result.to_dict()
    keep = {k: d[k] for k in ('engaged', 'unloaded', 'impact', 'clutch')}
    return {'table': cell.table, 'preset': cell.preset, 'condition': cell.condition,
            'rpm': cell.rpm, 'engine': engine, 'metrics': keep,
            'last_row': [float(v) for v in result.samples[-1]],
            'columns': result.layout.column_names()}


def main() -> int:
    """Print the reference as JSON."""
    cells = [record(c, e) for c in paper_cells() for e in ENGINES]
    json.dump({'command': '.venv/bin/python test/data/record_paper_cells.py',
               'duration_s': DURATION_S, 'sample_rate_hz': SAMPLE_RATE_HZ,
               'cells': cells}, sys.stdout, indent=1)
    print()
    return 0


if __name__ == '__main__':
    sys.exit(main())
