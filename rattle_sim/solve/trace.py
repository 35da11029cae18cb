"""Traces: the sample layout, windows, rattle metrics and the steady-state detector.

This module owns everything that is read off sampled output, for every
consumer (``rattle-sim run``, the node's diagnostics, ``rattle-analyze``, the
benchmarks and the studies):

* the *sample layout* of the rows every engine writes: ``t``, then per
  coupling its relative displacement, rate, acceleration (from the
  equations of motion, never by differencing) and force;
* windows of whole firing cycles, cut from the end of a trace;
* the metrics of MODEL_NOTES §9: peak-to-peak (P-P) relative mesh
  acceleration, the impact type and contact statistics per gear pair, the
  clutch's deflection and torque range and the damper's stopper contact;
* the steady-state detector (:class:`SteadyStateDetector`).

A gear pair is *in contact* on the drive flank while ``delta > b/2`` and on the
coast flank while ``delta < -b/2``:

* ``no-impact``: it never leaves contact;
* ``single-sided``: it leaves contact but touches only one flank;
* ``double-sided``: it touches both flanks.
"""

from collections import deque
from dataclasses import asdict, dataclass, field
import enum
import math
from typing import Mapping, Sequence, Union

import numpy as np

from rattle_sim.errors import InputError, ParameterError
from rattle_sim.jit import jitable
from rattle_sim.solve.simd import copy

__all__ = [
    'band_limited', 'classify_impact', 'combine', 'contact_side', 'count_impacts',
    'DOUBLE_SIDED', 'FIELDS', 'fill_row', 'format_pp', 'gear_metrics', 'GearMetrics', 'Impact',
    'IMPACT_TYPES', 'last_window', 'loose_labels', 'NO_IMPACT', 'pair_records', 'PAPER_PAIRS',
    'peak_to_peak', 'relative_change',
    'RollingWindow', 'sample_rate', 'SampleLayout', 'SINGLE_SIDED', 'spread', 'SteadyState',
    'stationary', 'SteadyStateDetector', 'TraceSpec', 'window_metrics', 'WindowMetrics',
    'worst_impact',
]


class Impact(str, enum.Enum):
    """Impact type of a gear pair over a window (MODEL_NOTES §9), mildest first."""

    NONE = 'no-impact'
    SINGLE = 'single-sided'
    DOUBLE = 'double-sided'

    def __str__(self) -> str:
        """Return the type's name as the paper writes it."""
        return self.value


#: Labels of the paper's two gear pairs (a preset without ``gearbox``): the engaged 3rd
#: and the unloaded 5th.
PAPER_PAIRS = ('engaged', 'unloaded')

NO_IMPACT = Impact.NONE
SINGLE_SIDED = Impact.SINGLE
DOUBLE_SIDED = Impact.DOUBLE

#: Impact types from the mildest to the most severe.
IMPACT_TYPES = tuple(Impact)

#: Quantities recorded per coupling in a sample row, in column order.
FIELDS = ('delta', 'rate', 'accel', 'force')

#: A sample at most this fraction of a sample interval past a window's start is in it.
_EDGE = 1e-9

#: Order of the measurement band's Butterworth low-pass (run twice: zero phase).
BAND_ORDER = 4

#: Periods of the band's corner frequency cut from each end of a band-limited window.
BAND_EDGE_PERIODS = 3.0


@jitable(inline=True)
def fill_row(row, base, t, state, s0, outputs, o0, n):
    """Write one sample row from ``row[base]``: t, delta (n), rate (n), accel (n), force (n).

    The one writer of the layout (:class:`SampleLayout`), for every engine.

    :param row: the row (or rows, flat), written in place
    :param base: the index of the row's first entry in ``row``
    :param t: time [s]
    :param state: holds the state [delta, rate] from index ``s0`` [rad or m, rad/s or m/s]
    :param outputs: holds the accelerations and then the coupling forces from index ``o0``
        [rad/s² or m/s², N·m or N]
    :param n: couplings
    """
    row[base] = t
    copy(state, s0, row, base + 1, 2 * n)
    copy(outputs, o0, row, base + 1 + 2 * n, 2 * n)


