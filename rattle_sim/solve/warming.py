"""Compiling an engine's kernels before a run needs them, and saying so while it takes long.

numba compiles the kernels for this machine the first time they run after an
install or an upgrade (a minute or more for the exact engine) and caches them on
disk (:mod:`rattle_sim.jit`); later starts load them in a fraction of a second.
:func:`warm_up` compiles (or loads) one engine's kernels on a small scenario.  When
the cache holds no warm-up of this engine yet, it says first that it is compiling
and about how long that takes, and then every :data:`PROGRESS_S` seconds that it
still is, so that a first start is never silent.  A finished warm-up leaves a
marker in the cache folder of these sources, for this install (a new version, or the same
sources installed elsewhere or written again, compiles again).

numba compiles on one core.  :func:`start_side_compile` compiles, in a second
process, what the exact engine needs besides its kernel (the mode building, a
quarter of its compile) and the dopri5 engine, while this process compiles the
kernel: on two cores a first warm-up of both engines takes the kernel's time.
"""

import hashlib
import os
from pathlib import Path
import subprocess
import sys
import threading
import time
from typing import Callable, Optional

from rattle_sim.jit import COMPILED_MODULES, HAVE_NUMBA

__all__ = ['COMPILE_ESTIMATE_S', 'is_warm', 'PROGRESS_S', 'start_side_compile', 'warm_up',
           'warm_up_beside']

#: Seconds between two progress lines while compiling.
PROGRESS_S = 10.0

#: About how long a first compile takes on a 2-core machine [s], per engine.
COMPILE_ESTIMATE_S = {'exact': 75, 'dopri5': 30}


def _marker(engine: str) -> Optional[Path]:
    """Return the file that says this engine's kernels are in the cache (None without numba).

    The cache folder is shared by every install of the same sources (see
    :func:`rattle_sim.jit.source_fingerprint`), but numba keys its entries by each source
    file's path and checks the file's time and size: a second install (a colcon install
    tree beside a virtual environment), or the same sources written again (a checkout),
    compiles afresh.  So the marker names the package's folder and those stamps too.
    """
    if not HAVE_NUMBA:
        return None
    import numba
    package = Path(__file__).resolve().parent.parent
    install = hashlib.sha1(str(package).encode())
    for name in COMPILED_MODULES:
        try:
            stat = (package / name).stat()
        except OSError:  # numba would then compile: so does the marker say
            stat = None
        install.update(repr((name, stat and stat.st_mtime, stat and stat.st_size)).encode())
    return Path(numba.config.CACHE_DIR) / f'warm-{engine}-{install.hexdigest()[:12]}'


def is_warm(engine: str) -> bool:
    """Return whether the JIT cache holds a finished warm-up of ``engine`` (True without numba)."""
    marker = _marker(engine)
    return marker is None or marker.exists()


def warm_up(engine: str = 'exact', *, log: Optional[Callable[[str], None]] = None) -> float:
    """Compile (or load from the cache) an engine's kernels; return the time it took [s].

    :param engine: the engine's name (:data:`rattle_sim.solve.engines.ENGINE_NAMES`)
    :param log: called with a line before a compile (not a cache load), every
        :data:`PROGRESS_S` seconds during it and at its end
    """
    cold = not is_warm(engine)
    done = threading.Event()
    start = time.perf_counter()
    if cold and log is not None:
        log(f'compiling the {engine} engine for this machine: once after an install or '
            f'upgrade, about {COMPILE_ESTIMATE_S.get(engine, 60)} s on 2 cores '
            f'(cache {_marker(engine).parent})')
        threading.Thread(target=_progress, args=(engine, log, done, start), daemon=True,
                         name='rattle_compile').start()
    try:
        _small_stepper(engine).advance(1e-4)
    finally:
        done.set()
    elapsed = time.perf_counter() - start
    if cold:
        _write_marker(engine)
        if log is not None:
            log(f'compiled the {engine} engine in {elapsed:.0f} s; later starts load it from '
                'the cache')
    return elapsed


def warm_up_beside(engine: str = 'exact', *,
                   log: Optional[Callable[[str], None]] = None) -> float:
    """:func:`warm_up`, with what can go beside compiled in a second process meanwhile.

    A cold exact engine on two cores: its mode building (:func:`start_side_compile`), so
    that a first start takes about the kernel's compile, not both one after the other.
    Return the time it took [s].
    """
    beside = start_side_compile([engine])
    try:
        seconds = warm_up(engine, log=log)
    except BaseException:  # an error or a signal: the second process is of no use now
        if beside is not None:
            beside.kill()
        raise
    if beside is not None:
        beside.wait()
    return seconds


def _progress(engine: str, log: Callable[[str], None], done: threading.Event,
              start: float) -> None:
    while not done.wait(PROGRESS_S):
        log(f'still compiling the {engine} engine ({time.perf_counter() - start:.0f} s so far)')


def _write_marker(engine: str) -> None:
    marker = _marker(engine)
    if marker is None:
        return
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(f'{time.strftime("%Y-%m-%dT%H:%M:%S")} pid {os.getpid()}\n')
    except OSError:
        pass  # a read-only cache: numba could not have written its files either


def start_side_compile(engines) -> Optional[subprocess.Popen]:
    """Start compiling, in a second process, the parts of ``engines`` that can go beside.

    With the exact engine cold and a second core: its mode building and, if among
    ``engines`` and cold, the dopri5 engine.  The caller then warms up as usual; it
    finds these parts in the cache (or compiles them itself if the process failed).

    :return: the process, or None if there is nothing to do beside
    """
    if 'exact' not in engines or is_warm('exact') or (os.cpu_count() or 1) < 2:
        return None
    dopri5 = 'dopri5' in engines and not is_warm('dopri5')
    code = f'from rattle_sim.solve.warming import _side_compile; _side_compile({dopri5})'
    return subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)


def _small_stepper(engine: str):
    """Return a stepper of ``engine`` on the small scenario the warm-up compiles with."""
    from rattle_sim.model.scenario import build_scenario
    from rattle_sim.solve.engines import EngineOptions, make_stepper

    return make_stepper(engine, build_scenario('clutch_c', 'wot', 1800.0),
                        EngineOptions(sample_rate_hz=1e4))


def _side_compile(dopri5: bool) -> None:
    """Compile the exact engine's mode building, then (if asked) the dopri5 engine."""
    stepper = _small_stepper('exact')
    stepper.table.add(stepper.mode_code, stepper.excitation, stepper.drag_accel)
    if dopri5:
        warm_up('dopri5')
