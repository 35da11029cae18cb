"""A finished calibration: its JSON form, its text report and the calibrated presets.

The output folder of a calibration holds:

* ``calibration.json``: what ``rattle-sim calibrate --json`` prints;
* ``presets/<preset>.yaml``: each cell preset with the fitted values applied, a
  complete preset file (``rattle-sim run --preset calibrations/x/presets/clutch_a.yaml``);
* ``evaluations/NNNN/``: the result store of each batch of cells (as a study's).
"""

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
from typing import Any, List, Optional

import yaml

from rattle_sim.calibration.fit import FitResult
from rattle_sim.calibration.objective import Assessment
from rattle_sim.calibration.targets import Targets
from rattle_sim.solve.trace import format_pp
from rattle_sim.studies.progress import format_duration

__all__ = ['Calibration', 'PRESETS_FOLDER', 'REPORT_FILE', 'format_text', 'to_dict',
           'write_outputs']

#: The JSON report in the output folder.
REPORT_FILE = 'calibration.json'

#: The folder of the calibrated presets.
PRESETS_FOLDER = 'presets'


@dataclass
class Calibration:
    """A calibration that ran.

    :param targets: the targets
    :param result: the fit
    :param engine: the engine every cell ran with
    :param cluster: what ran the cells, e.g. ``LocalCluster, 2 workers``
    :param out: the output folder
    :param computed: cells simulated by this run
    :param reused: cells taken from earlier evaluations (the same hash)
    :param wall_s: wall time of the whole calibration [s]
    :param files: the files written
    """

    targets: Targets
    result: FitResult
    engine: str
    cluster: str
    out: Path
    computed: int
    reused: int
    wall_s: float
    files: List[Path] = field(default_factory=list)

    @property
    def best(self) -> Assessment:
        """Return the chosen point's assessment."""
        return self.result.best

    @property
    def ok(self) -> bool:
        """Return True if every measured impact type matches at the chosen point."""
        return self.best.feasible


def _number(value: Optional[float]) -> Optional[float]:
    return None if value is None or not math.isfinite(value) else float(value)


def _cells(best: Assessment) -> list:
    cells = []
    for c in best.cells:
        t = c.target
        cells.append({
            'index': t.index, 'label': t.label, 'preset': t.preset,
            'condition': t.condition, 'rpm': t.rpm, 'band_hz': t.band_hz, 'weight': t.weight,
            'pp': {r.pair: {'measured_m_s2': r.measured, 'simulated_m_s2': r.simulated,
                            'ratio': r.ratio, 'residual': r.residual} for r in c.pp},
            'impact': {'measured': t.impact, 'simulated': c.impact,
                       'matches': c.impact_matches, 'violation_backlash': c.violation,
                       'margins_backlash': c.margins},
            'steady_state': c.record.get('steady_state', {}).get('kind'),
            'simulated_s': c.record.get('simulated_s'), 'hash': c.record.get('hash')})
    return cells


def to_dict(calibration: Calibration) -> dict:
    """Return the JSON form of ``calibration`` (``rattle-sim calibrate --json``)."""
    t, r, best = calibration.targets, calibration.result, calibration.best
    parameters = []
    for i, p in enumerate(t.parameters):
        parameters.append({
            'path': p.path, 'scale': p.scale, 'bounds': [p.lower, p.upper],
            'initial': float(r.x0[i]), 'start': float(r.start[i]),
            'fitted': float(best.x[i]),
            'standard_error': _number(r.sd[i]) if r.sd is not None else None,
            'at_bound': r.at_bound[i], 'presets': list(p.presets) if p.presets else None})
    rms = best.rms_log_ratio()
    return {
        'name': t.name, 'source': t.source, 'engine': calibration.engine,
        'parameters': parameters,
        'impact_types': {'matched': best.matched, 'measured': best.measured_types,
                         'all_match': best.feasible},
        'pp': {'values': len(best.pp_residuals()), 'cost': best.pp_cost,
               'rms_log_ratio': rms, 'rms_factor': math.exp(rms) if rms is not None else None},
        'cost': best.cost, 'cells': _cells(best),
        'points': [{'stage': a.stage, 'x': [float(v) for v in a.x], 'cost': a.cost,
                    'pp_cost': a.pp_cost, 'impact_types_matched': a.matched}
                   for a in r.assessments],
        'least_squares': r.least_squares, 'fit': t.fit.model_dump(),
        'cells_computed': calibration.computed, 'cells_reused': calibration.reused,
        'cluster': calibration.cluster, 'wall_s': calibration.wall_s,
        'out': str(calibration.out), 'files': [str(f) for f in calibration.files],
    }


def _value(value: float) -> str:
    return f'{value:.4g}'


def _table(rows: List[List[str]]) -> List[str]:
    widths = [max(len(row[i]) for row in rows if i < len(row)) for i in range(len(rows[0]))]
    return ['  '.join(text.ljust(w) for text, w in zip(row, widths)).rstrip() for row in rows]


