"""The recorded integrator output, ``/driveline/state``: its profiles, its messages, its batching.

The node hands every chunk of integrator samples to a :class:`StateRecorder`,
which batches them into messages for a bag writer (see
:class:`rattle_sim.ros.recording.BagRecorder`).  Two profiles:

``analysis`` (the default)
    what offline P-P and impact analysis and the plots need, and nothing
    else: per gear pair its relative displacement and acceleration, the
    clutch's (and the damper's) twist and torque.  One
    ``std_msgs/msg/Float32MultiArray`` per batch; the time is implicit.
    The layout's first dimension is labelled
    ``sample k0=K dk=D rate_hz=R throttle=X engine_rpm=N firing_hz=F run=U``: row
    ``j`` was sampled at ``(K + j D) / R`` seconds of the recording (``R`` the
    integrator's sample rate, ``D`` the decimation), under the given throttle
    [0..1], engine speed [rpm] and firing frequency [Hz], in run ``U`` (0, then
    one more after each reset of the simulation); a batch ends where they change.
    The second dimension's label lists the columns, ``<coupling>.<quantity>``
    separated by commas.  float32 keeps 24 bits of
    mantissa: 6e-8 relative, i.e. 6e-12 m on a 0.1 mm displacement and 6e-8
    of a P-P acceleration.
``full``
    every column of the sample layout in float64, as earlier bags: one
    ``std_msgs/msg/Float64MultiArray`` per batch whose second dimension is
    labelled ``t,<coupling>.delta|rate|accel|force...,throttle,engine_rpm,firing_hz``
    and whose first is ``sample run=U``; ``t`` is the recording's time.

The recording's time is the simulated time, continued across resets: after a
reset the simulation starts again at t = 0, and its samples are recorded from
the end of the run before on (see :meth:`StateRecorder.reset`), so that a bag's
time never goes back.  The messages' log time is the recording time of their
last sample.  This module does not import rclpy.
"""

from dataclasses import dataclass
import math
import threading
from typing import Sequence, Union

import numpy as np

from rattle_sim.errors import BagError, ParameterError
from rattle_sim.solve.engines import DEFAULT_SAMPLE_RATE_HZ
from rattle_sim.solve.trace import FIELDS, SampleLayout

__all__ = ['ANALYSIS', 'analysis_columns', 'decode_state', 'FULL', 'INPUT_COLUMNS',
           'PROFILES', 'STATE_BATCH_ROWS', 'STATE_TOPIC', 'StateBatch', 'StateRecorder',
           'state_message', 'typestore']

#: Topic of the high-rate integrator output.
STATE_TOPIC = '/driveline/state'

#: The compact profile: what offline analysis needs, in float32, time implicit.
ANALYSIS = 'analysis'

#: Every column of the sample layout in float64.
FULL = 'full'

#: The recording profiles, the default first.
PROFILES = (ANALYSIS, FULL)

#: Message type of each profile.
MESSAGE_TYPES = {ANALYSIS: 'std_msgs/msg/Float32MultiArray',
                 FULL: 'std_msgs/msg/Float64MultiArray'}

#: Samples per message at most.
STATE_BATCH_ROWS = 1000

#: The operator's inputs recorded with every sample (the last columns of a full batch).
INPUT_COLUMNS = ('throttle', 'engine_rpm', 'firing_hz')

#: Quantities recorded per role in the analysis profile.
ROLE_QUANTITIES = (('engaged_mesh', ('delta', 'accel')), ('unloaded_mesh', ('delta', 'accel')),
                   ('clutch', ('delta', 'force')), ('damper', ('delta', 'force')))

#: Quantities recorded per gear pair in the analysis profile, and the suffix of a gear
#: pair's coupling name (``engaged_mesh``, ``unloaded_mesh``; a gearbox's ``<pair>_mesh``).
MESH_QUANTITIES = ('delta', 'accel')
MESH_SUFFIX = '_mesh'

#: The first word of the sample dimension's label.
SAMPLE_LABEL = 'sample'


def typestore():
    """Return the rosbags type store of ROS 2 Jazzy (the message definitions; cached)."""
    from rosbags.typesys import get_typestore, Stores  # here: only a recording needs it

    return get_typestore(Stores.ROS2_JAZZY)


def analysis_columns(layout: SampleLayout) -> list:
    """Return the ``<coupling>.<quantity>`` columns of the analysis profile, in layout order.

    :param layout: the sample layout of the recorded driveline, with its roles
    """
    wanted = set()
    for role, quantities in ROLE_QUANTITIES:
        if role in layout.roles:
            wanted.update((layout.roles[role], q) for q in quantities)
    for name in layout.names:  # every gear pair of a gearbox: the couplings <pair>_mesh
        if name.endswith(MESH_SUFFIX):
            wanted.update((name, q) for q in MESH_QUANTITIES)
    return [f'{name}.{q}' for q in FIELDS for name in layout.names if (name, q) in wanted]


