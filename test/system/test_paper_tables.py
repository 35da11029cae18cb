"""The paper's result tables (Tables 4, 6, 8) against the simulation, cell by cell.

Table 4 is transcribed from the paper's text; Table 6's P-P values are an image in the
seed text and are taken as transcribed in rattle_sim/data/paper_tables.yaml; the impact
types of Tables 6 and 8 are those stated in §4.3 and §5 (MODEL_NOTES §9).
"""

from typing import NamedTuple, Union

import pytest

from rattle_sim.calibration.targets import load_targets
from rattle_sim.paper.tables import PAPER_BAND_HZ, paper_cells, PaperCell, run_cell


class Cell(NamedTuple):
    table: int
    preset: str
    condition: str
    rpm: float
    pp_engaged: Union[float, None]
    pp_unloaded: Union[float, None]
    impact: str


PAPER = (
    Cell(4, 'clutch_a', 'wot', 1800.0, 769.5, 4845.0, 'double-sided'),
    Cell(4, 'clutch_b', 'wot', 1800.0, 3.93, 0.56, 'no-impact'),
    Cell(4, 'clutch_c', 'wot', 1800.0, 3.68, 0.52, 'no-impact'),
    Cell(4, 'clutch_a', 'wot', 3000.0, 6.80, 1.07, 'no-impact'),
    Cell(4, 'clutch_b', 'wot', 3000.0, 5.30, 0.83, 'no-impact'),
    Cell(4, 'clutch_c', 'wot', 3000.0, 4.96, 0.77, 'no-impact'),
    Cell(6, 'clutch_a', 'coast', 3000.0, 1052.2, 5687.1, 'double-sided'),
    Cell(6, 'clutch_b', 'coast', 3000.0, 808.5, 3961.1, 'single-sided'),
    Cell(6, 'clutch_c', 'coast', 3000.0, 4.67, 0.73, 'no-impact'),
    Cell(6, 'dmf', 'coast', 3000.0, 0.48, 0.08, 'no-impact'),
    Cell(8, 'clutch_modified', 'wot', 1800.0, None, None, 'no-impact'),
    Cell(8, 'clutch_modified', 'coast', 3000.0, None, None, 'no-impact'),
)

#: Range of the simulated / paper P-P ratio of the rattling cells, raw P-P (MODEL_NOTES §9:
#: the paper gives no damping; the default is calibrated to these tables).  At the
#: calibrated zeta = 0.124 the model gives 0.77-1.47 (a chaotic cell's P-P, the mean of 10
#: windows, scatters by a few per cent).
RATTLING_PP_RATIO = (0.7, 1.6)

#: Range of the ratio of the cells without impacts, P-P below 1 kHz (the paper's hold no
#: mesh-mode ringing): 0.76-1.07 at zeta = 0.124.
QUIET_PP_RATIO = (0.7, 1.15)


def _cell_id(cell: Cell) -> str:
    return f'table{cell.table}-{cell.preset}-{cell.condition}-{cell.rpm:.0f}'


@pytest.mark.slow
@pytest.mark.parametrize('cell', PAPER, ids=_cell_id)
def test_simulated_impact_type_and_pp_match_the_paper_cell(cell: Cell) -> None:
    """With the shipped default damping, the impact type is the paper's, in all 12 cells.

    Each cell runs to its steady state as ``reproduce`` runs it; its P-P lies in the ratio
    range: the raw P-P of a rattling cell, the P-P below 1 kHz of a quiet one.
    """
    paper = PaperCell(cell.table, cell.preset, cell.condition, cell.rpm, cell.pp_engaged,
                      cell.pp_unloaded, cell.impact)
    record = run_cell(paper)
    simulated = record['simulated']
    assert simulated['converged']
    assert simulated['impact'] == cell.impact
    assert simulated['band_hz'] == PAPER_BAND_HZ
    quiet = cell.impact == 'no-impact'
    for gear, value in (('engaged', cell.pp_engaged), ('unloaded', cell.pp_unloaded)):
        if value is None:
            continue
        pp = simulated[gear]['pp_band_limited_m_s2' if quiet else 'pp_acceleration_m_s2']
        lo, hi = QUIET_PP_RATIO if quiet else RATTLING_PP_RATIO
        assert lo <= pp / value <= hi, f'{gear}: {pp} vs paper {value}'


def test_shipped_paper_cells_equal_the_paper_and_none_is_a_known_discrepancy() -> None:
    """paper_cells() holds the paper's cells; no impact type is left as a discrepancy.

    Clutch B in coast keeps a note: what the model shows there (single-sided after a
    double-sided transient of seconds, and double-sided below zeta = 0.0975).
    """
    cells = paper_cells()
    assert [(c.table, c.preset, c.condition, c.rpm, c.impact) for c in cells] == [
        (c.table, c.preset, c.condition, c.rpm, c.impact) for c in PAPER]
    for shipped, cell in zip(cells, PAPER):
        assert shipped.pp_engaged == cell.pp_engaged
        assert shipped.pp_unloaded == cell.pp_unloaded
        assert not shipped.known_discrepancy
    notes = {(c.preset, c.condition): c.note for c in cells if c.note}
    assert set(notes) == {('clutch_b', 'coast')}
    assert 'single-sided' in notes[('clutch_b', 'coast')].lower()


def test_the_shipped_paper_targets_hold_the_paper_tables() -> None:
    """The calibration target file ``paper`` is the paper's cells, P-P for P-P.

    Quiet cells compare below 1 kHz, rattling ones raw; Table 8 gives impact types only.
    """
    targets = load_targets('paper')
    assert [(t.preset, t.condition, t.rpm, t.impact) for t in targets.cells] == [
        (c.preset, c.condition, c.rpm, c.impact) for c in PAPER]
    for t, cell in zip(targets.cells, PAPER):
        printed = {k: v for k, v in (('engaged', cell.pp_engaged),
                                     ('unloaded', cell.pp_unloaded)) if v is not None}
        assert t.pp_m_s2 == printed
        assert t.band_hz == (PAPER_BAND_HZ if cell.impact == 'no-impact' and printed else None)
    assert [p.path for p in targets.parameters] == ['damping.ratio']
