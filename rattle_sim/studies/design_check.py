"""``rattle-sim design-check``: whether a clutch rattles, where, and which guidelines it breaks.

The check is a study like any other (it runs on Dask and keeps its results in a store):
the clutch in both conditions over 1800-3000 rpm in steps of 100 rpm, which includes the
paper's standard cells, WOT 1800 and coast 3000.  A clutch is *rattle-free* when no gear
pair leaves contact in any cell.  The guideline checks read the measured cells:

* **2** a stage transition (or the preload angle) inside a cell's clutch twist range;
* **3** the stopper touched in coast;
* **4** a working stage (the stage at a cell's mean twist) with a hysteresis below
  :data:`LOW_HYSTERESIS_KGFM`;
* **5** an asymmetric characteristic (the two sides' stage ends, the preload or the
  stopper do not mirror each other).
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import re
from typing import Dict, List, Sequence, Tuple

import yaml

from rattle_sim.errors import ConfigError
from rattle_sim.studies.cells import Cell, stopper_fraction
from rattle_sim.studies.clutch import clutch_facts
from rattle_sim.studies.spec import parse_study, StudySpec

__all__ = ['DesignCheck', 'LOW_HYSTERESIS_KGFM', 'STANDARD_POINTS', 'Violation', 'assess',
           'design_check_spec', 'format_check']

#: The paper's standard cells (Tables 4, 6 and 8).
STANDARD_POINTS = (('wot', 1800.0), ('coast', 3000.0))

#: The rpm map of the check.
RPM_MAP = {'from': 1800, 'to': 3000, 'step': 100}

#: A working stage's hysteresis below this counts as low [kgf·m]: half the lowest working-
#: stage hysteresis of the paper's clutches (2.0 kgf·m in B, C and the modified clutch).
LOW_HYSTERESIS_KGFM = 1.0


def design_check_spec(preset: str, *, name: str = '') -> StudySpec:
    """Return the study of a design check of ``preset`` (a preset name or file).

    :param preset: preset name or YAML file path
    :param name: study name (default ``design_check_<preset stem>``)
    """
    path = Path(preset)
    if path.is_dir():
        msg = f'design-check: {preset!r} is a folder; give a preset name or a preset YAML file'
        raise ConfigError(msg)
    is_file = path.suffix in ('.yaml', '.yml') or path.is_file() or len(path.parts) > 1
    base = str(path.resolve()) if is_file else preset
    name = name or 'design_check_' + (re.sub(r'[^A-Za-z0-9_]+', '_', path.stem if is_file
                                             else preset).strip('_') or 'preset')
    raw = {'name': name, 'description': f'design check of {preset}', 'base': base,
           'conditions': ['wot', 'coast'], 'rpm': dict(RPM_MAP)}
    return parse_study(raw, source=f'design-check {preset}',
                       text=yaml.safe_dump(raw, sort_keys=False), default_name=name)


@dataclass(frozen=True)
class Violation:
    """A guideline the clutch violates.

    :param guideline: its number (Section 5)
    :param text: what and where
    """

    guideline: int
    text: str


@dataclass
class DesignCheck:
    """The outcome of a design check.

    :param preset: the checked preset
    :param rattle_free: True when no cell rattles (and none failed)
    :param standard: the standard cells' records (WOT 1800, coast 3000)
    :param rattles: ``condition -> [(rpm, impact, unloaded P-P)]`` of the rattling cells
    :param violations: the guidelines violated
    :param failed: cells that failed
    :param cells: cells checked
    :param speeds: the map's engine speeds [rpm]
    """

    preset: str
    rattle_free: bool
    standard: List[dict]
    rattles: Dict[str, List[Tuple[float, str, float]]]
    violations: List[Violation] = field(default_factory=list)
    failed: int = 0
    cells: int = 0
    speeds: tuple = ()

    def where(self) -> List[str]:
        """Return where it rattles: ``coast 1800-3000 rpm (double-sided)`` per run."""
        lines = []
        for condition, cells in self.rattles.items():
            for lo, hi, impacts in _runs([(rpm, impact) for rpm, impact, _ in cells],
                                         self.speeds):
                span = f'{lo:g}' if lo == hi else f'{lo:g}-{hi:g}'
                lines.append(f'{condition} {span} rpm ({", ".join(_by_pair(impacts))})')
        return lines

    def to_dict(self) -> dict:
        """Return the JSON form."""
        return {'preset': self.preset, 'rattle_free': self.rattle_free,
                'rattles': self.where(), 'cells': self.cells, 'failed': self.failed,
                'standard': [{'condition': r['inputs']['condition'], 'rpm': r['inputs']['rpm'],
                              'impact': r.get('impact'), 'engaged': r.get('engaged'),
                              **({'pairs': r['pairs']} if 'pairs' in r else
                                 {'unloaded': r.get('unloaded')}),
                              'error': r.get('error')}
                             for r in self.standard],
                'violations': [{'guideline': v.guideline, 'text': v.text}
                               for v in self.violations]}


#: Impact types, mildest first (a gearbox's run names each pair's worst).
_SEVERITY = ('no-impact', 'single-sided', 'double-sided')


def _by_pair(impacts: Sequence[str]) -> List[str]:
    """Return a run's impact types; a gearbox's (``fifth double-sided, ...``): worst per pair."""
    if not any(' ' in i for i in impacts):
        return list(impacts)
    worst: Dict[str, str] = {}
    for text in impacts:
        for item in text.split(', '):
            label, _, impact = item.partition(' ')
            if _SEVERITY.index(impact) > _SEVERITY.index(worst.get(label, 'no-impact')):
                worst[label] = impact
    return [f'{label} {impact}' for label, impact in worst.items()]


def _runs(cells: Sequence[Tuple[float, str]], speeds: Sequence[float]):
    """Yield ``(lo, hi, impact types)`` of runs of consecutive map speeds in ``cells``."""
    order = {s: i for i, s in enumerate(sorted(speeds))}
    run: List[Tuple[float, str]] = []
    for rpm, impact in sorted(cells):
        if run and order.get(rpm, -2) != order.get(run[-1][0], -5) + 1:
            yield run[0][0], run[-1][0], sorted({i for _, i in run})
            run = []
        run.append((rpm, impact))
    if run:
        yield run[0][0], run[-1][0], sorted({i for _, i in run})


def _span(points: Sequence[Tuple[str, float]], speeds: Sequence[float]) -> str:
    parts = []
    for condition in ('wot', 'coast'):
        chosen = [(rpm, '') for c, rpm in points if c == condition]
        for lo, hi, _ in _runs(chosen, speeds):
            parts.append(f'{condition} {lo:g}' + ('' if lo == hi else f'-{hi:g}') + ' rpm')
    return ', '.join(parts)


def _rattle(record: dict) -> Tuple[str, float]:
    """Return a rattling cell's impact and P-P [m/s²]: the paper's, its unloaded pair's.

    A gearbox of the preset's own: every pair that rattles, by name (``fifth
    double-sided``), and the largest P-P among them.
    """
    if 'pairs' not in record:
        return record.get('impact'), record['unloaded']['pp_acceleration_m_s2']
    loud = {label: m for label, m in record['pairs'].items() if m['impact'] != 'no-impact'}
    return (', '.join(f"{label} {m['impact']}" for label, m in loud.items()),
            max(m['pp_acceleration_m_s2'] for m in loud.values()))


def _standard_pp(record: dict) -> str:
    if 'pairs' not in record:
        return (f"engaged {record['engaged']['pp_acceleration_m_s2']:.4g}, unloaded "
                f"{record['unloaded']['pp_acceleration_m_s2']:.4g}")
    return ', '.join(f"{label} {m['pp_acceleration_m_s2']:.4g}"
                     for label, m in record['pairs'].items())


def assess(pairs: Sequence[Tuple[Cell, dict]], *, preset: str = '') -> DesignCheck:
    """Return the design check of a clutch from its study's (cell, record) pairs.

    :param pairs: the check study's cells and records
    :param preset: the preset's name, for display
    """
    ok = [(c, r) for c, r in pairs if not r.get('error')]
    failed = len(pairs) - len(ok)
    speeds = tuple(sorted({c.rpm for c, _ in pairs}))
    rattles: Dict[str, List[Tuple[float, str, float]]] = {}
    for cell, record in ok:
        if record.get('impact') != 'no-impact':
            rattles.setdefault(cell.condition, []).append((cell.rpm, *_rattle(record)))
    standard = [r for c, r in pairs if (c.condition, c.rpm) in STANDARD_POINTS]
    check = DesignCheck(preset, not rattles and not failed, standard, rattles, [], failed,
                        len(pairs), speeds)
    if not ok:
        return check
    facts = clutch_facts(ok[0][0].data)
    stopper = [(c.condition, c.rpm, stopper_fraction(r)) for c, r in ok
               if c.condition == 'coast' and (stopper_fraction(r) or 0.0) > 0.0]
    transitions: Dict[str, List[Tuple[str, float]]] = {}
    low: Dict[int, List[Tuple[str, float]]] = {}
    for cell, record in ok:
        clutch = record.get('clutch') or {}
        if 'deflection_min_rad' not in clutch:
            continue
        lo, hi = math.degrees(clutch['deflection_min_rad']), math.degrees(
            clutch['deflection_max_rad'])
        for angle, what in facts.transitions_within(lo, hi):
            transitions.setdefault(f'{what} at {angle:g} deg', []).append(
                (cell.condition, cell.rpm))
        stage = facts.stage_at(0.5 * (lo + hi))
        if facts.hysteresis[stage] < LOW_HYSTERESIS_KGFM:
            low.setdefault(stage, []).append((cell.condition, cell.rpm))
    for what, points in transitions.items():
        check.violations.append(Violation(2, f'{what} lies inside the clutch twist range at '
                                             f'{_span(points, speeds)}'))
    if stopper:
        check.violations.append(Violation(
            3, f'the clutch touches its stopper in coast at '
               f'{_span([(c, rpm) for c, rpm, _ in stopper], speeds)} (up to '
               f'{100.0 * max(f for _, _, f in stopper):.0f} % of the window)'))
    for stage, points in sorted(low.items()):
        check.violations.append(Violation(
            4, f'low hysteresis in the working stage: stage {stage + 1} has '
               f'{facts.hysteresis[stage]:g} kgf m (< {LOW_HYSTERESIS_KGFM:g}) at '
               f'{_span(points, speeds)}'))
    asymmetry = facts.asymmetry()
    if asymmetry:
        check.violations.append(Violation(5, f'asymmetric characteristic: {asymmetry}'))
    check.violations.sort(key=lambda v: v.guideline)
    return check


def format_check(check: DesignCheck) -> str:
    """Return the design check as text."""
    verdict = 'rattle-free' if check.rattle_free else (
        'RATTLES' if check.rattles else 'UNDECIDED (cells failed)')
    lines = [f'design check of {check.preset}: {verdict} ({check.cells} cells'
             + (f', {check.failed} failed' if check.failed else '') + ')']
    for r in check.standard:
        where = f"{r['inputs']['condition']} {r['inputs']['rpm']:g} rpm"
        if r.get('error'):
            lines.append(f'  standard cell {where}: failed: {r["error"]}')
            continue
        lines.append(f"  standard cell {where}: {r['impact']} (P-P {_standard_pp(r)} m/s^2)")
    for line in check.where():
        lines.append(f'  rattles: {line}')
    if check.violations:
        lines.append('guidelines violated (Section 5):')
        lines.extend(f'  {v.guideline}. {v.text}' for v in check.violations)
    else:
        lines.append('guidelines violated: none')
    return '\n'.join(lines)
