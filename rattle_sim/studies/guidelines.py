"""The paper's five clutch design guidelines (Section 5) against what the studies measure.

Each guideline names its built-in studies and how it is judged:

1. *Use compliant springs* (``fig18a_stiffness``): the softest working stage against the
   stiffest.
2. *Avoid transition regimes where the preload acts* (``fig18b_transition``,
   ``fig18b_preload``): cells whose clutch twist range holds no stage transition (nor
   the preload angle) against cells whose range holds one.
3. *Do not engage the stopper at high clutch torque* (``fig18c_stopper``): cells that
   never touch the stopper against cells that do.
4. *Keep the hysteresis relatively high* (``fig18d_hysteresis``): the highest hysteresis
   against the lowest.
5. *Make the characteristic symmetric* (``symmetry``, ``modified_vs_a``): symmetric
   clutches against asymmetric ones.

Every comparison is made per operating point (condition and speed) on the unloaded
pair's P-P acceleration and the cells' impact types.  The recommended side is
*better* when its P-P is lower by more than :data:`EFFECT_THRESHOLD` and its impact
type is no more severe, *worse* in the opposite case, else *no effect*.  A guideline is
``confirmed`` when some operating point is better and none worse, ``mixed`` when some
are better and some worse, and ``not confirmed`` otherwise; the numbers are shown either
way.
"""

from dataclasses import dataclass, field
import math
import statistics
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from rattle_sim.studies.cells import Cell, stopper_fraction
from rattle_sim.studies.clutch import clutch_facts

__all__ = ['EFFECT_THRESHOLD', 'Finding', 'GUIDELINES', 'Guideline', 'evaluate',
           'format_report', 'guideline_studies']

#: Relative P-P change below which a factor counts as having no effect.
EFFECT_THRESHOLD = 0.10

_SEVERITY = {'no-impact': 0, 'single-sided': 1, 'double-sided': 2}

#: ``{study name: [(cell, record), ...]}``: the finished cells of each study run.
Results = Dict[str, List[Tuple[Cell, dict]]]


@dataclass(frozen=True)
class Comparison:
    """The recommended side against the other at one operating point.

    :param point: e.g. ``wot 1800 rpm``
    :param recommended: description of the recommended side
    :param other: description of the other side
    :param pp_recommended: unloaded P-P of the recommended side [m/s²]
    :param pp_other: unloaded P-P of the other side [m/s²]
    :param impact_recommended: (worst) impact type of the recommended side
    :param impact_other: (worst) impact type of the other side
    :param outcome: ``better``, ``worse`` or ``no effect``
    """

    point: str
    recommended: str
    other: str
    pp_recommended: float
    pp_other: float
    impact_recommended: str
    impact_other: str
    outcome: str

    @property
    def change(self) -> float:
        """Return the relative P-P change from the other side to the recommended one."""
        return self.pp_recommended / self.pp_other - 1.0 if self.pp_other > 0 else 0.0

    def text(self) -> str:
        """Return one line: the point, both sides with P-P and impact, and the change."""
        ratio = self.pp_recommended / self.pp_other if self.pp_other > 0 else float('nan')
        return (f'{self.point}: {self.recommended}: {_pp(self.pp_recommended)} '
                f'{self.impact_recommended}; {self.other}: {_pp(self.pp_other)} '
                f'{self.impact_other} (P-P ratio {ratio:.3g}) -> {self.outcome}')

    def to_dict(self) -> dict:
        """Return the JSON form."""
        return {'point': self.point, 'recommended': self.recommended, 'other': self.other,
                'pp_recommended_m_s2': self.pp_recommended, 'pp_other_m_s2': self.pp_other,
                'impact_recommended': self.impact_recommended,
                'impact_other': self.impact_other, 'change': self.change,
                'outcome': self.outcome}


@dataclass
class Finding:
    """One guideline: the paper's statement beside what the studies measure.

    :param number: 1-5
    :param statement: the paper's statement
    :param studies: the studies it rests on
    :param verdict: ``confirmed``, ``mixed``, ``not confirmed`` or ``not run``
    :param comparisons: the comparison at each operating point
    :param note: what the comparison is
    """

    number: int
    statement: str
    studies: tuple
    verdict: str
    comparisons: List[Comparison] = field(default_factory=list)
    note: str = ''

    def to_dict(self) -> dict:
        """Return the JSON form."""
        return {'number': self.number, 'statement': self.statement,
                'studies': list(self.studies), 'verdict': self.verdict, 'note': self.note,
                'comparisons': [c.to_dict() for c in self.comparisons]}


