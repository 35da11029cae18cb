"""Offline rattle analysis of a recorded bag, streamed (``rattle-analyze``).

The recording's high-rate state topic holds the integrator's samples with
the effective throttle, so the run is split into segments of one condition
(WOT, coast or mixed); a reset of the simulation (the node's ``~/reset``)
starts a new segment too, and the table then names each segment's run.  Each
segment's metrics are those of its last window of N firing cycles
(:func:`rattle_sim.solve.trace.last_window`, as the node's diagnostics cut it),
and the segment counts as converged when that window's P-P agrees with the
window before.

The bag is read batch by batch (:mod:`rattle_sim.ros.bag_reader`), and only
the last two windows of the current segment are kept, so memory does not
grow with the bag's length; each segment's plot is drawn as soon as the
segment ends.

A bag that is not finalised (cut, killed, a full disk) is analysed up to its
last complete record and reported as such, with the simulated time it
covers.  So is a finalised bag whose session did not end cleanly: the node
died (the verdict says how much can be missing before its death) or the
recording failed.  ``rattle-analyze`` (:mod:`rattle_sim.cli.analyze`) then exits with
:data:`rattle_sim.errors.EXIT_TRUNCATED` (4): only a complete recording gives 0.
"""

from collections import deque
import json
from pathlib import Path
from typing import Callable, Sequence, Union

import numpy as np

from rattle_sim.errors import BagError
from rattle_sim.model.conditions import condition_for_throttle
from rattle_sim.model.schema import WINDOW_CYCLES_MAX
from rattle_sim.ros.bag_reader import BagReader, decode, iter_state
from rattle_sim.ros.state_recorder import analysis_columns, StateBatch
from rattle_sim.solve.trace import format_pp, last_window, relative_change, SampleLayout
from rattle_sim.solve.trace import pair_records, PAPER_PAIRS, TraceSpec, window_metrics

__all__ = ['analyze_bag', 'analyze_rows', 'DEFAULT_CYCLES', 'DEFAULT_TOLERANCE',
           'format_table', 'MAX_CYCLES', 'read_description', 'SegmentAnalyzer',
           'split_segments', 'state_line']

#: Default firing cycles per window, as ``rattle-sim run``.
DEFAULT_CYCLES = 20

#: Most firing cycles per window (two windows are held in memory).
MAX_CYCLES = WINDOW_CYCLES_MAX

#: Default agreement of the last two windows for a converged segment.
DEFAULT_TOLERANCE = 0.01

#: Topic of the node's resolved parameter set.
DESCRIPTION_TOPIC = '/rattle_sim/description'


def read_description(reader: BagReader) -> Union[dict, None]:
    """Return the node's parameter description recorded in the bag, or None."""
    for m in reader.messages(topics=[DESCRIPTION_TOPIC]):
        return json.loads(decode(m).data)
    return None


def _codes(throttle: np.ndarray) -> np.ndarray:
    return np.where(throttle >= 1.0, 1, np.where(throttle <= 0.0, -1, 0))


def split_segments(throttle: np.ndarray) -> list:
    """Return ``[(start, stop, condition)]`` index ranges of constant condition.

    The condition of each sample follows :func:`condition_for_throttle`: WOT at
    throttle 1, coast at 0, mixed in between.
    """
    throttle = np.asarray(throttle, dtype=float)
    if not throttle.size:
        return []
    code = _codes(throttle)
    edges = np.concatenate(([0], np.flatnonzero(np.diff(code)) + 1, [len(code)]))
    return [(int(a), int(b), condition_for_throttle(float(throttle[a])).value)
            for a, b in zip(edges[:-1], edges[1:])]


