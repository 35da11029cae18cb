"""``rattle-analyze``: offline rattle analysis of a recorded bag.

The recording's high-rate state topic holds every integrator sample with the
effective throttle, so the run is split into segments of one condition (WOT,
coast or mixed).  Each segment is cut into windows of N firing cycles ending
at the segment's end; the metrics are those of the last window, as in
``rattle-sim run``, and the segment counts as converged when its last two
windows' P-P agree.  Bags that were never closed are read too.
"""

import argparse
import json
from pathlib import Path
import sys
from typing import Sequence, Union

import numpy as np

from rattle_sim.errors import BagError, RattleSimError
from rattle_sim.model.conditions import condition_for_throttle
from rattle_sim.ros.bag_reader import decode, is_finalized, iter_messages, read_state
from rattle_sim.solve.trace import format_pp, relative_change, SampleLayout, TraceSpec
from rattle_sim.solve.trace import window_metrics

#: Default firing cycles per window, as ``rattle-sim run``.
DEFAULT_CYCLES = 20

#: Default agreement of the last two windows for a converged segment.
DEFAULT_TOLERANCE = 0.01


def read_description(bag: Union[str, Path]) -> Union[dict, None]:
    """Return the node's parameter description recorded in the bag, or None."""
    for m in iter_messages(bag, topics=['/rattle_sim/description']):
        return json.loads(decode(m).data)
    return None


def split_segments(throttle: np.ndarray) -> list:
    """Return ``[(start, stop, condition)]`` index ranges of constant condition.

    The condition of each sample follows :func:`condition_for_throttle`: WOT at
    throttle 1, coast at 0, mixed in between.
    """
    throttle = np.asarray(throttle, dtype=float)
    if not throttle.size:
        return []
    code = np.where(throttle >= 1.0, 1, np.where(throttle <= 0.0, -1, 0))
    edges = np.concatenate(([0], np.flatnonzero(np.diff(code)) + 1, [len(code)]))
    return [(int(a), int(b), condition_for_throttle(float(throttle[a])))
            for a, b in zip(edges[:-1], edges[1:])]


def analyze_rows(rows: np.ndarray, spec: TraceSpec, *, cycles: int = DEFAULT_CYCLES,
                 tolerance: float = DEFAULT_TOLERANCE) -> list:
    """Return the metrics of every condition segment of recorded state ``rows``.

    :param rows: state samples: the sample layout of ``spec``, then ``throttle``,
        ``engine_rpm`` and ``firing_hz`` columns; sorted by time
    :param spec: the trace spec of the recorded driveline
    :param cycles: firing cycles per window
    :param tolerance: agreement of the last two windows for convergence
    """
    width = spec.layout.width
    throttle, rpm, firing = rows[:, width], rows[:, width + 1], rows[:, width + 2]
    t = rows[:, 0]
    results = []
    for start, stop, condition in split_segments(throttle):
        seg = rows[start:stop]
        firing_hz = float(np.median(firing[start:stop]))
        window_s = cycles / firing_hz
        t_end = t[stop - 1]
        windows = []
        k = 0
        while t_end - (k + 1) * window_s >= t[start] - 1e-12 and k < 2:
            mask = (seg[:, 0] > t_end - (k + 1) * window_s) & (seg[:, 0] <= t_end - k * window_s)
            windows.append(seg[mask])
            k += 1
        last = windows[0] if windows else seg
        metrics = window_metrics(last, spec, firing_hz)
        converged = False
        if len(windows) == 2:
            before = window_metrics(windows[1], spec, firing_hz)
            converged = all(relative_change(a, b) <= tolerance
                            for a, b in zip(metrics.pp(), before.pp()))
        results.append({
            'condition': condition, 'start_s': float(t[start]), 'end_s': float(t_end),
            'steady': len(windows) == 2, 'converged': converged,
            'engaged': metrics.engaged.to_dict(), 'unloaded': metrics.unloaded.to_dict(),
            'impact': metrics.impact.value,
            'clutch': {'deflection_min_rad': metrics.clutch_deflection_range_rad[0],
                       'deflection_max_rad': metrics.clutch_deflection_range_rad[1]},
            'simulated_s': float(t_end - t[start]), 'wall_s': None, 'real_time_factor': None,
            'window_s': window_s, 'rpm': float(np.median(rpm[start:stop])),
            'samples': int(stop - start), '_window': last[:, :width]})
    return results


