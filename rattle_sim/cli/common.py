"""What several verbs of ``rattle-sim`` share: options, JSON output and progress lines.

The scenario, steady-state, engine, method and study options, each added by one
function and read back by another.
"""

import argparse
import json
import sys

import numpy as np

from rattle_sim.cli.args import bounded_int, cpu_cores, output_folder
from rattle_sim.cli.args import schema_value as value
from rattle_sim.errors import OutputError
from rattle_sim.model import schema
from rattle_sim.model.conditions import CONDITIONS, DEFAULT_RPM
from rattle_sim.model.presets import INERTIA_READINGS, PRESET_NAMES

__all__ = ['add_cluster_arguments', 'add_engine', 'add_method', 'add_scenario_arguments',
           'add_steady', 'add_study_arguments', 'damping_line', 'engine_options',
           'print_json', 'progress', 'scenario', 'steady', 'stderr', 'study_options',
           'WORKERS_PER_CORE']

#: Most local Dask workers per CPU core that ``--workers`` accepts (the cells are CPU-bound).
WORKERS_PER_CORE = 2


def stderr(message: str) -> None:
    """Print a line on stderr at once (progress, warnings, what was written)."""
    print(message, file=sys.stderr, flush=True)


def _json_default(item):
    if isinstance(item, np.generic):
        return item.item()
    if isinstance(item, np.ndarray):
        return item.tolist()
    raise OutputError(f'not JSON serializable: {type(item).__name__}')


def print_json(data) -> None:
    """Print ``data`` as indented JSON (numpy values as plain numbers and lists)."""
    print(json.dumps(data, indent=2, default=_json_default))


def plain(data):
    """Return ``data`` with numpy values as plain numbers and lists (for YAML)."""
    return json.loads(json.dumps(data, default=_json_default))


def add_scenario_arguments(parser: argparse.ArgumentParser, *, preset_required: bool = True,
                           default_condition: str = 'wot') -> None:
    """Add --preset, --condition, --rpm, --damping-ratio and --inertia-reading."""
    parser.add_argument('--preset', required=preset_required, metavar='P',
                        help=f'preset name ({", ".join(PRESET_NAMES)}) or a YAML preset file')
    parser.add_argument('--condition', choices=CONDITIONS, default=default_condition,
                        help='wot: wide-open throttle; coast: tip-out with the clutch stopper '
                             f'(default: {default_condition})')
    parser.add_argument('--rpm', type=value(schema.EngineSpeedRpm), default=None, metavar='R',
                        help=f'engine speed [rev/min] (default: {DEFAULT_RPM["wot"]:g} for '
                             f'wot, {DEFAULT_RPM["coast"]:g} for coast)')
    parser.add_argument('--damping-ratio', type=value(schema.DampingRatio), default=None,
                        metavar='Z',
                        help="damping ratio per coupling (default: the preset's, 0.124; the "
                             'unloaded mesh uses 0.2 Z)')
    parser.add_argument('--inertia-reading', choices=INERTIA_READINGS, default='corrected',
                        help='corrected: swap the two mislabelled inertias (see '
                             'docs/design/model.md); as_printed: use the labels as printed')


def scenario(args: argparse.Namespace):
    """Return the scenario of the scenario arguments (warnings on stderr)."""
    from rattle_sim.model.scenario import build_scenario
    rpm = args.rpm if args.rpm is not None else DEFAULT_RPM[args.condition]
    built = build_scenario(args.preset, args.condition, rpm, damping_ratio=args.damping_ratio,
                           inertia_reading=args.inertia_reading)
    for note in built.notes:
        stderr(f'warning: {note}')
    return built


def damping_line(built) -> str:
    """Return the resolved damping of a scenario as one line."""
    names = built.driveline.coupling_names
    parts = [f'{name}={c:.4g}' for name, c in zip(names, built.damping)]
    return f'damping (zeta={built.damping_ratio:g}): ' + ', '.join(parts)


def progress(quiet: bool):
    """Return a progress callback ``(fraction, message)`` that prints to stderr, or None."""
    if quiet:
        return None

    def report(fraction: float, message: str) -> None:
        stderr(f'[{100.0 * min(fraction, 1.0):5.1f} %] {message}')
    return report