@dataclass(frozen=True)
class StateBatch:
    """Decoded samples of one ``/driveline/state`` message, whatever its profile.

    :param t: sample times [s], shape (m,)
    :param columns: names of the data columns, ``<coupling>.<quantity>``
    :param data: the samples, shape (m, len(columns)) (float32 or float64)
    :param throttle: throttle per sample, shape (m,)
    :param engine_rpm: engine speed per sample [rpm], shape (m,)
    :param firing_hz: firing frequency per sample [Hz], shape (m,)
    :param index: ``(k0, dk, rate_hz)`` of an analysis batch (sample ``j`` at
        ``(k0 + j dk) / rate_hz``), or None for a full one
    :param run: the run of the samples: 0, and one more after each reset
    """

    t: np.ndarray
    columns: tuple
    data: np.ndarray
    throttle: np.ndarray
    engine_rpm: np.ndarray
    firing_hz: np.ndarray
    index: Union[tuple, None] = None
    run: int = 0

    def __len__(self) -> int:
        """Return the number of samples."""
        return len(self.t)


def state_message(store, profile: str, rows: np.ndarray, columns: Sequence[str],
                  sample_label: str = SAMPLE_LABEL) -> bytes:
    """Serialize sample rows as the profile's MultiArray (CDR).

    :param store: rosbags type store
    :param profile: :data:`ANALYSIS` or :data:`FULL`
    :param rows: samples, shape (m, len(columns))
    :param columns: their column names
    :param sample_label: label of the sample dimension (see the module docstring)
    """
    msgtype = MESSAGE_TYPES[profile]
    dtype = np.float32 if profile == ANALYSIS else np.float64
    types = store.types
    dim = types['std_msgs/msg/MultiArrayDimension']
    rows = np.ascontiguousarray(rows, dtype=dtype)
    layout = types['std_msgs/msg/MultiArrayLayout'](
        dim=[dim(label=sample_label, size=rows.shape[0], stride=rows.size),
             dim(label=','.join(columns), size=rows.shape[1], stride=rows.shape[1])],
        data_offset=0)
    return bytes(store.serialize_cdr(types[msgtype](layout=layout, data=rows.ravel()),
                                     msgtype))


def _sample_label(k0: int, dk: int, rate_hz: float, inputs: tuple, run: int) -> str:
    throttle, rpm, firing = inputs
    return (f'{SAMPLE_LABEL} k0={k0} dk={dk} rate_hz={rate_hz!r} throttle={throttle!r} '
            f'engine_rpm={rpm!r} firing_hz={firing!r} run={run}')


def _parse_label(label: str) -> dict:
    words = label.split()
    if not words or words[0] != SAMPLE_LABEL:
        msg = f'unexpected sample dimension label {label[:60]!r}'
        raise BagError(msg)
    return dict(w.split('=', 1) for w in words[1:])


def decode_state(msg) -> StateBatch:
    """Return the samples of a decoded ``/driveline/state`` message (either profile).

    :param msg: the message, deserialized by rosbags
    :raises BagError: if its layout is not a state batch's
    """
    dims = msg.layout.dim
    if len(dims) != 2:
        msg_ = f'a state batch has two dimensions, not {len(dims)}'
        raise BagError(msg_)
    m, width = int(dims[0].size), int(dims[1].size)
    columns = tuple(dims[1].label.split(','))
    data = np.asarray(msg.data)
    if len(columns) != width or data.size != m * width:
        msg_ = f'state batch of {data.size} values does not fill {m} x {width} ({len(columns)} ' \
               'labelled columns)'
        raise BagError(msg_)
    data = data.reshape(m, width)
    meta = _parse_label(dims[0].label)
    run = int(meta.get('run', 0))
    if 'k0' not in meta:  # a full batch: t, the layout's columns, then the inputs
        if columns[0] != 't' or tuple(columns[-3:]) != INPUT_COLUMNS:
            msg_ = f'full state columns {list(columns[:3])}... do not begin with t and end ' \
                   f'with {list(INPUT_COLUMNS)}'
            raise BagError(msg_)
        return StateBatch(data[:, 0], columns[1:-3], data[:, 1:-3], data[:, -3], data[:, -2],
                          data[:, -1], run=run)
    k0, dk, rate = int(meta['k0']), int(meta['dk']), float(meta['rate_hz'])
    t = (k0 + dk * np.arange(m, dtype=np.int64)) * (1.0 / rate)
    return StateBatch(t, columns, data, np.full(m, float(meta['throttle'])),
                      np.full(m, float(meta['engine_rpm'])), np.full(m, float(meta['firing_hz'])),
                      (k0, dk, rate), run)


