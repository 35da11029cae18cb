"""Optional numba support.

The numerical kernels are written once, in the subset of Python that numba
compiles.  :func:`jitable` marks them so that they run as ordinary
Python/numpy functions when called from Python, and are compiled inline when
called from a numba-compiled function.  Without numba the same functions run
unchanged, which is the reference (numpy/scipy) path.
"""

import hashlib
import os
from pathlib import Path

__all__ = ['default_cache_dir', 'HAVE_NUMBA', 'jitable', 'njit', 'source_fingerprint']

try:  # pragma: no cover - exercised implicitly
    import numba
    from numba.extending import register_jitable as _register_jitable
except ImportError:  # pragma: no cover - numba is a pinned dependency
    numba = None
    _register_jitable = None

#: True when numba is importable and not disabled with RATTLE_SIM_NO_JIT=1.
HAVE_NUMBA = numba is not None and os.environ.get('RATTLE_SIM_NO_JIT', '') != '1'

#: Package folders whose sources hold compiled code (kernels, laws, engines).
_COMPILED_FOLDERS = ('solve', 'model')

#: Package modules outside those folders whose sources hold compiled code.
_COMPILED_MODULES = ('jit.py',)


def source_fingerprint() -> str:
    """Return a short hash of the compiled modules' sources and the numba version."""
    digest = hashlib.sha1(str(getattr(numba, '__version__', '')).encode())
    package = Path(__file__).resolve().parent
    paths = [package / name for name in _COMPILED_MODULES]
    for folder in _COMPILED_FOLDERS:
        paths += sorted((package / folder).rglob('*.py'))
    for path in paths:
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def default_cache_dir() -> Path:
    """Return the per-user JIT cache folder, used when NUMBA_CACHE_DIR is not set.

    ``$XDG_CACHE_HOME/rattle_sim/numba`` (default ``~/.cache/rattle_sim/numba``): a
    ``ros2 run`` from an install tree then never writes into that tree, and only the
    first start after an upgrade compiles.
    """
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'rattle_sim' / 'numba'


# numba's on-disk cache checks only the file of each compiled function, not the kernels
# it inlines from other files; a cache directory per source fingerprint keeps it honest.
if HAVE_NUMBA:
    numba.config.CACHE_DIR = os.path.join(numba.config.CACHE_DIR or str(default_cache_dir()),
                                          source_fingerprint())


def jitable(func=None, *, inline: bool = False):
    """Mark ``func`` as callable from compiled code; return it unchanged otherwise.

    :param inline: inline it at numba IR level into its callers.  Used for
        hot functions that take arrays, where a call would cost reference
        counting of every array argument.
    """
    def mark(f):
        if _register_jitable is None:
            return f
        return _register_jitable(inline='always' if inline else 'never')(f)
    return mark if func is None else mark(func)


def njit(func=None, *, fastmath=False):
    """Compile ``func`` with numba (cached on disk), or return it unchanged.

    :param fastmath: numba's fastmath flags, e.g. ``{'contract'}`` to fuse multiply-adds
        (no flag that assumes finite values: kernels test for NaN and inf)
    """
    def compile_(f):
        if not HAVE_NUMBA:
            return f
        return numba.njit(cache=True, fastmath=fastmath, nogil=True)(f)
    return compile_ if func is None else compile_(func)