def add_steady(p: argparse.ArgumentParser) -> None:
    """Add the steady-state detector's options and --quiet."""
    from rattle_sim.solve.trace import SteadyState
    p.add_argument('--cycles', type=value(schema.WindowCycles), default=20, metavar='N',
                   help='firing cycles per steady-state window (default: 20)')
    p.add_argument('--tolerance', type=value(schema.Tolerance), default=SteadyState.tolerance,
                   help='largest drift of a quiet trace still to come, relative '
                        f'(default: {SteadyState.tolerance:g}); see docs/design/steady-state.md')
    p.add_argument('--max-duration', type=value(schema.SimulatedDuration),
                   default=SteadyState.max_duration_s, metavar='S',
                   help='stop unconverged after S simulated seconds '
                        f'(default: {SteadyState.max_duration_s:g})')
    p.add_argument('--quiet', action='store_true', help='no progress on stderr')


def steady(args: argparse.Namespace):
    """Return the steady-state detector's settings of the options."""
    from rattle_sim.solve.simulate import SteadyState
    return SteadyState(cycles=args.cycles, tolerance=args.tolerance,
                       max_duration_s=args.max_duration)


def add_engine(p: argparse.ArgumentParser, *, coarse: bool = True,
               purpose: str = 'integration engine') -> None:
    """Add --engine (and --coarse); ``purpose`` says what the engine is used for."""
    from rattle_sim.solve.engines import DEFAULT_ENGINE, ENGINE_NAMES
    p.add_argument('--engine', choices=ENGINE_NAMES, default=DEFAULT_ENGINE,
                   help=f'{purpose} (default: {DEFAULT_ENGINE}, the exact '
                        'event-driven sigma -> infinity limit); dopri5 integrates the '
                        "paper's smoothed laws (the reference)")
    if coarse:
        p.add_argument('--coarse', action='store_true',
                       help='record and analyse only the windows the steady-state '
                            'detector needs (faster; same steady state)')


def engine_options(args: argparse.Namespace):
    """Return the engine settings of --sample-rate and --rtol."""
    from rattle_sim.solve.engines import EngineOptions
    return EngineOptions(sample_rate_hz=args.sample_rate, rtol=args.rtol)


def add_method(p: argparse.ArgumentParser) -> None:
    """Add --method (shooting, simulate or auto)."""
    from rattle_sim.orbits.steady import DEFAULT_METHOD, METHODS
    p.add_argument('--method', choices=METHODS, default=DEFAULT_METHOD,
                   help='how the steady state is found: shooting (the periodic orbit by '
                        'Newton on the exact period map), simulate (from the static '
                        "point to the detector's steady state) or auto (shooting, "
                        'accepted if converged, stable and free of impacts, else '
                        f'simulate; default: {DEFAULT_METHOD})')


def add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    """Add --workers (bounded by the cores) and --scheduler."""
    most = WORKERS_PER_CORE * cpu_cores()
    p.add_argument('--workers', type=bounded_int(1, most), default=None, metavar='N',
                   help='worker processes of the local Dask cluster, from 1 to '
                        f'{WORKERS_PER_CORE} per core (default: one per core; never more than '
                        'the cells to compute)')
    p.add_argument('--scheduler', metavar='ADDRESS', default=None,
                   help='use an existing Dask cluster, e.g. tcp://host:8786 (see '
                        'docs/guides/studies.md)')


def add_study_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of a study run (output, cluster, engine, method, duration, band)."""
    from rattle_sim.orbits.steady import METHODS
    from rattle_sim.solve.engines import ENGINE_NAMES
    p.add_argument('--out', metavar='DIR', default=None, type=output_folder,
                   help='output folder (default: studies/<name>/)')
    add_cluster_arguments(p)
    p.add_argument('--engine', choices=ENGINE_NAMES, default=None,
                   help="integration engine (default: the study's, else the default engine)")
    p.add_argument('--method', choices=METHODS, default=None,
                   help="how each cell's steady state is found (default: the study's "
                        'options.method, else auto: shooting where the orbit is stable and '
                        'free of impacts, else simulation)')
    p.add_argument('--duration', type=value(schema.SimulatedDuration), default=None,
                   metavar='S',
                   help="fixed simulated seconds per cell (default: the study's, else run "
                        'each cell to steady state)')
    p.add_argument('--band-hz', type=value(schema.BandHz), default=None, metavar='HZ',
                   help="also report each pair's P-P after a zero-phase low-pass at HZ "
                        "(default: the study's options.band_hz, else none)")
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--no-plots', action='store_true', help='draw no figures')
    p.add_argument('--quiet', action='store_true', help='no progress line on stderr')


def study_options(args: argparse.Namespace) -> dict:
    """Return the keyword arguments of a study run from the study options."""
    return {'out': args.out, 'workers': args.workers, 'scheduler': args.scheduler,
            'engine': args.engine, 'duration_s': args.duration, 'band_hz': args.band_hz,
            'method': args.method,
            'stream': None if args.quiet else sys.stderr, 'plots': not args.no_plots}
