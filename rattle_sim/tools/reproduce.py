"""The paper's Tables 4, 6 and 8 side by side with the simulation."""

from dataclasses import dataclass
from importlib import resources
from typing import Callable, Union

from rattle_sim.model.presets import read_yaml
from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.simulate import simulate
from rattle_sim.solve.trace import format_pp

__all__ = ['markdown_table', 'paper_cells', 'PaperCell', 'reproduce', 'run_cell']


@dataclass(frozen=True)
class PaperCell:
    """One cell of the paper's result tables.

    :param table: table number (4, 6 or 8)
    :param preset: preset name
    :param condition: ``wot`` or ``coast``
    :param rpm: engine speed [rev/min]
    :param pp_engaged: paper's P-P of the engaged pair [m/s²], or None if not given
    :param pp_unloaded: paper's P-P of the unloaded pair [m/s²], or None
    :param impact: paper's impact type
    :param known_discrepancy: why the model's impact type differs, if it does
    """

    table: int
    preset: str
    condition: str
    rpm: float
    pp_engaged: Union[float, None]
    pp_unloaded: Union[float, None]
    impact: str
    known_discrepancy: Union[str, None] = None

    def to_dict(self) -> dict:
        """Return the JSON form of the paper's side of the cell."""
        return {'table': self.table, 'engaged': {'pp_acceleration_m_s2': self.pp_engaged},
                'unloaded': {'pp_acceleration_m_s2': self.pp_unloaded}, 'impact': self.impact}


def paper_cells() -> list:
    """Return the paper's result cells (Tables 4, 6 and 8) from the shipped data file."""
    text = resources.files('rattle_sim').joinpath('data', 'paper_tables.yaml').read_text(
        'utf-8')
    data = read_yaml('data/paper_tables.yaml', text)
    return [PaperCell(c['table'], c['preset'], c['condition'], float(c['rpm']),
                      c.get('pp_engaged'), c.get('pp_unloaded'), c['impact'],
                      c.get('known_discrepancy')) for c in data['cells']]


def run_cell(cell: PaperCell, **options) -> dict:
    """Simulate one cell to steady state and return the side-by-side record.

    :param cell: the paper's cell
    :param options: passed to :func:`rattle_sim.solve.simulate.simulate`
    """
    result = simulate(build_scenario(cell.preset, cell.condition, cell.rpm), **options)
    simulated = result.to_dict()
    return {'preset': cell.preset, 'condition': cell.condition, 'rpm': cell.rpm,
            'paper': cell.to_dict(), 'simulated': simulated,
            'impact_agrees': simulated['impact'] == cell.impact,
            'known_discrepancy': cell.known_discrepancy}


def reproduce(*, progress: Union[Callable[[int, int, PaperCell], None], None] = None,
              **options) -> list:
    """Run every cell; return the list of side-by-side records.

    :param progress: optional callback(index, total, cell) before each cell
    :param options: passed to :func:`rattle_sim.solve.simulate.simulate`
    """
    cells = paper_cells()
    records = []
    for i, cell in enumerate(cells):
        if progress is not None:
            progress(i, len(cells), cell)
        records.append(run_cell(cell, **options))
    return records


def markdown_table(records: list) -> str:
    """Return the side-by-side table as GitHub markdown."""
    lines = ['| Table | Preset | Condition | rpm | Engaged P-P paper / sim [m/s²] '
             '| Unloaded P-P paper / sim [m/s²] | Impact paper | Impact sim | Agrees |',
             '|---|---|---|---|---|---|---|---|---|']
    for r in records:
        p, s = r['paper'], r['simulated']
        agrees = 'yes' if r['impact_agrees'] else ('no, see note' if r['known_discrepancy']
                                                   else 'no')
        lines.append(
            f"| {p['table']} | {r['preset']} | {r['condition']} | {r['rpm']:.0f} "
            f"| {format_pp(p['engaged']['pp_acceleration_m_s2'])} / "
            f"{format_pp(s['engaged']['pp_acceleration_m_s2'])} "
            f"| {format_pp(p['unloaded']['pp_acceleration_m_s2'])} / "
            f"{format_pp(s['unloaded']['pp_acceleration_m_s2'])} "
            f"| {p['impact']} | {s['impact']} | {agrees} |")
    notes = [r for r in records if r['known_discrepancy'] and not r['impact_agrees']]
    for r in notes:
        lines.append('')
        lines.append(f"Note ({r['preset']}, {r['condition']} {r['rpm']:.0f} rpm): "
                     f"{r['known_discrepancy']}")
    return '\n'.join(lines)