@dataclass(frozen=True)
class SampleLayout:
    """Column layout of sample rows: t, then delta, rate, accel and force per coupling.

    :param names: coupling names in relative-coordinate order
    :param roles: ``{role: coupling name}``, e.g. the analysed gear pairs
        (see :data:`rattle_sim.model.driveline.ROLES`)
    """

    names: tuple
    roles: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_driveline(cls, driveline) -> 'SampleLayout':
        """Return the layout of a driveline's couplings and roles."""
        return cls(tuple(driveline.coupling_names), dict(driveline.roles))

    @classmethod
    def from_columns(cls, columns: Sequence[str], roles: Mapping[str, str]) -> 'SampleLayout':
        """Return the layout whose :meth:`column_names` begin ``columns`` (e.g. from a bag)."""
        names = tuple(dict.fromkeys(c.split('.')[0] for c in columns[1:] if '.' in c))
        layout = cls(names, dict(roles))
        if list(columns[:layout.width]) != layout.column_names():
            msg = f'columns {list(columns[:8])}... are not a sample layout'
            raise InputError(msg)
        return layout

    @property
    def n(self) -> int:
        """Return the number of couplings."""
        return len(self.names)

    @property
    def width(self) -> int:
        """Return the number of columns."""
        return 1 + len(FIELDS) * self.n

    def column(self, name: str, quantity: str) -> int:
        """Return the column of ``quantity`` (delta, rate, accel, force) of coupling ``name``."""
        return 1 + FIELDS.index(quantity) * self.n + self.names.index(name)

    def role_column(self, role: str, quantity: str) -> int:
        """Return the column of ``quantity`` of the coupling that plays ``role``."""
        return self.column(self.roles[role], quantity)

    def column_names(self) -> list:
        """Return a label per column, e.g. ``engaged_mesh.accel``."""
        return ['t'] + [f'{name}.{q}' for q in FIELDS for name in self.names]

    def rows(self, count: int, out: Union[np.ndarray, None] = None) -> np.ndarray:
        """Return room for ``count`` sample rows: the caller's ``out``, or a new array.

        A caller that reads each advance's rows before the next (a window analysis)
        can pass the same ``out`` every time: fresh arrays of megabytes each cost
        their pages' first touch (about 0.7 ms per 5.6-MB window measured, 20 % of a
        10-s run of the exact engine at 100 kHz).

        :param count: rows needed
        :param out: the buffer to reuse: float64, C-contiguous, writeable, ``width``
            columns and at least ``count`` rows
        :raises ValueError: if ``out`` cannot hold them
        """
        if out is None:
            return np.empty((max(count, 1), self.width))
        if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.ndim == 2
                and out.flags.c_contiguous and out.flags.writeable
                and out.shape[1] == self.width and out.shape[0] >= count):
            shape = getattr(out, 'shape', None)
            msg = (f'out must be a writeable C-contiguous float64 array of at least '
                   f'({count}, {self.width}), got {shape}')
            raise InputError(msg)
        return out


