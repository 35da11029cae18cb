"""Studies end to end, the layer under the ``study`` and ``design-check`` verbs.

:func:`run` takes a study (a file, a built-in name or a :class:`StudySpec`) to its
results: expand and validate the cells, run them on Dask into the store, draw the
figures.  :func:`run_guidelines` runs the guidelines' studies (reusing what the store
already holds) and judges them; :func:`run_design_check` checks one clutch.
"""

from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
import sys
from typing import List, Optional, TextIO, Tuple, Union

from rattle_sim.studies.cells import Cell, stopper_fraction
from rattle_sim.studies.design_check import assess, design_check_spec, DesignCheck
from rattle_sim.studies.expand import expand
from rattle_sim.studies.guidelines import evaluate, Finding, guideline_studies
from rattle_sim.studies.runner import dask_client, run_study, StudyOutcome
from rattle_sim.studies.spec import builtin_studies, load_study, StudySpec

__all__ = ['StudyRun', 'default_out', 'list_text', 'run', 'run_design_check',
           'run_guidelines', 'summary']

#: Folder that holds each study's output folder by default.
DEFAULT_ROOT = Path('studies')


@dataclass
class StudyRun:
    """A study that ran: its spec, cells, outcome and figures.

    :param spec: the study
    :param cells: its cells, in order
    :param outcome: what the run did (records, counts)
    :param figures: the PNG files written
    """

    spec: StudySpec
    cells: List[Cell]
    outcome: StudyOutcome
    figures: List[Path] = field(default_factory=list)

    def pairs(self) -> List[Tuple[Cell, dict]]:
        """Return ``(cell, record)`` of every cell that has a record."""
        by_index = {r['index']: r for r in self.outcome.records}
        return [(c, by_index[c.index]) for c in self.cells if c.index in by_index]


def default_out(spec: StudySpec) -> Path:
    """Return the default output folder of ``spec``: ``studies/<name>``."""
    return DEFAULT_ROOT / spec.name


def run(study: Union[str, StudySpec], *, out: Union[str, Path, None] = None,
        workers: Optional[int] = None, scheduler: Optional[str] = None, resume: bool = False,
        engine: Optional[str] = None, duration_s: Optional[float] = None,
        stream: Union[TextIO, None] = sys.stderr, plots: bool = True,
        client=None, band_hz: Optional[float] = None,
        method: Optional[str] = None) -> StudyRun:
    """Run a study into its store and draw its figures.

    :param study: a study file path, a built-in study name, or a StudySpec
    :param out: output folder (default ``studies/<name>``)
    :param workers: local worker processes (default: one per core)
    :param scheduler: address of an existing Dask scheduler
    :param resume: reuse the store's finished cells
    :param engine: engine overriding the study's
    :param duration_s: fixed simulated duration per cell [s] overriding the study's
    :param stream: progress output (None: quiet)
    :param plots: draw the figures into ``out``
    :param client: a connected Dask client to use
    :param band_hz: measurement band [Hz] overriding the study's (``options.band_hz``)
    :param method: steady-state method overriding the study's (``options.method``)
    """
    spec = load_study(study) if isinstance(study, str) else study
    cells = expand(spec, engine=engine, duration_s=duration_s, band_hz=band_hz, method=method)
    out = Path(out) if out is not None else default_out(spec)
    outcome = run_study(cells, name=spec.name, out=out, study_text=spec.text, resume=resume,
                        client=client, workers=workers, scheduler=scheduler, stream=stream)
    figures = []
    if plots:
        from rattle_sim.plots.study import plot_study
        figures = plot_study(outcome.records, out, name=spec.name)
    return StudyRun(spec, cells, outcome, figures)


def run_guidelines(study: Optional[str] = None, *, out: Union[str, Path, None] = None,
                   workers: Optional[int] = None, scheduler: Optional[str] = None,
                   engine: Optional[str] = None, duration_s: Optional[float] = None,
                   stream: Union[TextIO, None] = sys.stderr, plots: bool = True,
                   client=None, band_hz: Optional[float] = None,
                   method: Optional[str] = None) -> Tuple[List[Finding], List[StudyRun]]:
    """Run the guidelines' studies (or only ``study``) and judge the five guidelines.

    Stored results are reused (as with ``--resume``).  With one ``study`` its results go to
    ``out`` (default ``studies/<name>``); otherwise each study goes to ``<out>/<name>``
    (default ``studies/<name>``).

    :param client: a connected Dask client to use (else one is made and closed)
    :return: the findings and the study runs
    """
    names = [study] if study else guideline_studies()
    specs = [load_study(name) for name in names]
    for spec in specs:  # every study is validated before a cluster starts
        expand(spec, engine=engine, duration_s=duration_s, band_hz=band_hz, method=method)
    runs = []
    with (nullcontext(client) if client is not None else
          dask_client(workers=workers, scheduler=scheduler)) as connected:
        for spec in specs:
            target = (Path(out) if out is not None else default_out(spec)) if study else (
                (Path(out) if out is not None else DEFAULT_ROOT) / spec.name)
            runs.append(run(spec, out=target, resume=True, engine=engine,
                            duration_s=duration_s, stream=stream, plots=plots,
                            client=connected, band_hz=band_hz, method=method))
    findings = evaluate({r.spec.name: r.pairs() for r in runs})
    return findings, runs


