"""Figures of a study, saved as PNG: the rattle map and one-factor curves.

* **Rattle map** (a gearbox of the preset's own: one per pair, coloured by that pair's
  P-P, shaped by its impact type): engine speed across, one row per combination of the other
  varied inputs (a parameter value, or a preset), one panel per condition;
  each cell is a marker coloured by the unloaded pair's P-P acceleration on a
  log scale, its shape giving the cell's impact type.
* **One-factor curves**: P-P of the engaged and the unloaded pair against one
  varied input, one curve per operating point (condition and speed), the marker
  shape giving that pair's impact type.

Plotting reads records (as the store keeps them) and nothing else; figures use
matplotlib's object API (no pyplot state).
"""

import json
import math
from pathlib import Path
import re
from typing import Any, Dict, List, Sequence, Tuple, Union

from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from rattle_sim.plots.files import save_figure

__all__ = ['gearbox_pairs', 'IMPACT_MARKERS', 'plot_one_factor', 'plot_rattle_map',
           'plot_study', 'varied']

#: Figure resolution [dots per inch].
DPI = 110

#: Marker per impact type.
IMPACT_MARKERS = {'no-impact': 'o', 'single-sided': '^', 'double-sided': 'X'}

#: Inputs that are the operating point, not a design variable.
_POINT_KEYS = ('condition', 'rpm')

#: Most curves drawn in one one-factor panel.
MAX_CURVES = 12


def _metrics(record: dict, gear: str) -> dict:
    """Return a pair's metrics: ``pairs.<gear>`` of a gearbox's record, else ``<gear>``."""
    pairs = record.get('pairs')
    if isinstance(pairs, dict) and gear in pairs:
        return pairs[gear] or {}
    return record.get(gear) or {}


def _pp(record: dict, gear: str) -> Union[float, None]:
    value = _metrics(record, gear).get('pp_acceleration_m_s2')
    return value if isinstance(value, (int, float)) and value > 0 else None


def gearbox_pairs(records: Sequence[dict]) -> List[str]:
    """Return the pairs of a gearbox's records, in order (none for the paper's presets)."""
    labels: Dict[str, None] = {}
    for r in records:
        if isinstance(r.get('pairs'), dict):
            labels.update(dict.fromkeys(r['pairs']))
    return list(labels)


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:g}'
    if value is None:
        return 'none'
    return value if isinstance(value, str) else json.dumps(value)


def _x_of(record: dict, key: str) -> Any:
    """Return the plotted coordinate of ``key``: a scale axis plots its factor."""
    scales = record.get('scales') or {}
    return scales[key] if key in scales else record['inputs'].get(key)


def varied(records: Sequence[dict]) -> List[str]:
    """Return the input keys that take more than one value (rpm and condition excluded)."""
    keys: Dict[str, set] = {}
    for record in records:
        for key in record['inputs']:
            if key not in _POINT_KEYS:
                keys.setdefault(key, set()).add(json.dumps(_x_of(record, key), sort_keys=True))
    return [k for k, values in keys.items() if len(values) > 1]


def _short_key(key: str) -> str:
    """Return the last key of a path with its indices: ``hysteresis_kgfm[1]``."""
    return key.rsplit('.', 1)[-1]


def _label(record: dict, keys: Sequence[str]) -> str:
    parts = []
    for key in keys:
        value = _text(_x_of(record, key))
        if key == 'base':
            parts.append(value)
        elif key in (record.get('scales') or {}):
            parts.append(f'{_short_key(key)} x{value}')
        else:
            parts.append(f'{_short_key(key)}={value}')
    return ', '.join(parts) or str(record['inputs'].get('base', ''))


def _impact_legend(fig: Figure) -> None:
    handles = [Line2D([], [], linestyle='', marker=m, color='0.3', markersize=7, label=name)
               for name, m in IMPACT_MARKERS.items()]
    fig.legend(handles=handles, fontsize=8, loc='outside lower center', ncols=len(handles))


