"""Record every paper cell's steady state (``rattle-sim reproduce``), both engines.

Run from the repository root (``paper_steady_reference.json`` was recorded from main
before the gearbox generalisation, with this very command)::

    .venv/bin/python test/data/record_paper_steady.py > test/data/paper_steady_reference.json

For each cell of Tables 4, 6 and 8 and each engine, the reference keeps what
``reproduce --json`` reports of the simulation that does not depend on the machine:
each pair's metrics, the impact type, the clutch's ranges, the steady state found, the
rattling cells' statistics and the simulated time.
"""

import json
import sys

from rattle_sim.paper.tables import reproduce

#: The engines.
ENGINES = ('exact', 'dopri5')

#: The keys of a cell's ``simulated`` record that the reference keeps.
KEPT = ('engaged', 'unloaded', 'impact', 'band_hz', 'clutch', 'converged', 'steady_state',
        'statistics', 'simulated_s', 'windows')


def main() -> int:
    """Print the reference as JSON."""
    cells = []
    for engine in ENGINES:
        for record in reproduce(engine=engine):
            simulated = record['simulated']
            cells.append({'preset': record['preset'], 'condition': record['condition'],
                          'rpm': record['rpm'], 'engine': engine,
                          'simulated': {k: simulated[k] for k in KEPT}})
    json.dump({'command': '.venv/bin/python test/data/record_paper_steady.py',
               'cells': cells}, sys.stdout, indent=1)
    print()
    return 0


if __name__ == '__main__':
    sys.exit(main())
