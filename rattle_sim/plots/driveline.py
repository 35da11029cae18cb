"""Figures in the style of the paper: modes and mobility (Fig. 5), rattle runs (Figs. 7, 14).

Plotting is a separate step over data returned by the analyses; figures are
drawn with matplotlib's object API (no global pyplot state) and saved as PNG.
"""

from pathlib import Path
from typing import Mapping, Sequence, Union

from matplotlib.figure import Figure
import numpy as np

from rattle_sim.model import units
from rattle_sim.model.linear import Modes
from rattle_sim.plots.files import save_figure
from rattle_sim.solve.trace import SampleLayout

__all__ = ['plot_clutch_curve', 'plot_modes', 'plot_rattle']

#: Figure resolution [dots per inch].
DPI = 110


def plot_modes(modes: Modes, frequencies_hz: np.ndarray, mobilities: Mapping[str, np.ndarray],
               path: Union[str, Path], *, title: str = '') -> Path:
    """Draw mode shapes (a) and the mobility at each loose gear (b), as in Fig. 5.

    :param modes: the linear modes
    :param frequencies_hz: mobility frequencies [Hz]
    :param mobilities: ``{response inertia: complex mobility at those frequencies
        [rad/(s·N·m)]}``, one curve each (the paper's: ``unloaded_gear`` alone)
    :param path: output PNG path
    :param title: figure title
    """
    fig = Figure(figsize=(11, 4.5), dpi=DPI)
    ax_a, ax_b = fig.subplots(1, 2)
    x = np.arange(len(modes.inertia_names))
    for i, f in enumerate(modes.frequencies_hz):
        label = f'{f:.1f} Hz ({modes.dominant_coupling(i)})'
        ax_a.plot(x, modes.shapes[:, i], marker='o', label=label)
    ax_a.set_xticks(x, modes.inertia_names, rotation=30, ha='right')
    ax_a.set_ylabel('normalised mode shape')
    ax_a.set_title('(a) mode shapes')
    ax_a.axhline(0.0, color='0.6', linewidth=0.8)
    ax_a.legend(fontsize=7)
    for inertia, values in mobilities.items():
        ax_b.loglog(frequencies_hz, np.abs(values), label=inertia.replace('_', ' '))
    for f in modes.frequencies_hz:
        if f > frequencies_hz[0]:
            ax_b.axvline(f, color='0.8', linewidth=0.8, linestyle=':')
    ax_b.set_xlabel('frequency [Hz]')
    ax_b.set_ylabel('|Y| [rad/(s N m)]')
    if len(mobilities) == 1:
        ax_b.set_title(f"(b) mobility at the {next(iter(mobilities)).replace('_', ' ')}")
    else:
        ax_b.set_title('(b) mobility at the loose gears')
        ax_b.legend(fontsize=7)
    ax_b.grid(True, which='both', alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_rattle(rows: np.ndarray, layout: SampleLayout, half_backlash: Sequence[float],
                path: Union[str, Path], *, title: str = '') -> Path:
    """Draw a run as in Figs. 7 and 14: clutch torque loop and gear relative motions.

    (a) clutch torque against clutch twist; (b) engaged and (c) unloaded
    relative displacement against time, with the backlash limits +-b/2.

    :param rows: sample rows (see :class:`SampleLayout`)
    :param layout: their column layout
    :param half_backlash: b/2 of the engaged and unloaded meshes [m]
    :param path: output PNG path
    :param title: figure title
    """
    clutch = layout.roles.get('damper', layout.roles['clutch'])
    fig = Figure(figsize=(12, 4.2), dpi=DPI)
    ax_a, ax_b, ax_c = fig.subplots(1, 3)
    twist = np.degrees(rows[:, layout.column(clutch, 'delta')])
    torque = rows[:, layout.column(clutch, 'force')]
    ax_a.plot(twist, torque, linewidth=0.6)
    ax_a.set_xlabel(f'{clutch} twist [deg]')
    ax_a.set_ylabel('clutch torque T_C [N m]')
    ax_a.set_title('(a) clutch torque')
    ax_a.grid(True, alpha=0.3)
    t = rows[:, 0]
    loose = layout.roles.get('unloaded_mesh', layout.roles['engaged_mesh'])  # none: engaged
    for ax, mesh, hb, label in ((ax_b, layout.roles['engaged_mesh'], half_backlash[0],
                                 '(b) engaged pair'),
                                (ax_c, loose, half_backlash[1], '(c) unloaded pair'
                                 if loose == 'unloaded_mesh' else f'(c) {loose}')):
        ax.plot(t, rows[:, layout.column(mesh, 'delta')] * 1e3, linewidth=0.6)
        for level in (hb, -hb):
            ax.axhline(level * 1e3, color='red', linestyle=':', linewidth=1.0)
        ax.set_xlabel('time [s]')
        ax.set_ylabel('relative displacement [mm]')
        ax.set_title(label)
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_tip_out(traces: Sequence[tuple], path: Union[str, Path], *, title: str = '') -> Path:
    """Draw the unloaded pair around a tip-out, one row per run, as in Fig. 13.

    Left its relative displacement with the backlash limits +-b/2 (impacts where it
    reaches them), right its relative acceleration; a dashed line marks the tip-out.

    :param traces: per run ``(label, t_tip [s], t [s], displacement [m], acceleration
        [m/s²], backlash b [m] or None)``
    :param path: output PNG path
    :param title: figure title
    """
    fig = Figure(figsize=(12, 2.8 * len(traces) + 0.6), dpi=DPI)
    axes = np.atleast_2d(fig.subplots(len(traces), 2, squeeze=False))
    for (label, t_tip, t, delta, accel, backlash), (ax_d, ax_a) in zip(traces, axes):
        ax_d.plot(t, delta * 1e3, linewidth=0.6)
        if backlash:
            for level in (0.5 * backlash, -0.5 * backlash):
                ax_d.axhline(level * 1e3, color='red', linestyle=':', linewidth=1.0)
        ax_a.plot(t, accel, linewidth=0.5)
        for ax, unit in ((ax_d, 'relative displacement [mm]'),
                         (ax_a, 'relative acceleration [m/s^2]')):
            ax.axvline(t_tip, color='black', linestyle='--', linewidth=0.8)
            ax.set_ylabel(unit)
            ax.set_title(f'{label}: unloaded pair')
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('time [s] (dashed: the tip-out)')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_clutch_curve(law, path: Union[str, Path], *, title: str = '') -> Path:
    """Draw a clutch damper's torque curve and hysteresis loop, as in Fig. 2."""
    fig = Figure(figsize=(6, 4.2), dpi=DPI)
    ax = fig.subplots()
    lo = -(law.negative_angles[-1] * 1.15 + 0.01)
    hi = law.positive_angles[-1] * 1.15 + 0.01
    delta = np.linspace(lo, hi, 2001)
    for rate, style in ((1.0, '-'), (-1.0, '--')):
        ax.plot(np.degrees(delta), units.nm_to_kgfm(law.torque(delta, rate)), style,
                linewidth=1.0, label='loading' if rate > 0 else 'unloading')
    ax.set_xlabel('twist [deg]')
    ax.set_ylabel('torque [kgf m]')
    ax.grid(True, alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)