@dataclass(frozen=True)
class Guideline:
    """A guideline: its statement, its studies and its judge.

    :param number: 1-5, as in the paper
    :param statement: the paper's words (Section 5)
    :param studies: the built-in studies it needs
    :param note: what is compared
    :param judge: ``judge(pairs) -> comparisons`` over the studies' (cell, record) pairs
    """

    number: int
    statement: str
    studies: tuple
    note: str
    judge: Callable[[List[Tuple[Cell, dict]]], List[Comparison]]


def _pp(value: float) -> str:
    return f'{value:.4g} m/s²' if value < 1e4 else f'{value:.0f} m/s²'


def _unloaded(record: dict) -> float:
    return float(record['unloaded']['pp_acceleration_m_s2'])


def _point(record: dict, with_study: bool = False) -> str:
    point = f"{record['inputs']['condition']} {record['inputs']['rpm']:g} rpm"
    return f"{record.get('study', '')}, {point}" if with_study else point


def _outcome(pp_rec: float, pp_other: float, impact_rec: str, impact_other: str) -> str:
    worse_impact = _SEVERITY.get(impact_rec, 2) > _SEVERITY.get(impact_other, 2)
    better_impact = _SEVERITY.get(impact_rec, 2) < _SEVERITY.get(impact_other, 2)
    if worse_impact or pp_rec > (1.0 + EFFECT_THRESHOLD) * pp_other:
        return 'worse' if not better_impact else 'no effect'
    if pp_rec < (1.0 - EFFECT_THRESHOLD) * pp_other or better_impact:
        return 'better'
    return 'no effect'


def _by_point(pairs) -> Dict[str, List[Tuple[Cell, dict]]]:
    """Return the pairs by operating point, apart per study when they come from several."""
    several = len({r.get('study') for _, r in pairs}) > 1
    points: Dict[str, List[Tuple[Cell, dict]]] = {}
    for cell, record in pairs:
        points.setdefault(_point(record, several), []).append((cell, record))
    return points


def _ends(path: str, prefer: str, unit: str) -> Callable:
    """Return a judge comparing the preferred end of axis ``path`` with the other end."""
    def judge(pairs) -> List[Comparison]:
        result = []
        for point, chosen in _by_point(pairs).items():
            chosen = [(c, r) for c, r in chosen
                      if isinstance(r['inputs'].get(path), (int, float))]
            if len(chosen) < 2:
                continue
            chosen.sort(key=lambda cr: cr[1]['inputs'][path])
            low, high = chosen[0][1], chosen[-1][1]
            rec, other = (low, high) if prefer == 'low' else (high, low)
            name = path.rsplit('.', 1)[-1]
            result.append(Comparison(
                point, f'{name} {rec["inputs"][path]:g} {unit}',
                f'{other["inputs"][path]:g} {unit}', _unloaded(rec), _unloaded(other),
                rec['impact'], other['impact'],
                _outcome(_unloaded(rec), _unloaded(other), rec['impact'], other['impact'])))
        return result
    return judge


def _worst(records: Sequence[dict]) -> str:
    return max((r['impact'] for r in records), key=lambda i: _SEVERITY.get(i, 2))


def _groups(predicate: Callable[[Cell, dict], Optional[bool]], recommended: str,
            other: str) -> Callable:
    """Return a judge: median P-P where ``predicate`` holds against the rest, per point.

    Operating points where either group is empty are skipped.
    """
    def judge(pairs) -> List[Comparison]:
        result = []
        for point, chosen in _by_point(pairs).items():
            yes = [r for c, r in chosen if predicate(c, r) is True]
            no = [r for c, r in chosen if predicate(c, r) is False]
            if not yes or not no:
                continue
            pp_yes = statistics.median(_unloaded(r) for r in yes)
            pp_no = statistics.median(_unloaded(r) for r in no)
            impact_yes, impact_no = _worst(yes), _worst(no)
            result.append(Comparison(
                point, f'{recommended} ({_count(yes)})', f'{other} ({_count(no)})',
                pp_yes, pp_no, impact_yes, impact_no,
                _outcome(pp_yes, pp_no, impact_yes, impact_no)))
        return result
    return judge


def _count(records: Sequence[dict]) -> str:
    """Return ``3 cells, 1 rattles, median`` (how many, how many leave contact)."""
    n = len(records)
    rattling = sum(r['impact'] != 'no-impact' for r in records)
    return (f'{n} cell' + ('s' if n != 1 else '') + f', {rattling} rattl'
            + ('es' if rattling == 1 else 'e') + (', median' if n > 1 else ''))


