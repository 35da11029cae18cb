"""The bifurcation diagram of a continued branch (``rattle-sim continue``).

P-P of both gear pairs and the contact margin against the parameter, stable
orbits drawn solid and unstable ones dashed, the events marked and labelled.
"""

from pathlib import Path
from typing import Union

from matplotlib.figure import Figure
import numpy as np

from rattle_sim.orbits.continuation import Branch
from rattle_sim.plots.files import save_figure

__all__ = ['EVENT_MARKERS', 'plot_branch', 'run_style']

#: Figure resolution [dots per inch].
DPI = 110

#: Marker of each event kind on the diagram.
EVENT_MARKERS = {'grazing': 'v', 'fold': 's', 'period-doubling': 'D', 'neimark-sacker': 'o',
                 'stability-jump': 'x'}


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
    labels = branch.points[0].labels if branch.points else ('engaged', 'unloaded')
    colors = dict(zip(labels, ('tab:blue', 'tab:red') if len(labels) == 2 else
                      [f'C{i}' for i in range(len(labels))]))
    names = [m.name for m in branch.points[0].margins] if branch.points else []
    mesh_colors = dict(zip(names, ('tab:green', 'tab:purple', 'tab:orange', 'tab:brown')
                           if len(names) <= 4 else [f'C{i}' for i in range(len(names))]))
    for run in _runs(branch.points):
        style = run_style(run)
        x = [p.value for p in run]
        if all(p.pp for p in run):
            for i, pair in enumerate(labels):
                ax_pp.plot(x, [p.pp[i] for p in run], style, color=colors[pair], marker='.',
                           markersize=4)
        for name in names:
            ax_m.plot(x, [next(m.relative for m in p.margins if m.name == name) for p in run],
                      style, color=mesh_colors[name], marker='.', markersize=4)
    for pair in labels:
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
            ax_pp.plot([e.value] * len(e.point.pp), e.point.pp, marker, color='k',
                       markersize=7)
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
