"""Values recorded from main before a change, and the check that a run still gives them."""

import json
import math
from pathlib import Path

#: Largest relative difference from a recorded value.
RTOL = 1e-9


def load(name: str) -> dict:
    """Return the recorded values in ``test/data/<name>``."""
    return json.loads((Path(__file__).parent / 'data' / name).read_text('utf-8'))


def flat(value, prefix=''):
    """Yield ``(path, leaf)`` of nested dicts and lists (``.key`` and ``[i]`` in the path)."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from flat(item, f'{prefix}.{key}')
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from flat(item, f'{prefix}[{i}]')
    else:
        yield prefix, value


def assert_as_recorded(got, want, where: str = '') -> None:
    """Assert the same leaves: floats within :data:`RTOL` relative, anything else equal."""
    flat_got, flat_want = dict(flat(got)), dict(flat(want))
    assert flat_got.keys() == flat_want.keys(), where
    for key, expected in flat_want.items():
        value = flat_got[key]
        if isinstance(expected, float):
            assert math.isclose(value, expected, rel_tol=RTOL, abs_tol=0.0), \
                f'{where} {key}: {value!r} != {expected!r}'
        else:
            assert value == expected, f'{where} {key}'