@dataclass(frozen=True)
class TraceSpec:
    """What the metrics need to know about a driveline, besides its samples.

    :param layout: the sample layout (with the roles ``engaged_mesh``, ``clutch`` and,
        where there is one, ``damper``)
    :param half_backlash: b/2 of each gear pair of ``pairs`` [m]
    :param stopper: the damper's stopper angles ``(negative, positive)`` [rad],
        each a signed deflection or None (no stopper on that side)
    :param pairs: ``(label, coupling name)`` of each gear pair, in the gearbox's order
        (the paper's: ``engaged`` and ``unloaded``)
    """

    layout: SampleLayout
    half_backlash: tuple
    stopper: tuple = (None, None)
    pairs: tuple = (('engaged', 'engaged_mesh'), ('unloaded', 'unloaded_mesh'))

    @property
    def labels(self) -> tuple:
        """Return the gear pairs' labels."""
        return tuple(label for label, _ in self.pairs)

    @property
    def engaged_index(self) -> int:
        """Return the index of the engaged pair in :attr:`pairs`."""
        engaged = self.layout.roles.get('engaged_mesh')
        return next((i for i, (_, c) in enumerate(self.pairs) if c == engaged), 0)

    @classmethod
    def from_driveline(cls, driveline) -> 'TraceSpec':
        """Return the spec of a driveline (its gear pairs, its damper's stopper)."""
        pairs = tuple(driveline.gear_pairs.items())
        half = tuple(driveline.coupling(c).law.half_backlash for _, c in pairs)
        stopper = (None, None)
        if 'damper' in driveline.roles:
            law = driveline.role('damper').law
            neg = getattr(law, 'stopper_negative', None)
            pos = getattr(law, 'stopper_positive', None)
            shift = getattr(law, 'preload_angle', 0.0)
            stopper = (None if neg is None else shift - neg, None if pos is None else shift + pos)
        return cls(SampleLayout.from_driveline(driveline), half, stopper, pairs)

    @classmethod
    def from_description(cls, columns: Sequence[str], description: Mapping) -> 'TraceSpec':
        """Return the spec of recorded rows from the node's description (``rattle-sim params``).

        :param columns: the recorded column names
        :param description: the resolved parameter set recorded with the rows
        """
        couplings = description['couplings']
        roles = description.get('roles') or {'engaged_mesh': 'engaged_mesh',
                                             'unloaded_mesh': 'unloaded_mesh',
                                             'clutch': 'clutch_damper'}
        layout = SampleLayout.from_columns(columns, roles)
        pairs = tuple((description.get('gear_pairs') or {
            label: roles[f'{label}_mesh'] for label in PAPER_PAIRS
            if f'{label}_mesh' in roles}).items())
        half = tuple(0.5 * float(couplings[c]['backlash_m']) for _, c in pairs)
        stopper = (None, None)
        damper = couplings.get(roles.get('damper', ''), {})
        shift = float(damper.get('preload_angle_rad') or 0.0)
        neg, pos = damper.get('stopper_negative_rad'), damper.get('stopper_positive_rad')
        stopper = (None if neg is None else shift - float(neg),
                   None if pos is None else shift + float(pos))
        return cls(layout, half, stopper, pairs)


def peak_to_peak(values: np.ndarray) -> float:
    """Return max - min of ``values`` (0 for an empty array)."""
    values = np.asarray(values)
    return float(values.max() - values.min()) if values.size else 0.0


def contact_side(delta: np.ndarray, half_backlash: float) -> np.ndarray:
    """Return +1 on the drive flank, -1 on the coast flank and 0 in the gap, per sample.

    :param delta: relative mesh displacement [m]
    :param half_backlash: b/2 [m]
    """
    delta = np.asarray(delta, dtype=float)
    return (delta > half_backlash).astype(np.int8) - (delta < -half_backlash).astype(np.int8)


def worst_impact(*impacts: str) -> Impact:
    """Return the most severe of the given impact types."""
    return max((Impact(i) for i in impacts), key=IMPACT_TYPES.index)


def impact_type(touches_drive: bool, touches_coast: bool, leaves_contact: bool) -> Impact:
    """Return the impact type from what a trace did (MODEL_NOTES §9).

    :param touches_drive: some sample lies on the drive flank
    :param touches_coast: some sample lies on the coast flank
    :param leaves_contact: some sample lies inside the backlash
    """
    if touches_drive and touches_coast:
        return Impact.DOUBLE
    if not leaves_contact:
        return Impact.NONE
    return Impact.SINGLE


def _impact_of_sides(side: np.ndarray) -> Impact:
    return impact_type(bool(np.any(side > 0)), bool(np.any(side < 0)), bool(np.any(side == 0)))


def _entries(side: np.ndarray) -> int:
    return int(np.count_nonzero((side[1:] != 0) & (side[:-1] == 0)))


def classify_impact(delta: np.ndarray, half_backlash: float) -> Impact:
    """Return the impact type of a relative-displacement trace (MODEL_NOTES §9).

    :param delta: relative mesh displacement [m]
    :param half_backlash: b/2 [m]
    """
    return _impact_of_sides(contact_side(delta, half_backlash))


def count_impacts(delta: np.ndarray, half_backlash: float) -> int:
    """Return the number of impacts: entries into contact from the gap, on either flank."""
    return _entries(contact_side(delta, half_backlash))