def analyze_bag(bag: Union[str, Path], *, cycles: int = DEFAULT_CYCLES,
                tolerance: float = DEFAULT_TOLERANCE) -> dict:
    """Analyse a recorded bag; return ``{'bag', 'finalized', 'preset', 'segments'}``."""
    rows, columns = read_state(bag)
    description = read_description(bag)
    if description is None:
        msg = f'{str(bag)!r}: the bag holds no /rattle_sim/description (not a rattle_sim bag?)'
        raise BagError(msg)
    spec = TraceSpec.from_description(columns, description)
    segments = analyze_rows(rows, spec, cycles=cycles, tolerance=tolerance)
    return {'bag': str(bag), 'finalized': is_finalized(bag),
            'preset': description.get('preset'), 'half_backlash_m': list(spec.half_backlash),
            'roles': dict(spec.layout.roles), 'columns': columns, 'segments': segments}


def plot_segments(report: dict, directory: Union[str, Path]) -> list:
    """Draw each segment's last window in the style of Figs. 7 and 14; return the paths."""
    from rattle_sim.tools.plots import plot_rattle
    layout = SampleLayout.from_columns(report['columns'], report['roles'])
    paths = []
    for k, seg in enumerate(report['segments']):
        path = Path(directory) / f'segment_{k:02d}_{seg["condition"]}.png'
        paths.append(plot_rattle(seg['_window'], layout, report['half_backlash_m'], path,
                                 title=f'{report["preset"] or "bag"}: {seg["condition"]} '
                                       f'{seg["start_s"]:.2f}-{seg["end_s"]:.2f} s '
                                       f'(last {seg["window_s"]:.3f} s)'))
    return paths


def _public(report: dict) -> dict:
    out = dict(report)
    out['segments'] = [{k: v for k, v in s.items() if not k.startswith('_')}
                       for s in report['segments']]
    return out


def format_table(report: dict) -> str:
    """Return a human-readable table of the segments."""
    state = 'finalized' if report['finalized'] else \
        'NOT finalized: read up to the last complete record'
    lines = [f"bag {report['bag']} ({state}), preset {report['preset'] or 'unknown'}",
             f"{'#':>2} {'condition':9s} {'from [s]':>9s} {'to [s]':>8s} {'steady':>6s} "
             f"{'engaged P-P':>12s} {'impact':13s} {'unloaded P-P':>13s} {'impact':13s}"]
    for k, s in enumerate(report['segments']):
        lines.append(f"{k:2d} {s['condition']:9s} {s['start_s']:9.3f} {s['end_s']:8.3f} "
                     f"{'yes' if s['steady'] else 'no':>6s} "
                     f"{format_pp(s['engaged']['pp_acceleration_m_s2']):>12s} "
                     f"{s['engaged']['impact']:13s} "
                     f"{format_pp(s['unloaded']['pp_acceleration_m_s2']):>13s} "
                     f"{s['unloaded']['impact']:13s}")
    return '\n'.join(lines)


def main(argv: Union[Sequence[str], None] = None) -> int:
    """Run ``rattle-analyze``; return the exit code."""
    parser = argparse.ArgumentParser(
        prog='rattle-analyze',
        description='Offline rattle analysis of a rattle_sim bag: split it by condition '
                    '(WOT / coast) using the recorded throttle and report, per segment, the '
                    'P-P mesh accelerations and impact types over its last window. Bags left '
                    'unfinished by a crash are read up to their last complete record.')
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('--json', action='store_true', help='print JSON')
    parser.add_argument('--plot', metavar='DIR', help='write one PNG per segment into DIR')
    parser.add_argument('--cycles', type=int, default=DEFAULT_CYCLES, metavar='N',
                        help=f'firing cycles per window (default: {DEFAULT_CYCLES})')
    args = parser.parse_args(argv)
    if args.cycles < 1:
        parser.error('--cycles must be >= 1')
    try:
        report = analyze_bag(args.bag, cycles=args.cycles)
    except (BagError, RattleSimError) as exc:
        print(f'rattle-analyze: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(_public(report), indent=2))
    else:
        print(format_table(report))
    if args.plot:
        for path in plot_segments(report, args.plot):
            print(f'wrote {path}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
