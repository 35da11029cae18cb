"""A preset's periodic orbit over a parameter: the family of scenarios, and the table.

The parameter is the engine speed (``rpm``) or any number of the merged preset
data addressed by a path in the study-file syntax (``clutch.hysteresis_kgfm[3]``,
in the preset's own units); as in a study, a path into an optional block creates the
key the preset lacks (``gearbox.pairs[4].backlash_mm``, which defaults to
``gear_mesh.backlash_mm``).  :func:`family` turns it into the scenarios along the
parameter (for :func:`rattle_sim.orbits.continuation.continue_orbit`),
:func:`format_branch` a branch into the table; the diagram is
:func:`rattle_sim.plots.branch.plot_branch`.
"""

from functools import lru_cache
from pathlib import Path
from typing import Callable, Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.model.conditions import DEFAULT_RPM
from rattle_sim.model.paths import effective_value, parse_path, PathError, set_path
from rattle_sim.model.presets import load_preset, Preset, preset_from_data
from rattle_sim.model.scenario import build_scenario
from rattle_sim.orbits.continuation import Branch
from rattle_sim.solve.trace import format_pp

__all__ = ['default_plot_path', 'family', 'format_branch']

#: Scenarios kept per family (the corrector returns to its last few values).
CACHED_SCENARIOS = 16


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
        current = effective_value(base.data, parts)  # a key an optional block lacks: created
    except PathError as exc:
        raise ParameterError('--param', parameter, f'{exc} (in {base.name})') from None
    if current is not None and (isinstance(current, bool) or
                                not isinstance(current, (int, float))):
        raise ParameterError('--param', parameter, f'must address a number of {base.name}, '
                             f'found {current!r}')
    speed = rpm if rpm is not None else DEFAULT_RPM[condition]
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
    labels = branch.points[0].labels if branch.points else ('engaged', 'unloaded')
    heads = ' '.join(f"{label + ' P-P':>{len(label) + 4}s}" for label in labels)
    lines.append(f'{branch.parameter:>24s}  {heads}  '
                 f"{'impact':12s} {'margin':>8s} {'|mu|max':>8s} {'decay [s]':>9s}  stability")
    for p in branch.points:
        pp = p.pp or (None,) * len(labels)
        o = p.orbit
        decay = f'{o.decay_s:9.3f}' if np.isfinite(o.decay_s) else f"{'-':>9s}"
        values = ' '.join(f'{format_pp(v):>{len(label) + 4}s}' for v, label in zip(pp, labels))
        lines.append(f'{p.value:24.6g}  {values}  '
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