def plot_rattle_map(records: Sequence[dict], path: Union[str, Path], *, title: str = '',
                    rows: Union[Sequence[str], None] = None,
                    pair: Union[str, None] = None) -> Path:
    """Draw the rattle map: rows (parameter values or presets) against engine speed.

    :param records: finished cell records
    :param path: output PNG path
    :param title: figure title
    :param rows: the input keys that label the rows (default: every varied input)
    :param pair: the gear pair whose P-P colours and whose impact type shapes each cell
        (a gearbox's pair by name); None: the unloaded pair's P-P and the cell's impact
    """
    gear = pair or 'unloaded'
    records = [r for r in records if _pp(r, gear) is not None]
    keys = varied(records) if rows is None else list(rows)
    labels = []
    for r in records:
        label = _label(r, keys)
        if label not in labels:
            labels.append(label)
    present = {r['inputs']['condition'] for r in records}
    conditions = [c for c in ('wot', 'coast') if c in present]
    values = [_pp(r, gear) for r in records]
    norm = LogNorm(vmin=min(values), vmax=max(max(values), min(values) * 10.0))
    fig = Figure(figsize=(5.0 * len(conditions) + 3.0, 1.5 + 0.42 * max(len(labels), 3)),
                 dpi=DPI, layout='constrained')
    axes = fig.subplots(1, len(conditions), squeeze=False, sharey=True)[0]
    mappable = None
    for ax, condition in zip(axes, conditions):
        for impact, marker in IMPACT_MARKERS.items():
            chosen = [r for r in records if r['inputs']['condition'] == condition and
                      (_metrics(r, pair).get('impact') if pair else r.get('impact')) == impact]
            if not chosen:
                continue
            mappable = ax.scatter([r['inputs']['rpm'] for r in chosen],
                                  [labels.index(_label(r, keys)) for r in chosen],
                                  c=[_pp(r, gear) for r in chosen], norm=norm,
                                  cmap='viridis', marker=marker, s=90, edgecolors='0.2',
                                  linewidths=0.5)
        ax.set_title(condition)
        ax.set_xlabel('engine speed [rpm]')
        ax.set_yticks(range(len(labels)), labels, fontsize=8)
        ax.set_ylim(-0.6, len(labels) - 0.4)
        ax.grid(True, alpha=0.3)
    _impact_legend(fig)
    if mappable is not None:
        bar = fig.colorbar(mappable, ax=list(axes), pad=0.02)
        bar.set_label(f'{gear} pair P-P [m/s²]')
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in values)