def _no_transition_in_range(cell: Cell, record: dict) -> Optional[bool]:
    clutch = record.get('clutch') or {}
    lo, hi = clutch.get('deflection_min_rad'), clutch.get('deflection_max_rad')
    if lo is None or hi is None:
        return None
    return not clutch_facts(cell.data).transitions_within(math.degrees(lo), math.degrees(hi))


def _stopper_untouched(cell: Cell, record: dict) -> Optional[bool]:
    fraction = stopper_fraction(record)
    return None if fraction is None else fraction == 0.0


def _symmetric(cell: Cell, record: dict) -> Optional[bool]:
    return clutch_facts(cell.data).asymmetry() is None


GUIDELINES = (
    Guideline(1, 'use compliant springs (Fig. 18(a))', ('fig18a_stiffness',),
              'the softest working stage against the stiffest',
              _ends('clutch.stiffness_kgfm_per_deg[3]', 'low', 'kgf m/deg')),
    Guideline(2, 'avoid transition regimes where the pre-load acts (Fig. 18(b))',
              ('fig18b_transition', 'fig18b_preload'),
              'cells whose twist range holds no transition (nor the preload angle) '
              'against cells whose range holds one',
              _groups(_no_transition_in_range, 'no transition in range',
                      'a transition in range')),
    Guideline(3, 'do not engage the stopper at high clutch torque (Fig. 18(c))',
              ('fig18c_stopper',),
              'cells that never touch the stopper against cells that do',
              _groups(_stopper_untouched, 'stopper untouched', 'stopper touched')),
    Guideline(4, 'keep the hysteresis relatively high (Fig. 18(d))', ('fig18d_hysteresis',),
              'the highest hysteresis of the working stage against the lowest',
              _ends('clutch.hysteresis_kgfm[3]', 'high', 'kgf m')),
    Guideline(5, 'make the clutch characteristic symmetric', ('symmetry', 'modified_vs_a'),
              'symmetric clutches (A made symmetric, the modified clutch of Table 7) '
              'against asymmetric ones (clutch A)',
              _groups(_symmetric, 'symmetric', 'asymmetric')),
)


def guideline_studies() -> List[str]:
    """Return the built-in studies the guidelines need, in guideline order."""
    names = []
    for guideline in GUIDELINES:
        names.extend(s for s in guideline.studies if s not in names)
    return names


def _verdict(comparisons: Sequence[Comparison]) -> str:
    outcomes = {c.outcome for c in comparisons}
    if 'better' in outcomes and 'worse' not in outcomes:
        return 'confirmed'
    if 'better' in outcomes:
        return 'mixed'
    return 'not confirmed'


def evaluate(results: Results) -> List[Finding]:
    """Return the finding of each guideline from the results of the studies that ran.

    :param results: ``{study name: [(cell, record), ...]}``; errored records are ignored
    """
    findings = []
    for g in GUIDELINES:
        pairs = [(c, r) for name in g.studies for c, r in results.get(name, [])
                 if not r.get('error')]
        if not pairs:
            findings.append(Finding(g.number, g.statement, g.studies, 'not run', [], g.note))
            continue
        comparisons = g.judge(pairs)
        findings.append(Finding(g.number, g.statement, g.studies,
                                _verdict(comparisons) if comparisons else 'not confirmed',
                                comparisons, g.note))
    return findings


def format_report(findings: Sequence[Finding], *, engine: str = '') -> str:
    """Return the guideline report: a table of verdicts, then the numbers of each."""
    lines = ['| # | Paper (Section 5) | Studies | Model' + (f' ({engine})' if engine else '')
             + ' |', '|---|---|---|---|']
    for f in findings:
        lines.append(f'| {f.number} | {f.statement} | {", ".join(f.studies)} | {f.verdict} |')
    for f in findings:
        lines.append('')
        lines.append(f'{f.number}. {f.statement}: {f.verdict.upper()}')
        if f.verdict == 'not run':
            lines.append(f'   run: rattle-sim study {" / ".join(f.studies)} --guidelines')
            continue
        lines.append(f'   compared: {f.note}')
        if not f.comparisons:
            lines.append('   no operating point has both sides to compare')
        for c in f.comparisons:
            lines.append(f'   {c.text()}')
    return '\n'.join(lines)