def format_text(calibration: Calibration) -> str:
    """Return the text report: the fitted values, the impact types and the per-cell table."""
    t, r, best = calibration.targets, calibration.result, calibration.best
    n_points = len(r.assessments)
    lines = [f'calibration {t.name} ({t.source}): {len(t.cells)} cells, '
             f'{len(t.parameters)} parameter{"s" if len(t.parameters) != 1 else ""}, engine '
             f'{calibration.engine}; {n_points} points evaluated ({calibration.computed} cells '
             f'computed, {calibration.reused} reused) in {format_duration(calibration.wall_s)}'
             + (f' on {calibration.cluster}' if calibration.cluster else '')]
    rows = [['parameter', 'initial', 'start', 'fitted', 'std. error', 'bounds']]
    for i, p in enumerate(t.parameters):
        sd = r.sd[i] if r.sd is not None else None
        rows.append([p.path + (' (scale)' if p.scale else ''), _value(r.x0[i]),
                     _value(r.start[i]), _value(best.x[i]),
                     ('—' if sd is None or not math.isfinite(sd) else _value(sd))
                     + (' (at a bound)' if r.at_bound[i] else ''),
                     f'[{p.lower:g}, {p.upper:g}]'])
    lines += ['  ' + line for line in _table(rows)]
    verdict = 'every one matches' if best.feasible else 'NOT all match'
    lines.append(f'impact types: {best.matched} of {best.measured_types} match ({verdict})')
    rms = best.rms_log_ratio()
    if rms is not None:
        lines.append(f'P-P: rms log ratio {rms:.3f} (a factor {math.exp(rms):.3f}) over '
                     f'{len(best.pp_residuals())} values; sum of squared residuals '
                     f'{best.pp_cost:.4g}')
    ls = r.least_squares
    lines.append(f"least_squares: {ls.get('message', '')} ({ls.get('nfev', 0)} evaluations, "
                 f"{ls.get('njev', 0)} Jacobians)")
    rows = [['#', 'cell', 'band', 'pair', 'measured', 'model', 'ratio', 'residual',
             'impact measured / model']]
    for c in best.cells:
        tc = c.target
        band = (f'{tc.band_hz:g} Hz' if tc.band_hz is not None else 'raw') if c.pp else ''
        impact = ''
        if tc.impact is not None:
            impact = f'{tc.impact} / {c.impact}' + ('' if c.impact_matches else '  MISMATCH')
        else:
            impact = f'— / {c.impact}'
        entries = c.pp or [None]
        for k, res in enumerate(entries):
            head = [str(tc.index), tc.name(), band] if k == 0 else ['', '', '']
            if res is None:
                body = ['', '', '', '', '']
            else:
                body = [res.pair, format_pp(res.measured), format_pp(res.simulated),
                        f'{res.ratio:.3f}', f'{res.residual:+.3f}']
            rows.append(head + body + ([impact] if k == 0 else ['']))
    lines += _table(rows)
    for path in calibration.files:
        lines.append(f'wrote {path}')
    return '\n'.join(lines)


def _yaml_data(value: Any) -> Any:
    """Return ``value`` with plain Python types only (for yaml.safe_dump)."""
    if isinstance(value, dict):
        return {k: _yaml_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_yaml_data(v) for v in value]
    if hasattr(value, 'item'):
        return value.item()
    return value


def write_outputs(calibration: Calibration) -> List[Path]:
    """Write the calibrated presets and ``calibration.json``; return the files written."""
    t, best = calibration.targets, calibration.best
    folder = calibration.out / PRESETS_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    fitted = ', '.join(f'{p.path} = {v:.6g}' for p, v in zip(t.parameters, best.x))
    files = []
    done = set()
    for c, cell in zip(best.cells, best.evaluation.cells):
        preset = c.target.preset
        if preset in done:
            continue
        done.add(preset)
        data = _yaml_data(dict(cell.data))
        data['description'] = (f'{data.get("description", preset)}; calibrated to '
                               f'{t.name}').strip('; ')
        stem = Path(preset).stem if preset.endswith(('.yaml', '.yml')) else preset
        path = folder / f'{stem}.yaml'
        if path in files:  # two preset files of one name in different folders
            path = folder / f'{stem}_{c.target.index}.yaml'
        header = (f'# {preset} calibrated by rattle-sim calibrate {t.source} (engine '
                  f'{calibration.engine}): {fitted}.\n'
                  f'# Impact types: {best.matched} of {best.measured_types} match. A complete '
                  'preset: rattle-sim run --preset ' + str(path) + '\n')
        path.write_text(header + yaml.safe_dump(data, sort_keys=False), encoding='utf-8')
        files.append(path)
    calibration.files = files + [calibration.out / REPORT_FILE]
    (calibration.out / REPORT_FILE).write_text(json.dumps(to_dict(calibration), indent=2),
                                               encoding='utf-8')
    return calibration.files
