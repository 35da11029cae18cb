"""Paths into a preset's merged data: ``clutch.hysteresis_kgfm[1]``, ``gear_mesh.backlash_mm``.

A study varies a preset by addressing its merged data (``data/driveline.yaml``
plus the preset file) in the preset's own units, by a dotted path with list
indices.  Paths must exist in the base preset, so that a misspelt key is an
error rather than a silently ignored new one.  The one exception is an
optional block that a preset may lack (:data:`OPTIONAL_BLOCKS`, e.g. the
coast stopper of clutch C, or a coupling's own damping ratio): a path into it
creates it.  Where a created key stands in for a default (a gear pair's own
backlash for ``gear_mesh.backlash_mm``, :data:`DEFAULTS`), :func:`effective_value`
gives what the preset uses without it.

Setting a mapping key to ``None`` (YAML ``null``) removes the key: for
example ``coast_stopper: null`` takes the stopper out, and
``coast_stopper.negative_angle_deg: null`` removes its negative side.
"""

import copy
import re
from typing import Any, Mapping, Tuple, Union

from rattle_sim.errors import InputError

__all__ = ['DEFAULTS', 'effective_value', 'OPTIONAL_BLOCKS', 'PathError', 'format_path',
           'get_path', 'parse_path', 'scaled', 'set_path']

#: Optional blocks of a preset (and their keys): a path may create them in a base that lacks
#: them.  None: any key; the preset's schema checks it when the preset is built (the
#: couplings of ``coupling_ratios`` are the preset's own, a gearbox's ``<pair>_mesh``).
OPTIONAL_BLOCKS = {
    ('coast_stopper',): ('stiffness_kgfm_per_deg', 'negative_angle_deg', 'positive_angle_deg'),
    ('clutch', 'preload'): ('positive_kgfm', 'negative_kgfm', 'angle_deg'),
    ('dmf_spring', 'preload'): ('positive_kgfm', 'negative_kgfm', 'angle_deg'),
    ('damping', 'coupling_ratios'): None,
    # any pair of a gearbox (int: any index) may be given the keys it lacks
    ('gearbox', 'pairs', int): ('backlash_mm', 'stiffness_n_per_m', 'damping_scale',
                                'inertia_kg_m2', 'drag_nm'),
}

#: The optional keys that stand in for a default, and the path of that default: a gear
#: pair without its own backlash, stiffness or damping scale takes the preset's.
DEFAULTS = {
    ('gearbox', 'pairs', int, 'backlash_mm'): ('gear_mesh', 'backlash_mm'),
    ('gearbox', 'pairs', int, 'stiffness_n_per_m'): ('gear_mesh', 'stiffness_n_per_m'),
    ('gearbox', 'pairs', int, 'damping_scale'): ('damping', 'unloaded_mesh_scale'),
}

Part = Union[str, int]

_KEY = re.compile(r'[A-Za-z0-9_]+')
_INDEX = re.compile(r'\[(\d+)\]')


class PathError(InputError):
    """A path is malformed or does not address the data (the message says why)."""


def parse_path(text: str) -> Tuple[Part, ...]:
    """Return the parts of ``text``: keys (str) and list indices (int).

    :param text: e.g. ``clutch.hysteresis_kgfm[1]``
    :raises PathError: if ``text`` is not ``key(.key|[index])*``
    """
    if not isinstance(text, str) or not text:
        raise PathError('a path must be a non-empty string like clutch.hysteresis_kgfm[1]')
    parts, pos = [], 0
    while pos < len(text):
        if text[pos] == '[':
            match = _INDEX.match(text, pos)
            if not match or not parts:
                raise PathError(f'malformed index at character {pos + 1} (write name[0])')
            parts.append(int(match.group(1)))
        else:
            if parts:
                if text[pos] != '.':
                    raise PathError(f'expected "." or "[" at character {pos + 1}')
                pos += 1
            match = _KEY.match(text, pos)
            if not match:
                raise PathError(f'expected a key at character {pos + 1} (letters, digits, _)')
            parts.append(match.group(0))
        pos = match.end()
    return tuple(parts)


def format_path(parts: Tuple[Part, ...]) -> str:
    """Return the text form of ``parts`` (the inverse of :func:`parse_path`)."""
    text = ''
    for part in parts:
        text += f'[{part}]' if isinstance(part, int) else (f'.{part}' if text else str(part))
    return text


def _key_in(node: Mapping, key: str) -> Any:
    """Return the key of ``node`` that ``key`` names (YAML reads ``1800:`` as an int)."""
    if key in node:
        return key
    for candidate in node:
        if str(candidate) == key:
            return candidate
    return None


