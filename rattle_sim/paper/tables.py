"""The paper's Tables 4, 6 and 8 side by side with the simulation.

Each cell reports the model's raw P-P and its P-P below :data:`PAPER_BAND_HZ` (the
zero-phase low-pass of :func:`rattle_sim.solve.trace.band_limited`): the paper's P-P of
a cell without impacts holds no mesh-mode ringing (the band finding of
docs/design/model.md), so those compare with the band-limited P-P, the rattling cells
with the raw one.
"""

from dataclasses import dataclass
from importlib import resources
import math
from typing import Callable, List, Union

from rattle_sim.model.presets import read_yaml
from rattle_sim.model.scenario import build_scenario
from rattle_sim.orbits.steady import steady_state
from rattle_sim.solve.trace import format_pp

__all__ = ['PAPER_BAND_HZ', 'comparison', 'markdown_table', 'paper_cells', 'PaperCell',
           'pp_ratios', 'reproduce', 'run_cell']

#: The band the paper's no-impact P-P are compared in [Hz] (below the 1.9 kHz mesh mode).
PAPER_BAND_HZ = 1000.0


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
    :param note: what the model shows in this cell, where it needs saying
    """

    table: int
    preset: str
    condition: str
    rpm: float
    pp_engaged: Union[float, None]
    pp_unloaded: Union[float, None]
    impact: str
    known_discrepancy: Union[str, None] = None
    note: Union[str, None] = None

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
                      c.get('known_discrepancy'), c.get('note')) for c in data['cells']]


def run_cell(cell: PaperCell, **options) -> dict:
    """Simulate one cell to steady state and return the side-by-side record.

    :param cell: the paper's cell
    :param options: passed to :func:`rattle_sim.orbits.steady.steady_state` (``method``,
        ``engine``, ...; ``band_hz`` defaults to :data:`PAPER_BAND_HZ`)
    """
    options.setdefault('band_hz', PAPER_BAND_HZ)
    result = steady_state(build_scenario(cell.preset, cell.condition, cell.rpm), **options)
    simulated = result.to_dict()
    return {'preset': cell.preset, 'condition': cell.condition, 'rpm': cell.rpm,
            'damping_ratio': result.scenario.damping_ratio,
            'paper': cell.to_dict(), 'simulated': simulated,
            'impact_agrees': simulated['impact'] == cell.impact,
            'known_discrepancy': cell.known_discrepancy, 'note': cell.note}


def pp_ratios(records: list) -> dict:
    """Return the model / paper P-P ratios of every printed P-P, grouped as compared.

    :return: ``{'rattling_raw': [...], 'quiet_band': [...], 'quiet_raw': [...]}``: the
        raw P-P of the cells the paper has rattling, and the band-limited and raw P-P of
        those it has without impacts
    """
    groups = {'rattling_raw': [], 'quiet_band': [], 'quiet_raw': []}
    for r in records:
        quiet = r['paper']['impact'] == 'no-impact'
        for gear in ('engaged', 'unloaded'):
            paper = r['paper'][gear]['pp_acceleration_m_s2']
            if paper is None:
                continue
            sim = r['simulated'][gear]
            if quiet:
                groups['quiet_raw'].append(sim['pp_acceleration_m_s2'] / paper)
                if sim.get('pp_band_limited_m_s2') is not None:
                    groups['quiet_band'].append(sim['pp_band_limited_m_s2'] / paper)
            else:
                groups['rattling_raw'].append(sim['pp_acceleration_m_s2'] / paper)
    return groups


def _span(values: List[float]) -> str:
    return f'{min(values):.2f}-{max(values):.2f}x' if values else 'none'


def comparison(records: list) -> str:
    """Return the sentence that says what the side-by-side comparison shows (its numbers)."""
    g = pp_ratios(records)
    agree = sum(1 for r in records if r['impact_agrees'])
    band = next((r['simulated'].get('band_hz') for r in records
                 if r['simulated'].get('band_hz')), PAPER_BAND_HZ)
    zeta = next((r.get('damping_ratio') for r in records), None)
    rms = _rms_factor(g['rattling_raw'] + g['quiet_band'])
    return (f'{agree} of {len(records)} impact types agree with the paper. The rattling '
            f"cells' raw P-P are {_span(g['rattling_raw'])} the paper's; the no-impact cells' "
            f"P-P below {band:g} Hz are {_span(g['quiet_band'])} the paper's, while their raw "
            f"P-P are {_span(g['quiet_raw'])}: the raw P-P of a quiet cell is set by the "
            "1.9 and 4.5 kHz mesh-mode ringing, which the paper's values do not hold"
            + (f'; the rms of the compared log ratios is a factor {rms:.2f}'
               if rms is not None else '')
            + (f' (damping ratio {zeta:g}).' if zeta is not None else '.'))


def _rms_factor(ratios: List[float]) -> Union[float, None]:
    if not ratios:
        return None
    return math.exp(math.sqrt(sum(math.log(r) ** 2 for r in ratios) / len(ratios)))


def reproduce(*, progress: Union[Callable[[int, int, PaperCell], None], None] = None,
              **options) -> list:
    """Run every cell; return the list of side-by-side records.

    :param progress: optional callback(index, total, cell) before each cell
    :param options: passed to :func:`rattle_sim.orbits.steady.steady_state`
    """
    cells = paper_cells()
    records = []
    for i, cell in enumerate(cells):
        if progress is not None:
            progress(i, len(cells), cell)
        records.append(run_cell(cell, **options))
    return records


def _pp_cell(paper: dict, simulated: dict) -> str:
    banded = simulated.get('pp_band_limited_m_s2')
    return (f"{format_pp(paper['pp_acceleration_m_s2'])} / "
            f"{format_pp(simulated['pp_acceleration_m_s2'])} / {format_pp(banded)}")


def markdown_table(records: list) -> str:
    """Return the side-by-side table as GitHub markdown, the notes and the comparison."""
    band = next((r['simulated'].get('band_hz') for r in records
                 if r['simulated'].get('band_hz')), PAPER_BAND_HZ)
    lines = [f'| Table | Preset | Condition | rpm | Engaged P-P paper / sim / sim < {band:g} Hz '
             f'[m/s²] | Unloaded P-P paper / sim / sim < {band:g} Hz [m/s²] | Impact paper '
             '| Impact sim | Agrees |',
             '|---|---|---|---|---|---|---|---|---|']
    for r in records:
        p, s = r['paper'], r['simulated']
        agrees = 'yes' if r['impact_agrees'] else ('no, see note' if r['known_discrepancy']
                                                   else 'no')
        lines.append(
            f"| {p['table']} | {r['preset']} | {r['condition']} | {r['rpm']:.0f} "
            f"| {_pp_cell(p['engaged'], s['engaged'])} "
            f"| {_pp_cell(p['unloaded'], s['unloaded'])} "
            f"| {p['impact']} | {s['impact']} | {agrees} |")
    for r in records:
        text = r['known_discrepancy'] if not r['impact_agrees'] else r.get('note')
        if text:
            lines.append('')
            lines.append(f"Note ({r['preset']}, {r['condition']} {r['rpm']:.0f} rpm): {text}")
    lines.append('')
    lines.append(comparison(records))
    return '\n'.join(lines)
