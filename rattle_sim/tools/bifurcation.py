"""``rattle-sim continue``: a preset's periodic orbit over a parameter, table and diagram.

The parameter is the engine speed (``rpm``) or any number of the merged preset
data addressed by a path in the study-file syntax (``clutch.hysteresis_kgfm[3]``,
in the preset's own units).  :func:`family` turns it into the scenarios along the
parameter, :func:`format_branch` into the table, :func:`plot_branch` into the
bifurcation diagram: P-P of both gear pairs and the contact margin against the
parameter, stable orbits drawn solid and unstable ones dashed, the events marked.
"""

from functools import lru_cache
from pathlib import Path
from typing import Callable, Union

from matplotlib.figure import Figure
import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.figures import save_figure
from rattle_sim.model.presets import load_preset, Preset
from rattle_sim.model.scenario import build_scenario
from rattle_sim.orbits.continuation import Branch
from rattle_sim.solve.trace import format_pp

__all__ = ['default_plot_path', 'family', 'format_branch', 'plot_branch', 'run_style']

#: Figure resolution [dots per inch].
DPI = 110

#: Scenarios kept per family (the corrector returns to its last few values).
CACHED_SCENARIOS = 16

#: Marker of each event kind on the diagram.
EVENT_MARKERS = {'grazing': 'v', 'fold': 's', 'period-doubling': 'D', 'neimark-sacker': 'o',
                 'stability-jump': 'x'}


def _speed_range(preset: Preset) -> tuple:
    engine, drags = preset.engine_map().speed_range, preset.drag_table().speed_range
    return max(engine[0], drags[0]), min(engine[1], drags[1])


def family(preset: Union[str, Preset], condition: str, parameter: str, *, start: float,
           stop: float, rpm: Union[float, None] = None,
           damping_ratio: Union[float, None] = None,
           inertia_reading: str = 'corrected') -> Callable[[float], object]:
    """Return the scenarios of ``preset`` along ``parameter`` (a function of its value).

    :param preset: a preset name, file or loaded preset
    :param condition: ``wot`` or ``coast``
    :param parameter: ``rpm`` or a preset path (study-file syntax), in the preset's units
    :param start: the first value (checked here)
    :param stop: the last value (checked here)
    :param rpm: the engine speed of a preset-path family [rev/min] (default 1800 for wot,
        3000 for coast); not with ``rpm`` as the parameter
    :param damping_ratio: damping ratio zeta, or None for the preset's
    :param inertia_reading: ``corrected`` or ``as_printed``
    :raises ParameterError: naming ``--param``, ``--from``, ``--to`` or ``--rpm`` and the value
    """
    from rattle_sim.studies.cells import preset_from_data
    from rattle_sim.studies.paths import get_path, parse_path, PathError, set_path
    if start == stop:
        raise ParameterError('--to', stop, 'must differ from --from (an empty range)')
    base = preset if isinstance(preset, Preset) else load_preset(
        preset, inertia_reading=inertia_reading)
    if parameter == 'rpm':
        if rpm is not None:
            raise ParameterError('--rpm', rpm, 'give --rpm only with a preset path as --param '
                                 '(here the engine speed is the parameter)')
        lo, hi = _speed_range(base)
        for field, value in (('--from', start), ('--to', stop)):
            if not lo - 1e-9 <= value <= hi + 1e-9:
                raise ParameterError(field, value, f'outside the torque and drag tables of '
                                     f'{base.name} [{lo:g}, {hi:g}] rpm (it would be clamped)')

        @lru_cache(maxsize=CACHED_SCENARIOS)
        def at_speed(value: float):
            return build_scenario(base, condition, float(value), damping_ratio=damping_ratio)
        return at_speed
    try:
        parts = parse_path(parameter)
        current = get_path(base.data, parts)
    except PathError as exc:
        raise ParameterError('--param', parameter, f'{exc} (in {base.name})') from None
    if isinstance(current, bool) or not isinstance(current, (int, float)):
        raise ParameterError('--param', parameter, f'must address a number of {base.name}, '
                             f'found {current!r}')
    speed = rpm if rpm is not None else (1800.0 if condition == 'wot' else 3000.0)
    lo, hi = _speed_range(base)
    if not lo - 1e-9 <= speed <= hi + 1e-9:
        raise ParameterError('--rpm', speed, f'outside the torque and drag tables of '
                             f'{base.name} [{lo:g}, {hi:g}] rpm')

    @lru_cache(maxsize=CACHED_SCENARIOS)
    def at_value(value: float):
        varied = preset_from_data(base.name, set_path(base.data, parts, float(value)),
                                  base.inertia_reading)
        return build_scenario(varied, condition, float(speed), damping_ratio=damping_ratio)
    for field, value in (('--from', start), ('--to', stop)):
        try:
            at_value(float(value))
        except ParameterError as exc:
            raise ParameterError(field, value, f'{exc.reason} ({exc.field} of '
                                 f'{base.name})') from None
    return at_value


def default_plot_path(preset: str, condition: str, parameter: str) -> Path:
    """Return ``continuation/<preset>_<condition>_<parameter>.png`` (path characters tamed)."""
    name = Path(str(preset)).stem
    tame = ''.join(c if c.isalnum() or c in '-_' else '_' for c in parameter).strip('_')
    return Path('continuation') / f'{name}_{condition}_{tame}.png'