def _pattern(parts: Tuple[Part, ...], like: Tuple[Part, ...]) -> tuple:
    """Return ``parts`` with each index where ``like`` has ``int`` (any index) as ``int``."""
    return tuple(int if isinstance(p, int) and b is int else p for p, b in zip(parts, like))


def _optional(parts: Tuple[Part, ...]) -> bool:
    """Return True if ``parts`` lies in (or is) an optional block."""
    for block, keys in OPTIONAL_BLOCKS.items():
        n = len(block)
        if _pattern(parts[:n], block) == block and (len(parts) == n or (
                len(parts) == n + 1 and (keys is None or parts[n] in keys))):
            return True
    return False


def _describe(node: Any) -> str:
    if isinstance(node, Mapping):
        keys = ', '.join(str(k) for k in node)
        return f'a mapping with keys {keys}' if keys else 'an empty mapping'
    if isinstance(node, list):
        return f'a list of {len(node)} entries'
    return f'the value {node!r}'


def get_path(data: Mapping, parts: Tuple[Part, ...], *, missing: Any = ...) -> Any:
    """Return the value at ``parts`` in ``data``.

    :param data: the merged preset data
    :param parts: parsed path
    :param missing: value to return for an absent key of an optional block; without it,
        an absent key is a :class:`PathError`
    :raises PathError: naming where the path leaves the data and what is there
    """
    node: Any = data
    for depth, part in enumerate(parts):
        where = format_path(parts[:depth]) or 'the preset'
        if isinstance(part, int):
            if not isinstance(node, list):
                raise PathError(f'{where} is {_describe(node)}, not a list')
            if part >= len(node):
                raise PathError(f'index {part} is out of range: {where} has {len(node)} '
                                f'entries (indices 0-{len(node) - 1})')
            node = node[part]
            continue
        if node is None and missing is not ... and _optional(parts[:depth + 1]):
            return missing
        if not isinstance(node, Mapping):
            raise PathError(f'{where} is {_describe(node)}, not a mapping')
        key = _key_in(node, part)
        if key is None:
            if missing is not ... and _optional(parts[:depth + 1]):
                return missing
            raise PathError(f'no key {part!r} in {where} ({_describe(node)})')
        node = node[key]
    return node


def effective_value(data: Mapping, parts: Tuple[Part, ...]) -> Any:
    """Return the value at ``parts``, or the default the preset uses where it lacks the key.

    :param data: the merged preset data
    :param parts: parsed path
    :return: the value; for an absent key of an optional block, its default
        (:data:`DEFAULTS`), or None where it has none
    :raises PathError: as :func:`get_path`
    """
    value = get_path(data, parts, missing=None)
    if value is not None:
        return value
    for key, default in DEFAULTS.items():
        if len(parts) == len(key) and _pattern(parts, key) == key:
            return get_path(data, default)
    return None


def set_path(data: Mapping, parts: Tuple[Part, ...], value: Any) -> dict:
    """Return a deep copy of ``data`` with ``value`` at ``parts``; ``None`` removes a key.

    :param data: the merged preset data (left unchanged)
    :param parts: parsed path; it must exist in ``data`` unless it lies in an optional
        block (:data:`OPTIONAL_BLOCKS`), which is created
    :param value: the new value in the preset's units; ``None`` removes a mapping key
    :raises PathError: if the path does not address ``data``
    """
    get_path(data, parts, **({'missing': None} if _optional(parts) else {}))
    result = copy.deepcopy(dict(data))
    node: Any = result
    for part in parts[:-1]:
        if isinstance(part, int):
            node = node[part]
            continue
        key = _key_in(node, part)
        if key is None or node[key] is None:  # an optional block the base lacks
            key = part
            node[key] = {}
        node = node[key]
    last = parts[-1]
    if isinstance(last, int):
        node[last] = copy.deepcopy(value)
        return result
    key = _key_in(node, last)
    key = last if key is None else key
    if value is None:
        node.pop(key, None)
    else:
        node[key] = copy.deepcopy(value)
    return result


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def scaled(value: Any, factor: float) -> Any:
    """Return ``value * factor`` for a number, or element by element for a list of numbers.

    :raises PathError: if ``value`` is neither
    """
    if _is_number(value):
        return float(value) * factor
    if isinstance(value, list) and value and all(_is_number(v) for v in value):
        return [float(v) * factor for v in value]
    raise PathError(f'a scale axis needs a number or a list of numbers there, found '
                    f'{_describe(value)}')