def run_design_check(preset: str, *, out: Union[str, Path, None] = None,
                     workers: Optional[int] = None, scheduler: Optional[str] = None,
                     resume: bool = False, engine: Optional[str] = None,
                     duration_s: Optional[float] = None,
                     stream: Union[TextIO, None] = sys.stderr,
                     plots: bool = True, band_hz: Optional[float] = None,
                     method: Optional[str] = None) -> Tuple[DesignCheck, StudyRun]:
    """Check a clutch (a preset name or file): run its check study and assess it."""
    spec = design_check_spec(preset)
    study = run(spec, out=out, workers=workers, scheduler=scheduler, resume=resume,
                engine=engine, duration_s=duration_s, stream=stream, plots=plots,
                band_hz=band_hz, method=method)
    return assess(study.pairs(), preset=preset), study


def list_text() -> str:
    """Return the built-in studies, one per line: name and description."""
    studies = builtin_studies()
    width = max(len(name) for name in studies)
    return '\n'.join(f'{name:{width}s}  {text}' for name, text in studies.items())


def _value(value) -> str:
    if isinstance(value, float):
        return f'{value:g}'
    return 'null' if value is None else str(value)


def summary(study: StudyRun) -> str:
    """Return the cells of a study run as a text table, after a one-line header."""
    o = study.outcome
    varied = [k for k in _varied_keys(o.records)]
    lines = [f'study {study.spec.name}: {o.total} cells, {o.computed} computed, '
             f'{o.reused} reused, {o.failed} failed, in {o.wall_s:.1f} s'
             + (f' ({o.cluster})' if o.cluster else '') + f'; results in {o.out}']
    gearbox = _gearbox_labels(o.records)
    if gearbox:  # a gearbox of the preset's own: P-P and impact per pair, * the engaged one
        pairs = [f'{label} P-P impact' for label in gearbox]
        header = ['#', 'condition', 'rpm'] + varied + ['gear'] + pairs + ['stopper']
    else:
        header = ['#', 'condition', 'rpm'] + varied + ['engaged P-P', 'impact', 'unloaded P-P',
                                                       'impact', 'stopper']
    rows, errors = [header], ['']
    for r in o.records:
        inputs = r['inputs']
        row = [str(r['index']), inputs['condition'], f"{inputs['rpm']:g}"]
        row += [_value((r.get('scales') or {}).get(k, inputs.get(k))) for k in varied]
        errors.append(f"failed: {r['error']}" if r.get('error') else '')
        if r.get('error'):
            row += [''] * (len(header) - len(row))
        elif gearbox:
            stop = stopper_fraction(r)
            row += [r['gear']] + [
                f"{_pp(r['pairs'][label])} {r['pairs'][label]['impact']}"
                + ('*' if label == r['gear'] else '') if label in r['pairs'] else ''
                for label in gearbox] + ['' if stop is None else f'{100.0 * stop:.0f} %']
        else:
            stop = stopper_fraction(r)
            row += [_pp(r['engaged']), r['engaged']['impact'], _pp(r['unloaded']),
                    r['unloaded']['impact'], '' if stop is None else f'{100.0 * stop:.0f} %']
        rows.append(row)
    widths = [max(len(row[i]) for row in rows if i < len(row)) for i in range(len(header))]
    for row, error in zip(rows, errors):
        lines.append(('  '.join(text.ljust(w) for text, w in zip(row, widths)).rstrip() + '  '
                      + error).rstrip())
    for path in study.figures:
        lines.append(f'figure: {path}')
    return '\n'.join(lines)


def _gearbox_labels(records: list) -> list:
    """Return the pairs' labels of a gearbox's records, in order (none: the paper's pairs)."""
    labels = {}
    for r in records:
        if not r.get('error') and isinstance(r.get('pairs'), dict):
            labels.update(dict.fromkeys(r['pairs']))
    return list(labels)


def _pp(gear: dict) -> str:
    """Return a pair's P-P for the table, with its band-limited P-P in parentheses."""
    text = f"{gear['pp_acceleration_m_s2']:.4g}"
    banded = gear.get('pp_band_limited_m_s2')
    return text if banded is None else f'{text} ({banded:.4g})'


def _varied_keys(records) -> List[str]:
    from rattle_sim.plots.study import varied
    return varied([r for r in records if 'inputs' in r])