def plot_one_factor(records: Sequence[dict], key: str, path: Union[str, Path], *,
                    title: str = '') -> Path:
    """Draw P-P of both gear pairs against input ``key``, one curve per operating point.

    Other varied inputs split the curves too.  A scale axis is drawn against its factor;
    an input with non-numeric values (a mapping, a list, none) is drawn as categories.

    :param records: finished cell records
    :param key: the input on the x axis (an axis path, ``base`` or ``damping_ratio``)
    :param path: output PNG path
    :param title: figure title
    """
    records = [r for r in records if _pp(r, 'unloaded') is not None]
    others = [k for k in varied(records) if k != key]
    xs = [_x_of(r, key) for r in records]
    numeric = _numeric(xs)
    categories: List[str] = []
    if not numeric:
        for x in xs:
            if _text(x) not in categories:
                categories.append(_text(x))
    curves: Dict[Tuple, List[dict]] = {}  # at most MAX_CURVES are drawn
    for r in records:
        point = (r['inputs']['condition'], r['inputs']['rpm'], _label(r, others) if others
                 else '')
        curves.setdefault(point, []).append(r)
    fig = Figure(figsize=(11, 4.6), dpi=DPI, layout='constrained')
    axes = fig.subplots(1, 2, sharex=True)
    for ax, gear in zip(axes, ('engaged', 'unloaded')):
        for n, ((condition, rpm, other), chosen) in enumerate(sorted(curves.items())):
            if n >= MAX_CURVES:
                break
            chosen = sorted(chosen, key=lambda r: _x_of(r, key) if numeric
                            else categories.index(_text(_x_of(r, key))))
            x = [(_x_of(r, key) if numeric else categories.index(_text(_x_of(r, key))))
                 for r in chosen]
            y = [_pp(r, gear) or float('nan') for r in chosen]
            line, = ax.plot(x, y, linewidth=1.0,
                            linestyle='-' if condition == 'wot' else '--',
                            label=f'{condition} {rpm:g} rpm' + (f', {other}' if other else ''))
            for xi, yi, r in zip(x, y, chosen):
                impact = _metrics(r, gear).get('impact')
                ax.plot([xi], [yi], linestyle='', marker=IMPACT_MARKERS.get(impact, 's'),
                        color=line.get_color(), markersize=7, markeredgecolor='0.2',
                        markeredgewidth=0.5)
        ax.set_yscale('log')
        ax.set_title(f'{gear} pair')
        ax.set_ylabel('P-P acceleration [m/s²]')
        scale = any(key in (r.get('scales') or {}) for r in records)
        ax.set_xlabel(f'scale of {key}' if scale else key)
        if not numeric:
            ax.set_xticks(range(len(categories)), categories, rotation=20, ha='right',
                          fontsize=8)
        ax.grid(True, which='both', alpha=0.3)
    axes[0].legend(fontsize=7, loc='best')
    _impact_legend(fig)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def _curves(records: Sequence[dict], key: str) -> int:
    others = [k for k in varied(records) if k != key]
    return len({(r['inputs']['condition'], r['inputs']['rpm'],
                 _label(r, others) if others else '') for r in records})


def _slug(key: str) -> str:
    return re.sub(r'[^A-Za-z0-9]+', '_', key).strip('_') or 'input'


def plot_study(records: Sequence[dict], out: Union[str, Path], *, name: str = '') -> List[Path]:
    """Draw a study's figures into ``out``; return their paths.

    A rattle map when a condition spans two speeds or more; a one-factor plot for each
    varied input.

    :param records: the study's records (errored cells are left out)
    :param out: output folder
    :param name: study name, for titles
    """
    pairs = gearbox_pairs([r for r in records if not r.get('error')])
    if pairs:  # a gearbox of the preset's own: a rattle map per pair
        return _plot_gearbox(records, out, pairs, name)
    records = [r for r in records if not r.get('error') and _pp(r, 'unloaded') is not None]
    if not records:
        return []
    paths = []
    speeds: Dict[str, set] = {}
    for r in records:
        speeds.setdefault(r['inputs']['condition'], set()).add(r['inputs']['rpm'])
    if any(len(s) >= 2 for s in speeds.values()):
        paths.append(plot_rattle_map(records, Path(out) / 'rattle_map.png',
                                     title=f'{name}: unloaded pair P-P and impact type'))
    for key in varied(records):
        if _curves(records, key) > MAX_CURVES:
            continue  # too many operating points for one panel: the rattle map shows them
        paths.append(plot_one_factor(records, key, Path(out) / f'one_factor_{_slug(key)}.png',
                                     title=f'{name}: P-P against {key}'))
    return paths


def _plot_gearbox(records: Sequence[dict], out: Union[str, Path], pairs: Sequence[str],
                  name: str) -> List[Path]:
    """Draw a gearbox study's rattle map per pair (``rattle_map_<pair>.png``)."""
    records = [r for r in records if not r.get('error')]
    paths = []
    for pair in pairs:
        chosen = [r for r in records if _pp(r, pair) is not None]
        if chosen:
            paths.append(plot_rattle_map(chosen, Path(out) / f'rattle_map_{_slug(pair)}.png',
                                         title=f'{name}: {pair} pair P-P and impact type',
                                         pair=pair))
    return paths