class StateRecorder:
    """Batches the integrator's samples into ``/driveline/state`` messages for a bag.

    Thread-safe: the integration thread adds, any thread may flush.

    :param recorder: the bag writer (``write(topic, msgtype, timestamp_ns, payload)``)
    :param layout: the sample layout of the rows that will be added
    :param profile: :data:`ANALYSIS` (default) or :data:`FULL`
    :param rate_hz: recorded sample rate [Hz]; must divide ``sample_rate_hz``
    :param sample_rate_hz: the integrator's sample rate [Hz]: row ``k`` is at ``k / rate``
    :param batch_rows: samples per message at most
    :raises ParameterError: for an unknown profile or a rate that does not divide
    """

    def __init__(self, recorder, layout: SampleLayout, *, profile: str = ANALYSIS,
                 rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                 sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ,
                 batch_rows: int = STATE_BATCH_ROWS) -> None:
        if profile not in PROFILES:
            raise ParameterError('record_profile', profile, f'must be one of {list(PROFILES)}')
        ratio = sample_rate_hz / rate_hz if rate_hz > 0.0 and math.isfinite(rate_hz) else 0.0
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
            raise ParameterError('record_rate_hz', rate_hz, 'must divide the internal sample '
                                 f'rate {sample_rate_hz:g} Hz')
        self.recorder = recorder
        self.layout = layout
        self.profile = profile
        self.msgtype = MESSAGE_TYPES[profile]
        self.sample_rate_hz = float(sample_rate_hz)
        self.every = int(round(ratio))
        self.batch_rows = int(batch_rows)
        if profile == ANALYSIS:
            names = analysis_columns(layout)
            all_columns = layout.column_names()
            self.columns = names
            self._select = np.array([all_columns.index(c) for c in names])
        else:
            self.columns = layout.column_names() + list(INPUT_COLUMNS)
            self._select = None
        self.rows_recorded = 0
        self.messages = 0
        self.t_last_s = None
        #: The run being recorded: 0, and one more after each :meth:`reset`.
        self.run = 0
        self._offset_k = 0  # integrator samples before this run, in the recording's time
        self._store = typestore()
        self._lock = threading.Lock()
        self._pending = []
        self._pending_rows = 0
        self._pending_k0 = None
        self._pending_inputs = None
        describe = getattr(recorder, 'set_custom_data', None)
        if describe is not None:
            describe(record_profile=profile, record_rate_hz=f'{rate_hz:g}')

    def add(self, rows: np.ndarray, throttle: float, rpm: float, firing_hz: float) -> None:
        """Record a chunk of integrator samples taken under the given inputs.

        :param rows: samples in :attr:`layout`, shape (m, width), times ascending on the
            integrator's sample grid
        :param throttle: effective throttle during the chunk (0..1)
        :param rpm: engine speed during the chunk [rpm]
        :param firing_hz: firing frequency during the chunk [Hz]
        """
        if rows is None or not len(rows):
            return
        k = np.rint(rows[:, 0] * self.sample_rate_hz).astype(np.int64) + self._offset_k
        if self.every > 1:
            keep = k % self.every == 0
            rows, k = rows[keep], k[keep]
            if not len(rows):
                return
        inputs = (float(throttle), float(rpm), float(firing_hz))
        with self._lock:
            start = 0
            while start < len(rows):
                if self._pending_rows and (inputs != self._pending_inputs or
                                           k[start] != self._next_k()):
                    self._emit()
                if not self._pending_rows:
                    self._pending_k0, self._pending_inputs = int(k[start]), inputs
                stop = min(len(rows), start + self.batch_rows - self._pending_rows)
                self._pending.append(self._columns_of(rows[start:stop], inputs))
                self._pending_rows += stop - start
                start = stop
                if self._pending_rows >= self.batch_rows:
                    self._emit()

    def flush(self) -> None:
        """Hand the pending samples to the bag writer now (at shutdown, for example)."""
        with self._lock:
            self._emit()

    def reset(self, offset_s: float) -> None:
        """Start the next run: its samples (from t = 0 again) are recorded from ``offset_s``.

        :param offset_s: the recording's time of the new run's t = 0 [s], after every
            sample recorded so far
        """
        with self._lock:
            self._emit()
            self.run += 1
            self._offset_k = int(round(offset_s * self.sample_rate_hz))

    def _next_k(self) -> int:
        return self._pending_k0 + self._pending_rows * self.every

    def _columns_of(self, rows: np.ndarray, inputs: tuple) -> np.ndarray:
        if self._select is not None:
            return rows[:, self._select].astype(np.float32)
        out = np.empty((len(rows), rows.shape[1] + len(INPUT_COLUMNS)))
        out[:, :rows.shape[1]] = rows
        out[:, 0] += self._offset_k / self.sample_rate_hz  # the recording's time
        out[:, rows.shape[1]:] = inputs
        return out

    def _emit(self) -> None:
        if not self._pending_rows:
            return
        batch = self._pending[0] if len(self._pending) == 1 else np.concatenate(self._pending)
        k_last = self._pending_k0 + (self._pending_rows - 1) * self.every
        t_last = k_last * (1.0 / self.sample_rate_hz)
        label = f'{SAMPLE_LABEL} run={self.run}'
        if self.profile == ANALYSIS:
            label = _sample_label(self._pending_k0, self.every, self.sample_rate_hz,
                                  self._pending_inputs, self.run)
        payload = state_message(self._store, self.profile, batch, self.columns, label)
        self._pending, self._pending_rows = [], 0
        self.recorder.write(STATE_TOPIC, self.msgtype, int(round(t_last * 1e9)), payload)
        self.rows_recorded += len(batch)
        self.messages += 1
        self.t_last_s = t_last