@dataclass(frozen=True)
class GearMetrics:
    """Rattle metrics of one gear pair over a window.

    :param pp_acceleration_m_s2: peak-to-peak relative mesh acceleration [m/s²]
    :param impact: impact type
    :param out_of_contact_fraction: fraction of the window spent in the backlash
    :param impacts_per_cycle: impacts per firing cycle
    :param displacement_min_m: smallest relative displacement [m]
    :param displacement_max_m: largest relative displacement [m]
    :param pp_band_limited_m_s2: P-P of the acceleration after the measurement band's
        zero-phase low-pass [m/s²], or None without a band
    """

    pp_acceleration_m_s2: float
    impact: Impact
    out_of_contact_fraction: float
    impacts_per_cycle: float
    displacement_min_m: float
    displacement_max_m: float
    pp_band_limited_m_s2: Union[float, None] = None

    def to_dict(self) -> dict:
        """Return a JSON-ready dict."""
        data = asdict(self)
        data['impact'] = self.impact.value
        return data


def band_limited(values: np.ndarray, sample_rate_hz: float, band_hz: float) -> np.ndarray:
    """Return ``values`` after the measurement band: a zero-phase low-pass at ``band_hz``.

    A Butterworth low-pass of order :data:`BAND_ORDER` run forwards and backwards
    (scipy's ``sosfiltfilt``), so its gain is ``|H(f)|^2`` and it shifts no peak in
    time; the first and last :data:`BAND_EDGE_PERIODS` periods of ``band_hz`` carry
    the filter's start-up and are cut off.

    :param values: uniformly sampled signal
    :param sample_rate_hz: its sample rate [Hz]
    :param band_hz: the low-pass corner frequency [Hz], below the Nyquist frequency
    """
    from scipy.signal import butter, sosfiltfilt
    if not 0.0 < band_hz < 0.5 * sample_rate_hz:
        msg = f'the band must lie below the Nyquist frequency {0.5 * sample_rate_hz:g} Hz'
        raise ParameterError('band_hz', band_hz, msg)
    sos = butter(BAND_ORDER, band_hz, fs=sample_rate_hz, output='sos')
    values = np.asarray(values, dtype=float)
    if values.size < 4 * BAND_ORDER + 2:
        return values
    filtered = sosfiltfilt(sos, values)
    edge = min(int(BAND_EDGE_PERIODS * sample_rate_hz / band_hz), values.size // 4)
    return filtered[edge:values.size - edge]


def gear_metrics(delta: np.ndarray, accel: np.ndarray, half_backlash: float,
                 n_cycles: float, *, band_hz: Union[float, None] = None,
                 sample_rate_hz: Union[float, None] = None) -> GearMetrics:
    """Return the metrics of one gear pair from its sampled traces.

    :param delta: relative mesh displacement [m]
    :param accel: relative mesh acceleration from the equations of motion [m/s²]
    :param half_backlash: b/2 [m]
    :param n_cycles: number of firing cycles the window spans
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    :param sample_rate_hz: sample rate of the traces [Hz] (needed with a band)
    """
    side = contact_side(delta, half_backlash)  # computed once for every contact statistic
    banded = None
    if band_hz is not None:
        banded = peak_to_peak(band_limited(accel, sample_rate_hz, band_hz))
    return GearMetrics(
        pp_acceleration_m_s2=peak_to_peak(accel),
        impact=_impact_of_sides(side),
        out_of_contact_fraction=float(np.mean(side == 0)) if side.size else 0.0,
        impacts_per_cycle=_entries(side) / n_cycles if n_cycles > 0 else 0.0,
        displacement_min_m=float(np.min(delta)) if np.size(delta) else 0.0,
        displacement_max_m=float(np.max(delta)) if np.size(delta) else 0.0,
        pp_band_limited_m_s2=banded)


@dataclass(frozen=True)
class WindowMetrics:
    """The metrics of one window of a trace.

    :param pairs: metrics of each gear pair, in the gearbox's order
    :param clutch_deflection_range_rad: (min, max) of the clutch twist [rad]
    :param clutch_torque_range_nm: (min, max) of the clutch torque [N·m]
    :param stopper_contact_fraction: fraction of the window the damper spends on its
        stopper (0 without a stopper)
    :param start_s: time of the window's first sample [s]
    :param end_s: time of its last sample [s]
    :param band_hz: the measurement band of the band-limited P-P [Hz], or None
    :param labels: the pairs' labels (the paper's: ``engaged``, ``unloaded``)
    :param engaged_index: index of the engaged pair in ``pairs``
    """

    pairs: tuple
    clutch_deflection_range_rad: tuple
    clutch_torque_range_nm: tuple
    stopper_contact_fraction: float
    start_s: float
    end_s: float
    band_hz: Union[float, None] = None
    labels: tuple = PAPER_PAIRS
    engaged_index: int = 0

    @property
    def engaged(self) -> GearMetrics:
        """Return the engaged gear pair's metrics."""
        return self.pairs[self.engaged_index]

    @property
    def loose(self) -> dict:
        """Return ``{label: metrics}`` of the loose pairs, in the gearbox's order."""
        return {label: m for i, (label, m) in enumerate(zip(self.labels, self.pairs))
                if i != self.engaged_index}

    @property
    def unloaded(self) -> Union[GearMetrics, None]:
        """Return the first loose pair's metrics (the paper's unloaded pair), or None."""
        return next(iter(self.loose.values()), None)

    def pair(self, label: str) -> GearMetrics:
        """Return the metrics of the pair called ``label``."""
        return self.pairs[self.labels.index(label)]

    @property
    def paper_gearbox(self) -> bool:
        """Return True for the paper's two pairs (JSON keys ``engaged`` and ``unloaded``)."""
        return self.labels == PAPER_PAIRS and self.engaged_index == 0

    @property
    def impact(self) -> Impact:
        """Return the window's impact type: the most severe of the gear pairs'."""
        return worst_impact(*(g.impact for g in self.pairs))

    def pp(self) -> tuple:
        """Return each pair's P-P acceleration [m/s²] (the paper's: engaged, unloaded)."""
        return tuple(g.pp_acceleration_m_s2 for g in self.pairs)

    def pairs_dict(self) -> dict:
        """Return the JSON form of the pairs.

        The paper's gearbox: ``{'engaged': ..., 'unloaded': ...}`` as always; any other:
        ``engaged`` (the engaged pair's), ``gear`` (its label), ``loose`` (the loose
        pairs' labels) and ``pairs`` (``{label: metrics}`` of every pair).
        """
        if self.paper_gearbox:
            return {'engaged': self.engaged.to_dict(), 'unloaded': self.unloaded.to_dict()}
        return {'engaged': self.engaged.to_dict(), 'gear': self.labels[self.engaged_index],
                'loose': list(self.loose),
                'pairs': {label: g.to_dict() for label, g in zip(self.labels, self.pairs)}}

    def pp_dict(self) -> dict:
        """Return the P-P of each pair as ``<label>_pp_m_s2`` keys (JSON-ready)."""
        return {f'{label}_pp_m_s2': g.pp_acceleration_m_s2
                for label, g in zip(self.labels, self.pairs)}


def pair_records(record: Mapping) -> dict:
    """Return ``{label: metrics dict}`` of every pair of a JSON record (either form).

    :param record: a record with :meth:`WindowMetrics.pairs_dict`'s keys
    """
    if 'pairs' in record and isinstance(record['pairs'], Mapping):
        return dict(record['pairs'])
    return {label: record[label] for label in PAPER_PAIRS if label in record}


def loose_labels(record: Mapping) -> list:
    """Return the loose pairs' labels of a JSON record (the paper's: ``['unloaded']``)."""
    if 'loose' in record:
        return list(record['loose'])
    return [label for label in PAPER_PAIRS[1:] if label in record]


def last_window(rows: np.ndarray, length_s: float) -> np.ndarray:
    """Return the rows of the last ``length_s`` seconds of a trace (times ascending; a view)."""
    if not len(rows):
        return rows
    start = np.searchsorted(rows[:, 0], rows[-1, 0] - length_s * (1.0 + _EDGE), side='right')
    return rows[start:]


def sample_rate(rows: np.ndarray) -> Union[float, None]:
    """Return the sample rate of uniformly sampled rows [Hz] (None for fewer than two)."""
    return (len(rows) - 1) / (rows[-1, 0] - rows[0, 0]) if len(rows) > 1 else None


def window_metrics(rows: np.ndarray, spec: TraceSpec, firing_hz: float, *,
                   band_hz: Union[float, None] = None) -> WindowMetrics:
    """Return the metrics of a window of sample rows.

    :param rows: sample rows in the layout of ``spec`` (at least one)
    :param spec: the trace spec
    :param firing_hz: firing frequency [Hz], for impacts per cycle
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    """
    layout = spec.layout
    cycles = (rows[-1, 0] - rows[0, 0]) * firing_hz if len(rows) > 1 else 0.0
    rate = sample_rate(rows)
    band = band_hz if rate is not None else None
    gears = tuple(gear_metrics(rows[:, layout.column(coupling, 'delta')],
                               rows[:, layout.column(coupling, 'accel')], hb, cycles,
                               band_hz=band, sample_rate_hz=rate)
                  for (_, coupling), hb in zip(spec.pairs, spec.half_backlash))
    twist = rows[:, layout.role_column('clutch', 'delta')]
    torque = rows[:, layout.role_column('clutch', 'force')]
    on_stopper = np.zeros(len(rows), dtype=bool)
    if 'damper' in layout.roles and any(s is not None for s in spec.stopper):
        damper = rows[:, layout.role_column('damper', 'delta')]
        neg, pos = spec.stopper
        if neg is not None:
            on_stopper |= damper < neg
        if pos is not None:
            on_stopper |= damper > pos
    return WindowMetrics(gears, (float(twist.min()), float(twist.max())),
                         (float(torque.min()), float(torque.max())),
                         float(on_stopper.mean()) if len(rows) else 0.0,
                         float(rows[0, 0]), float(rows[-1, 0]), band, spec.labels,
                         spec.engaged_index)


def format_pp(value) -> str:
    """Return a P-P value [m/s²] for tables: 4 significant digits, no exponent ('—' if None)."""
    if value is None:
        return '—'
    return f'{value:.0f}' if abs(value) >= 1e4 else f'{value:.4g}'


def relative_change(new: float, old: float) -> float:
    """Return |new - old| / max(|new|, |old|), or 0 when both are zero."""
    scale = max(abs(new), abs(old))
    return abs(new - old) / scale if scale > 0.0 else 0.0


class RollingWindow:
    """The most recent samples of a live trace, and their metrics on demand.

    Appending a chunk keeps its rows; chunks older than ``keep_s`` are dropped.

    :param spec: the trace spec
    :param keep_s: how much of the trace is kept [s] (the longest window asked for)
    :param band_hz: measurement band of the band-limited P-P [Hz], or None
    """

    def __init__(self, spec: TraceSpec, keep_s: float, *,
                 band_hz: Union[float, None] = None) -> None:
        self.spec = spec
        self.keep_s = float(keep_s)
        self.band_hz = band_hz
        self._chunks = deque()

    def add(self, rows: np.ndarray) -> None:
        """Append new sample rows and drop those older than ``keep_s``."""
        if not len(rows):
            return
        self._chunks.append(rows)
        t_end = rows[-1, 0]
        while len(self._chunks) > 1 and self._chunks[0][-1, 0] < t_end - self.keep_s:
            self._chunks.popleft()

    def metrics(self, firing_hz: float, window_s: Union[float, None] = None
                ) -> Union[WindowMetrics, None]:
        """Return the metrics over the last ``window_s`` (default ``keep_s``), or None.

        None means that no sample has arrived yet; before a whole window has been
        kept, the metrics cover what there is.
        """
        if not self._chunks:
            return None
        length = self.keep_s if window_s is None else float(window_s)
        return window_metrics(last_window(np.concatenate(list(self._chunks)), length),
                              self.spec, firing_hz, band_hz=self.band_hz)


def combine(windows: Sequence[WindowMetrics]) -> WindowMetrics:
    """Return the metrics of consecutive windows of equal length taken together.

    The impact type is the most severe, contact fractions and impact rates are
    averaged, ranges span all windows; the P-P is the mean of the windows' P-P
    (a rattling trace is chaotic and has no single P-P).
    """
    def gear(items: list) -> GearMetrics:
        banded = [g.pp_band_limited_m_s2 for g in items]
        return GearMetrics(
            pp_acceleration_m_s2=float(np.mean([g.pp_acceleration_m_s2 for g in items])),
            impact=worst_impact(*(g.impact for g in items)),
            out_of_contact_fraction=float(np.mean([g.out_of_contact_fraction for g in items])),
            impacts_per_cycle=float(np.mean([g.impacts_per_cycle for g in items])),
            displacement_min_m=min(g.displacement_min_m for g in items),
            displacement_max_m=max(g.displacement_max_m for g in items),
            pp_band_limited_m_s2=None if None in banded else float(np.mean(banded)))
    return WindowMetrics(
        tuple(gear([w.pairs[i] for w in windows]) for i in range(len(windows[0].pairs))),
        (min(w.clutch_deflection_range_rad[0] for w in windows),
         max(w.clutch_deflection_range_rad[1] for w in windows)),
        (min(w.clutch_torque_range_nm[0] for w in windows),
         max(w.clutch_torque_range_nm[1] for w in windows)),
        float(np.mean([w.stopper_contact_fraction for w in windows])),
        windows[0].start_s, windows[-1].end_s, windows[-1].band_hz, windows[0].labels,
        windows[0].engaged_index)


def spread(values: Sequence[float]) -> dict:
    """Return the mean, standard deviation, min and max of window values (JSON-ready)."""
    values = np.asarray(values, dtype=float)
    return {'mean': float(values.mean()), 'std': float(values.std(ddof=1)) if values.size > 1
            else 0.0, 'min': float(values.min()), 'max': float(values.max())}


@dataclass(frozen=True)
class SteadyState:
    """When a trace has reached its steady state (see :class:`SteadyStateDetector`).

    :param cycles: firing cycles per window N
    :param tolerance: largest remaining drift of a quiet trace's P-P and mean
        damper deflection, relative (0.005: 0.5 %)
    :param decay_s: the slowest transient's decay time tau [s]; None takes it from
        the scenario's damped linear modes (:func:`rattle_sim.model.linear.slowest_decay_s`)
    :param statistics_windows: windows that a rattling trace's statistics cover
    :param max_duration_s: give up (unconverged) after this much simulated time [s]
    """

    cycles: int = 20
    tolerance: float = 0.005
    decay_s: Union[float, None] = None
    statistics_windows: int = 10
    max_duration_s: float = 40.0

    def __post_init__(self) -> None:
        """Validate the options."""
        if int(self.cycles) != self.cycles or self.cycles < 1:
            raise InputError(f'cycles must be a whole number >= 1, got {self.cycles!r}')
        if not 0.0 < self.tolerance < 1.0:
            raise InputError(f'tolerance must lie in (0, 1), got {self.tolerance!r}')
        if self.decay_s is not None and not self.decay_s > 0.0:
            raise InputError(f'decay_s must be positive, got {self.decay_s!r}')
        if self.statistics_windows < 2:
            raise InputError(f'statistics_windows must be >= 2, got {self.statistics_windows!r}')
        if not self.max_duration_s > 0.0:
            raise InputError(f'max_duration_s must be positive, got {self.max_duration_s!r}')


#: Standard errors the two halves of a rattling trace's statistics windows may differ by
#: (about 95 % of stationary sequences pass).
TREND_Z = 2.0


def stationary(values: Sequence[float], tolerance: float) -> bool:
    """Return True if window values show no trend: their two halves agree in the mean.

    The means of the first and the second half may differ by :data:`TREND_Z` standard
    errors of that difference, plus ``tolerance`` of the mean (a settled periodic
    trace has no spread at all).

    :param values: a quantity per window, oldest first (at least two)
    :param tolerance: relative allowance
    """
    values = np.asarray(values, dtype=float)
    half = values.size // 2
    if half < 1:
        return True
    first, second = values[:half], values[values.size - half:]
    error = math.sqrt((first.var(ddof=1) + second.var(ddof=1)) / half) if half > 1 else 0.0
    allowed = TREND_Z * error + tolerance * abs(float(values.mean()))
    return abs(float(second.mean() - first.mean())) <= allowed


@dataclass
class WindowRecord:
    """What the detector keeps of one window.

    :param metrics: the window's metrics
    :param damper_mean_rad: mean deflection of the damper over the window [rad]
    :param damper_range_rad: its max - min over the window [rad]
    """

    metrics: WindowMetrics
    damper_mean_rad: float
    damper_range_rad: float

    def to_dict(self) -> dict:
        """Return the JSON form listed by ``run --json`` under ``windows``."""
        return {'t_end_s': self.metrics.end_s, **self.metrics.pp_dict(),
                'damper_mean_rad': self.damper_mean_rad, 'impact': self.metrics.impact.value}


#: Smallest damper range a drift is measured against [rad] (a locked damper has none).
DAMPER_RANGE_FLOOR = 1e-4


class SteadyStateDetector:
    """Decides, window after window, whether a trace has reached its steady state.

    Two kinds of steady state:

    * *quiet* (no impact in any window of the last decay time): the slowest
      transient decays like ``exp(-t/tau)``, so a drift ``D`` over the span
      ``tau`` leaves at most ``D / (e - 1)`` still to come.  The trace is steady
      when that bound stays below ``tolerance`` for both gear pairs' P-P and for
      the damper's mean deflection (relative to its range in the window), at two
      successive windows.  Measured against the window one ``tau`` earlier, a
      slow drift cannot hide as it can between adjacent windows.
    * *statistical* (impacts): rattle is chaotic and has no single P-P.  After
      one ``tau`` of settling the trace is steady once the last
      ``statistics_windows`` windows show no trend (:func:`stationary`); its P-P
      is reported as their mean and spread.  A rattle regime can drift for
      several ``tau`` before it settles (clutch B in coast rattles double-sided
      for about 5 s at zeta = 0.1 before it settles single-sided), which the
      linear modes do not see.

    :param criterion: the criterion, its decay time resolved
    :param damper_column: column of the damper's deflection in the rows, or None
    """

    def __init__(self, criterion: SteadyState,
                 damper_column: Union[int, None] = None) -> None:
        if criterion.decay_s is None:
            raise InputError('the criterion needs its decay time')
        self.criterion = criterion
        self.damper_column = damper_column
        self.records = []
        self.kind = None
        self._agreeing = 0

    def add(self, rows: np.ndarray, metrics: WindowMetrics) -> bool:
        """Record one full window; return True once the trace is steady.

        :param rows: the window's sample rows
        :param metrics: their metrics
        """
        if self.damper_column is None:
            mean, extent = 0.0, 0.0
        else:
            twist = rows[:, self.damper_column]
            mean, extent = float(twist.mean()), float(twist.max() - twist.min())
        self.records.append(WindowRecord(metrics, mean, extent))
        self.kind = self._decide()
        return self.kind is not None

    def _decide(self) -> Union[str, None]:
        c = self.criterion
        last = self.records[-1]
        t = last.metrics.end_s
        span = min(c.decay_s, c.max_duration_s)
        if t < span - 1e-9:
            return None
        recent = [r for r in self.records if r.metrics.start_s >= t - span - 1e-9]
        past = [r for r in self.records if r.metrics.end_s <= t - span + 1e-9]
        if any(r.metrics.impact != Impact.NONE for r in recent):
            self._agreeing = 0
            settled = [r for r in self.records if r.metrics.start_s >= span - 1e-9]
            if len(settled) < c.statistics_windows:
                return None
            chosen = settled[-c.statistics_windows:]
            return 'statistical' if all(stationary([r.metrics.pp()[i] for r in chosen],
                                                   c.tolerance)
                                        for i in range(len(last.metrics.pairs))) else None
        if not past:
            return None
        then = past[-1]
        bound = 1.0 / (math.e ** ((t - then.metrics.end_s) / c.decay_s) - 1.0)
        scale = max(last.damper_range_rad, DAMPER_RANGE_FLOOR)
        drifts = [relative_change(a, b) for a, b in zip(last.metrics.pp(), then.metrics.pp())]
        drifts.append(abs(last.damper_mean_rad - then.damper_mean_rad) / scale)
        self._agreeing = self._agreeing + 1 if max(drifts) * bound <= c.tolerance else 0
        return 'quiet' if self._agreeing >= 2 else None

    def statistics(self) -> tuple:
        """Return the windows the result covers: the last one (quiet) or the last few."""
        if self.kind == 'statistical':
            return self.records[-self.criterion.statistics_windows:]
        return self.records[-1:]