def _median(counts: dict) -> float:
    """Return the median of values given as ``{value: how often}`` (as :func:`np.median`)."""
    values = sorted(counts)
    cumulative = np.cumsum([counts[v] for v in values])
    n = int(cumulative[-1])
    lo = values[int(np.searchsorted(cumulative, (n - 1) // 2 + 1))]
    hi = values[int(np.searchsorted(cumulative, n // 2 + 1))]
    return float(np.mean([lo, hi]))


def _count(counts: dict, values: np.ndarray) -> None:
    unique, n = np.unique(values, return_counts=True)
    for v, k in zip(unique.tolist(), n.tolist()):
        counts[v] = counts.get(v, 0) + k


class _Segment:
    """The samples of the open segment that its last two windows can still need."""

    def __init__(self, condition: str, code: tuple, t0: float) -> None:
        self.condition = condition
        self.code = code
        self.start_s = t0
        self.end_s = t0
        self.samples = 0
        self.firing = {}
        self.rpm = {}
        self.min_firing = np.inf
        self.chunks = deque()
        self.span_rows = 0

    def add(self, rows: np.ndarray, rpm: np.ndarray, firing: np.ndarray, keep_s: float) -> None:
        self.chunks.append(rows)
        self.span_rows += len(rows)
        self.samples += len(rows)
        self.end_s = float(rows[-1, 0])
        _count(self.firing, firing)
        _count(self.rpm, rpm)
        self.min_firing = min(self.min_firing, float(firing.min()))
        while len(self.chunks) > 1 and self.chunks[0][-1, 0] < self.end_s - keep_s:
            self.span_rows -= len(self.chunks.popleft())


class SegmentAnalyzer:
    """Condition segments of a stream of state batches, and each one's last-window metrics.

    :param spec: the trace spec; windows are handed to the metrics in its layout
        (with NaN in the columns that are not needed)
    :param cycles: firing cycles per window
    :param tolerance: agreement of the last two windows for convergence
    :param on_segment: called with ``(segment, window rows)`` as each segment ends
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    """

    def __init__(self, spec: TraceSpec, *, cycles: int = DEFAULT_CYCLES,
                 tolerance: float = DEFAULT_TOLERANCE,
                 on_segment: Union[Callable, None] = None,
                 band_hz: Union[float, None] = None) -> None:
        self.spec = spec
        self.band_hz = band_hz
        self.cycles = int(cycles)
        self.tolerance = float(tolerance)
        self.on_segment = on_segment
        layout = spec.layout
        self.needed = analysis_columns(layout)
        all_columns = layout.column_names()
        self._targets = [all_columns.index(c) for c in self.needed]
        self._select = {}
        self.segments = []
        self.gaps = 0
        self.first_s = None
        self.last_s = None
        self._dt = None
        self._open = None

    def _columns(self, columns: tuple) -> list:
        if columns not in self._select:
            missing = [c for c in self.needed if c not in columns]
            if missing:
                msg = f'the recorded state lacks the columns {missing} that the analysis needs'
                raise BagError(msg)
            self._select[columns] = [columns.index(c) for c in self.needed]
        return self._select[columns]

    def add(self, batch: StateBatch) -> None:
        """Take in the next batch of samples (times after those already taken)."""
        if not len(batch):
            return
        t = np.asarray(batch.t, dtype=float)
        if self.last_s is not None:
            if t[0] <= self.last_s:
                msg = f'state samples out of time order at t = {t[0]:.6f} s'
                raise BagError(msg)
            if self._dt is not None and t[0] - self.last_s > 1.5 * self._dt:
                self.gaps += 1
        if len(t) > 1:
            self._dt = float(t[1] - t[0])
        self.first_s = float(t[0]) if self.first_s is None else self.first_s
        self.last_s = float(t[-1])
        rows = np.empty((len(t), 1 + len(self.needed)))
        rows[:, 0] = t
        rows[:, 1:] = batch.data[:, self._columns(tuple(batch.columns))]
        code = _codes(np.asarray(batch.throttle))
        edges = np.concatenate(([0], np.flatnonzero(np.diff(code)) + 1, [len(code)]))
        for a, b in zip(edges[:-1], edges[1:]):
            key = (int(code[a]), batch.run)  # a reset of the simulation starts a segment too
            if self._open is None or self._open.code != key:
                self._close()
                condition = condition_for_throttle(float(batch.throttle[a])).value
                self._open = _Segment(condition, key, float(t[a]))
            firing = np.asarray(batch.firing_hz[a:b], dtype=float)
            keep_s = 2.0 * self.cycles / min(self._open.min_firing, float(firing.min())) * 1.01
            self._open.add(rows[a:b], np.asarray(batch.engine_rpm[a:b], dtype=float), firing,
                           keep_s + 2.0 * (b - a) * (self._dt or 0.0))

    def finish(self) -> list:
        """Close the last segment; return every segment's result, in time order."""
        self._close()
        return self.segments

    def _expand(self, rows: np.ndarray) -> np.ndarray:
        out = np.full((len(rows), self.spec.layout.width), np.nan)
        out[:, 0] = rows[:, 0]
        out[:, self._targets] = rows[:, 1:]
        return out

    def _close(self) -> None:
        seg, self._open = self._open, None
        if seg is None:
            return
        rows = np.concatenate(list(seg.chunks))
        firing_hz = _median(seg.firing)
        window_s = self.cycles / firing_hz
        last = last_window(rows, window_s)
        steady = seg.end_s - 2.0 * window_s >= seg.start_s - 1e-12
        window = self._expand(last)
        metrics = window_metrics(window, self.spec, firing_hz, band_hz=self.band_hz)
        converged = False
        if steady:
            before = window_metrics(self._expand(last_window(rows[:len(rows) - len(last)],
                                                             window_s)), self.spec, firing_hz)
            converged = all(relative_change(a, b) <= self.tolerance
                            for a, b in zip(metrics.pp(), before.pp()))
        result = {
            'condition': seg.condition, 'run': seg.code[1],
            'start_s': seg.start_s, 'end_s': seg.end_s,
            'steady': steady, 'converged': converged,
            **metrics.pairs_dict(),
            'impact': metrics.impact.value, 'band_hz': metrics.band_hz,
            'clutch': {'deflection_min_rad': metrics.clutch_deflection_range_rad[0],
                       'deflection_max_rad': metrics.clutch_deflection_range_rad[1],
                       'torque_min_n_m': metrics.clutch_torque_range_nm[0],
                       'torque_max_n_m': metrics.clutch_torque_range_nm[1]},
            'stopper_contact_fraction': metrics.stopper_contact_fraction,
            'simulated_s': seg.end_s - seg.start_s, 'wall_s': None, 'real_time_factor': None,
            'window_s': window_s, 'window_start_s': metrics.start_s,
            'rpm': _median(seg.rpm), 'firing_hz': firing_hz, 'samples': seg.samples}
        self.segments.append(result)
        if self.on_segment is not None:
            self.on_segment(result, window)


def analyze_rows(rows: np.ndarray, spec: TraceSpec, *, cycles: int = DEFAULT_CYCLES,
                 tolerance: float = DEFAULT_TOLERANCE, batch_rows: int = 1000,
                 band_hz: Union[float, None] = None) -> list:
    """Return the metrics of every condition segment of state ``rows`` held in memory.

    :param rows: state samples: the sample layout of ``spec``, then ``throttle``,
        ``engine_rpm`` and ``firing_hz`` columns; sorted by time
    :param spec: the trace spec of the recorded driveline
    :param cycles: firing cycles per window
    :param tolerance: agreement of the last two windows for convergence
    :param batch_rows: rows handed to the streaming analysis at a time
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    """
    width = spec.layout.width
    columns = tuple(spec.layout.column_names()[1:])
    analyzer = SegmentAnalyzer(spec, cycles=cycles, tolerance=tolerance, band_hz=band_hz)
    for a in range(0, len(rows), batch_rows):
        r = rows[a:a + batch_rows]
        analyzer.add(StateBatch(r[:, 0], columns, r[:, 1:width], r[:, width], r[:, width + 1],
                                r[:, width + 2]))
    return analyzer.finish()


def _layout_of(columns: Sequence[str], roles: dict, pairs: Union[dict, None] = None
               ) -> SampleLayout:
    """Return the layout of the recorded couplings that play a role or are a gear pair."""
    players = set(roles.values()) | set((pairs or {}).values())
    names = [n for n in dict.fromkeys(c.split('.')[0] for c in columns) if n in players]
    return SampleLayout(tuple(names), dict(roles))


def analyze_bag(bag: Union[str, Path], *, cycles: int = DEFAULT_CYCLES,
                tolerance: float = DEFAULT_TOLERANCE,
                plot_dir: Union[str, Path, None] = None,
                band_hz: Union[float, None] = None) -> dict:
    """Analyse a recorded bag, streaming it; return the report (see ``rattle-analyze --json``).

    :param bag: bag directory or MCAP file
    :param cycles: firing cycles per window
    :param tolerance: agreement of the last two windows for convergence
    :param plot_dir: write one PNG per segment into this directory, as each segment ends
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    :raises BagError: if the bag cannot be read or holds no rattle_sim recording
    """
    reader = BagReader(bag)
    description = read_description(reader)
    if description is None:
        msg = f'{str(bag)!r}: the bag holds no {DESCRIPTION_TOPIC} (not a rattle_sim bag?)'
        raise BagError(msg)
    roles = description.get('roles') or {'engaged_mesh': 'engaged_mesh',
                                         'unloaded_mesh': 'unloaded_mesh',
                                         'clutch': 'clutch_damper'}
    analyzer, columns, plots = None, None, []
    for batch in iter_state(reader):
        if analyzer is None:
            columns = list(batch.columns)
            layout = _layout_of(columns, roles, description.get('gear_pairs'))
            try:
                spec = TraceSpec.from_description(layout.column_names(), description)
            except (KeyError, TypeError, ValueError) as exc:
                msg = f'{str(bag)!r}: the recorded description does not fit the state ' \
                      f'columns ({type(exc).__name__}: {exc})'
                raise BagError(msg) from None

            def plot(segment: dict, window: np.ndarray, spec=spec) -> None:
                plots.append(_plot(segment, window, spec, description.get('preset'),
                                   Path(plot_dir), len(plots)))
            analyzer = SegmentAnalyzer(spec, cycles=cycles, tolerance=tolerance,
                                       on_segment=None if plot_dir is None else plot,
                                       band_hz=band_hz)
        analyzer.add(batch)
    status = reader.status()
    if analyzer is None:
        msg = f'{str(bag)!r}: no /driveline/state samples in the bag ({status.describe()})'
        raise BagError(msg)
    segments = analyzer.finish()
    session = status.session
    return {'bag': str(bag), 'finalized': status.finalized, 'truncated': status.truncated,
            'complete': status.complete, 'status': status.describe(),
            'problems': list(status.problems),
            'session_end': {'how': session.how, 'reason': session.reason,
                            'error': session.error, 'reached_s': session.reached_s,
                            'missing_at_most_s': session.missing_s(analyzer.last_s)},
            'covered_s': [analyzer.first_s, analyzer.last_s], 'gaps': analyzer.gaps,
            'preset': description.get('preset'), 'half_backlash_m': list(spec.half_backlash),
            'roles': dict(spec.layout.roles), 'columns': columns, 'segments': segments,
            'plots': [str(p) for p in plots]}


def _plot(segment: dict, window: np.ndarray, spec: TraceSpec, preset, directory: Path,
          k: int) -> Path:
    from rattle_sim.plots.driveline import plot_rattle
    path = directory / f'segment_{k:02d}_{segment["condition"]}.png'
    half = dict(zip((c for _, c in spec.pairs), spec.half_backlash))
    engaged = spec.layout.roles['engaged_mesh']
    loose = spec.layout.roles.get('unloaded_mesh', engaged)  # the first loose pair's
    return plot_rattle(window, spec.layout, (half[engaged], half[loose]), path,
                       title=f'{preset or "bag"}: {segment["condition"]} '
                             f'{segment["start_s"]:.2f}-{segment["end_s"]:.2f} s '
                             f'(last {segment["window_s"]:.3f} s)')


def state_line(report: dict) -> str:
    if report['complete']:
        return report['status']
    first, last = report['covered_s']
    upto = 'analysed' if report['finalized'] else 'analysed up to its last complete record'
    return f"{report['status']}; {upto}: {first:.3f}-{last:.3f} s simulated"


def _pair_cells(metrics: dict, width: int) -> str:
    return f"{format_pp(metrics['pp_acceleration_m_s2']):>{width}s} {metrics['impact']:13s}"


def format_table(report: dict) -> str:
    """Return a human-readable table of the segments."""
    runs = any(s.get('run') for s in report['segments'])
    labels = list(pair_records(report['segments'][0])) if report['segments'] else \
        list(PAPER_PAIRS)
    lines = [f"bag {report['bag']} ({state_line(report)}), preset "
             f"{report['preset'] or 'unknown'}",
             f"{'#':>2} {'cond/run' if runs else 'condition':9s} {'from [s]':>9s} "
             f"{'to [s]':>8s} {'steady':>6s} "
             + ' '.join(f"{label + ' P-P':>{len(label) + 5}s} {'impact':13s}"
                        for label in labels)]
    for k, s in enumerate(report['segments']):
        condition = f"{s['condition']}/{s['run']}" if runs else s['condition']
        pairs = pair_records(s)
        lines.append(f"{k:2d} {condition:9s} {s['start_s']:9.3f} {s['end_s']:8.3f} "
                     f"{'yes' if s['steady'] else 'no':>6s} "
                     + ' '.join(_pair_cells(pairs[label], len(label) + 5)
                                for label in labels))
    return '\n'.join(lines)
