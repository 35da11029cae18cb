"""The paper's result tables (Tables 4, 6, 8) against the simulation, cell by cell.

Table 4 is transcribed from the paper's text; Table 6's P-P values are an image in the
seed text and are taken as transcribed in rattle_sim/data/paper_tables.yaml; the impact
types of Tables 6 and 8 are those stated in §4.3 and §5 (MODEL_NOTES §9).
"""

from typing import NamedTuple, Union

import pytest

from rattle_sim.solve.simulate import SteadyState
from rattle_sim.tools.reproduce import paper_cells, PaperCell, run_cell


class Cell(NamedTuple):
    table: int
    preset: str
    condition: str
    rpm: float
    pp_engaged: Union[float, None]
    pp_unloaded: Union[float, None]
    impact: str
    documented_discrepancy: bool = False


PAPER = (
    Cell(4, 'clutch_a', 'wot', 1800.0, 769.5, 4845.0, 'double-sided'),
    Cell(4, 'clutch_b', 'wot', 1800.0, 3.93, 0.56, 'no-impact'),
    Cell(4, 'clutch_c', 'wot', 1800.0, 3.68, 0.52, 'no-impact'),
    Cell(4, 'clutch_a', 'wot', 3000.0, 6.80, 1.07, 'no-impact'),
    Cell(4, 'clutch_b', 'wot', 3000.0, 5.30, 0.83, 'no-impact'),
    Cell(4, 'clutch_c', 'wot', 3000.0, 4.96, 0.77, 'no-impact'),
    Cell(6, 'clutch_a', 'coast', 3000.0, 1052.2, 5687.1, 'double-sided'),
    Cell(6, 'clutch_b', 'coast', 3000.0, 808.5, 3961.1, 'single-sided',
         documented_discrepancy=True),
    Cell(6, 'clutch_c', 'coast', 3000.0, 4.67, 0.73, 'no-impact'),
    Cell(6, 'dmf', 'coast', 3000.0, 0.48, 0.08, 'no-impact'),
    Cell(8, 'clutch_modified', 'wot', 1800.0, None, None, 'no-impact'),
    Cell(8, 'clutch_modified', 'coast', 3000.0, None, None, 'no-impact'),
)

#: Range of the simulated / paper P-P ratio (MODEL_NOTES §9: the damping is not given by
#: the paper).  At zeta = 0.05 the model is above the paper on every cell: 1.1x (DMF) to
#: 4.3x (the unloaded pair of quiet cells, whose P-P is set by mesh ringing).
PP_RATIO = (1.0, 4.6)


def _cell_id(cell: Cell) -> str:
    return f'table{cell.table}-{cell.preset}-{cell.condition}-{cell.rpm:.0f}'


@pytest.mark.slow
@pytest.mark.parametrize('cell', PAPER, ids=_cell_id)
def test_simulated_impact_type_and_pp_match_the_paper_cell(cell: Cell) -> None:
    """The worst impact type equals the paper's (documented cells differ); P-P ratio in range."""
    paper = PaperCell(cell.table, cell.preset, cell.condition, cell.rpm, cell.pp_engaged,
                      cell.pp_unloaded, cell.impact)
    record = run_cell(paper, steady=SteadyState(max_duration_s=4.0))
    simulated = record['simulated']
    if cell.documented_discrepancy:
        assert simulated['impact'] != cell.impact
    else:
        assert simulated['impact'] == cell.impact
    for gear, value in (('engaged', cell.pp_engaged), ('unloaded', cell.pp_unloaded)):
        if value is None:
            continue
        pp = simulated[gear]['pp_acceleration_m_s2']
        assert PP_RATIO[0] <= pp / value <= PP_RATIO[1], f'{gear}: {pp} vs paper {value}'


def test_shipped_paper_cells_equal_the_paper_and_document_each_discrepancy() -> None:
    """paper_cells() holds the paper's cells, with a non-empty note where the model differs."""
    cells = paper_cells()
    assert [(c.table, c.preset, c.condition, c.rpm, c.impact) for c in cells] == [
        (c.table, c.preset, c.condition, c.rpm, c.impact) for c in PAPER]
    for shipped, cell in zip(cells, PAPER):
        assert shipped.pp_engaged == cell.pp_engaged
        assert shipped.pp_unloaded == cell.pp_unloaded
        if cell.documented_discrepancy:
            assert shipped.known_discrepancy and shipped.known_discrepancy.strip()
        else:
            assert not shipped.known_discrepancy