def format_branch(branch: Branch, *, title: str = '') -> str:
    """Return the text table of a branch: one line per orbit, then the events."""
    lines = [title] if title else []
    lines.append(f"{branch.parameter:>24s}  {'engaged P-P':>11s} {'unloaded P-P':>12s}  "
                 f"{'impact':12s} {'margin':>8s} {'|mu|max':>8s} {'decay [s]':>9s}  stability")
    for p in branch.points:
        pp = p.pp or (None, None)
        o = p.orbit
        decay = f'{o.decay_s:9.3f}' if np.isfinite(o.decay_s) else f"{'-':>9s}"
        lines.append(f'{p.value:24.6g}  {format_pp(pp[0]):>11s} {format_pp(pp[1]):>12s}  '
                     f'{(p.impact or "-"):12s} {p.contact_margin:8.4f} '
                     f'{o.max_multiplier:8.5f} {decay}  '
                     f'{"stable" if p.stable else "UNSTABLE"}')
    if branch.events:
        lines.append('events:')
        for e in branch.events:
            lines.append(f'  {e.kind} at {branch.parameter} = {e.value:.6g}: {e.detail} '
                         f'(between {e.bracket[0]:.6g} and {e.bracket[1]:.6g})')
    else:
        lines.append('events: none (no grazing, no multiplier crossing the unit circle)')
    if branch.stopped:
        lines.append(f'stopped: {branch.stopped}')
    lines.append(f'{len(branch.points)} orbits, {branch.evaluations} period-map evaluations, '
                 f'{branch.wall_s:.2f} s')
    return '\n'.join(lines)


def _runs(points: list) -> list:
    """Return consecutive runs of points with the same stability.

    Each run after the first starts with the last point of the run before (so that the
    curve stays connected); its own stability is that of its other points.
    """
    runs, current = [], []
    for p in points:
        if current and current[-1].stable != p.stable:
            runs.append(current)
            current = [current[-1]]
        current.append(p)
    if current:
        runs.append(current)
    return runs


def run_style(run: list) -> str:
    """Return the line style of a run of :func:`_runs`: solid if stable, dashed if not.

    The run's own stability is its last point's: its first may be the previous run's last.
    """
    return '-' if run[-1].stable else '--'


def plot_branch(branch: Branch, path: Union[str, Path], *, title: str = '') -> Path:
    """Draw the bifurcation diagram of a branch as a PNG; return its path.

    Top: P-P of both gear pairs (log scale); bottom: each mesh's contact margin relative
    to its static one (0: grazing, negative: out of contact). Solid: stable orbits,
    dashed: unstable; events marked and labelled.
    """
    fig = Figure(figsize=(8.5, 6.5), dpi=DPI)
    ax_pp, ax_m = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    colors = {'engaged': 'tab:blue', 'unloaded': 'tab:red'}
    names = [m.name for m in branch.points[0].margins] if branch.points else []
    mesh_colors = dict(zip(names, ('tab:green', 'tab:purple', 'tab:orange', 'tab:brown')))
    for run in _runs(branch.points):
        style = run_style(run)
        x = [p.value for p in run]
        if all(p.pp for p in run):
            for i, pair in enumerate(('engaged', 'unloaded')):
                ax_pp.plot(x, [p.pp[i] for p in run], style, color=colors[pair], marker='.',
                           markersize=4)
        for name in names:
            ax_m.plot(x, [next(m.relative for m in p.margins if m.name == name) for p in run],
                      style, color=mesh_colors[name], marker='.', markersize=4)
    for pair in ('engaged', 'unloaded'):
        ax_pp.plot([], [], '-', color=colors[pair], label=f'{pair} P-P')
    for name in names:
        ax_m.plot([], [], '-', color=mesh_colors[name], label=name)
    ax_pp.plot([], [], '-', color='0.3', label='stable')
    ax_pp.plot([], [], '--', color='0.3', label='unstable')
    values = [p.value for p in branch.points]
    span = (max(values) - min(values)) if values else 0.0
    labelled = []  # (parameter, level) of the labels drawn: close events step down
    for e in branch.events:
        marker = EVENT_MARKERS.get(e.kind, 'x')
        near = [level for value, level in labelled if abs(value - e.value) < 0.08 * span]
        level = max(near) + 1 if near else 0
        labelled.append((e.value, level))
        for ax in (ax_pp, ax_m):
            ax.axvline(e.value, color='0.5', linewidth=0.8, linestyle=':')
        if e.point.pp:
            ax_pp.plot([e.value] * 2, e.point.pp, marker, color='k', markersize=7)
        ax_m.plot([e.value], [e.point.contact_margin], marker, color='k', markersize=7)
        ax_pp.annotate(f'{e.kind}\n{e.value:.5g}', (e.value, 1.0),
                       xycoords=('data', 'axes fraction'), xytext=(3, -3 - 22 * level),
                       textcoords='offset points', va='top', fontsize=8)
    ax_pp.set_yscale('log')
    ax_pp.set_ylabel('P-P relative mesh acceleration [m/s²]')
    ax_pp.grid(True, which='both', alpha=0.3)
    ax_pp.legend(fontsize=8, loc='best')
    ax_m.axhline(0.0, color='k', linewidth=0.8)
    ax_m.set_ylabel('contact margin / static')
    ax_m.set_xlabel(branch.parameter)
    margins = [p.contact_margin for p in branch.points if np.isfinite(p.contact_margin)]
    if margins and min(margins) < -2.0:
        ax_m.set_yscale('symlog', linthresh=1.0)
    ax_m.grid(True, alpha=0.3)
    ax_m.legend(fontsize=8, loc='best')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
