"""The node's diagnostics, assembled ROS-free: key/values, a level and a message.

One status per node on ``/diagnostics`` (about 1 Hz) holds, as strings:

* the simulation: ``condition``, ``throttle``, ``engine_rpm``, ``sim_time_s``;
* its timing: ``real_time_factor`` (achieved over the last second),
  ``missed_deadlines`` (ticks that started more than a period late),
  ``lateness_median_ms`` and ``lateness_p99_ms`` (of the recent ticks; ``n/a``
  while running free), ``dropped_behind_s`` and ``dropped_behind_count`` (the
  delays beyond ``max_catch_up_s`` that were given up, see
  :mod:`rattle_sim.live.pacing`);
* per input topic: ``<topic>_received``, ``<topic>_rejected`` and
  ``<topic>_lost`` (messages a publisher sent that never reached the node,
  from gaps in its sequence numbers; ``unknown`` while the topic has more than
  one publisher, whose numbers cannot be told apart);
* the recording: ``recording`` (the bag path, or ``off``) and, once it failed,
  ``recording_error``;
* the rattle metrics of the last window
  (:class:`rattle_sim.solve.trace.WindowMetrics`) per gear pair:
  ``<pair>_impact``, ``<pair>_pp_acceleration_m_s2``, ``<pair>_impacts_per_cycle``,
  and with a measurement band ``band_hz`` and ``<pair>_pp_band_limited_m_s2``.

The level is ERROR once the recording failed, else WARN while the driveline
rattles (an impact type other than no-impact) or a warning stands (another
``/clock`` publisher, for example), else OK.
"""

from dataclasses import dataclass, field
import math
from typing import Mapping, Sequence, Union

from rattle_sim.solve.trace import NO_IMPACT, WindowMetrics

__all__ = ['ERROR', 'graph_warnings', 'InputCounter', 'OK', 'Status', 'status', 'Timing', 'WARN']

#: Levels, as diagnostic_msgs/DiagnosticStatus numbers them.
OK, WARN, ERROR = 0, 1, 2


class InputCounter:
    """Counts of one input topic: messages received, rejected and lost.

    Lost messages are the gaps in the publisher's sequence numbers (each
    publisher numbers its messages 1, 2, 3, ...).  They are counted only while
    the topic has a single publisher (see :meth:`set_publishers`).
    """

    def __init__(self) -> None:
        self.received = 0
        self.rejected = 0
        self.lost = 0
        self.publishers = 1
        self._last = None

    def set_publishers(self, count: int) -> None:
        """Set how many publishers the topic has now (from the ROS graph).

        Going to or coming back from several publishers forgets the last sequence
        number (the one publisher left may be another); 0 and 1 (the graph may lag
        behind the first messages) do not.
        """
        if max(count, self.publishers) > 1 and count != self.publishers:
            self._last = None
        self.publishers = int(count)

    def receive(self, sequence: Union[int, None] = None) -> None:
        """Count a received message, with the publisher's sequence number if known."""
        self.received += 1
        if sequence is None or self.publishers > 1:
            self._last = None
            return
        if self._last is not None and sequence > self._last + 1:
            self.lost += sequence - self._last - 1
        self._last = sequence

    def reject(self) -> None:
        """Count a received message that was refused (NaN, out of range, wrong length)."""
        self.rejected += 1

    def values(self, prefix: str) -> dict:
        """Return ``{prefix_received, prefix_rejected, prefix_lost}`` as strings."""
        lost = str(self.lost) if self.publishers <= 1 else 'unknown'
        return {f'{prefix}_received': str(self.received),
                f'{prefix}_rejected': str(self.rejected), f'{prefix}_lost': lost}


@dataclass(frozen=True)
class Timing:
    """How the simulation keeps up with the wall clock.

    :param real_time_factor: achieved simulated / wall time over the last second
    :param missed_deadlines: ticks that started more than one period late
    :param lateness_s: (median, 99th percentile) lateness of the recent ticks [s]
        (NaN while running free)
    :param dropped_s: delay given up beyond max_catch_up_s [s of wall time]
    :param drops: how many times it was given up
    """

    real_time_factor: float
    missed_deadlines: int
    lateness_s: tuple = (math.nan, math.nan)
    dropped_s: float = 0.0
    drops: int = 0

    @classmethod
    def of(cls, pacer) -> 'Timing':
        """Return the figures of a :class:`~rattle_sim.live.pacing.Pacer` now."""
        paced = pacer.real_time_factor > 0.0
        return cls(pacer.achieved_factor(), pacer.missed,
                   pacer.lateness() if paced else (math.nan, math.nan), pacer.dropped_s,
                   pacer.drops)

    def drop_warning(self, max_catch_up_s: float) -> str:
        """Return the warning that the pacer dropped behind (see :mod:`rattle_sim.live.pacing`)."""
        return (f'fell more than max_catch_up_s = {max_catch_up_s:g} s behind the wall clock: '
                f'dropped behind instead of catching up (so far {self.drops} x, '
                f'{self.dropped_s:.3f} s in all)')

    def values(self) -> dict:
        """Return the timing key/values as strings."""
        def ms(seconds: float) -> str:
            return 'n/a' if math.isnan(seconds) else f'{seconds * 1e3:.2f}'
        return {'real_time_factor': f'{self.real_time_factor:.3f}',
                'missed_deadlines': str(self.missed_deadlines),
                'lateness_median_ms': ms(self.lateness_s[0]),
                'lateness_p99_ms': ms(self.lateness_s[1]),
                'dropped_behind_s': f'{self.dropped_s:.3f}',
                'dropped_behind_count': str(self.drops)}


def graph_warnings(*, clock_publishers: int, same_name: int, node_name: str) -> dict:
    """Return the standing warnings about the ROS graph, ``{key: one line}``.

    :param clock_publishers: publishers on ``/clock`` (this node's included)
    :param same_name: nodes of this node's fully qualified name (itself included)
    :param node_name: its fully qualified name
    """
    warnings = {}
    if clock_publishers > 1:
        warnings['clock'] = (f'{clock_publishers} publishers on /clock: use_sim_time clients '
                             'see their times interleaved (one simulator per ROS domain, or '
                             'remap /clock; see docs/guides/node.md)')
    if same_name > 1:
        warnings['name'] = f'{same_name} nodes are named {node_name}'
    return warnings


@dataclass(frozen=True)
class Status:
    """One diagnostic status: level, one-line message and ordered key/values.

    :param level: :data:`OK`, :data:`WARN` or :data:`ERROR`
    :param message: the summary line
    :param values: ``{key: value}`` as strings, in display order
    """

    level: int
    message: str
    values: dict = field(default_factory=dict)


def status(*, condition: str, throttle: float, rpm: float, sim_time_s: float, timing: Timing,
           metrics: Union[WindowMetrics, None], inputs: Mapping[str, InputCounter],
           recording: Union[str, None] = None, recording_error: Union[str, None] = None,
           warnings: Sequence[str] = ()) -> Status:
    """Return the node's diagnostic status.

    :param condition: ``wot``, ``coast`` or ``mixed``
    :param throttle: effective throttle 0..1
    :param rpm: engine speed [rev/min]
    :param sim_time_s: simulated time [s]
    :param timing: the pacing figures
    :param metrics: metrics of the last window, or None before the first sample
    :param inputs: ``{topic key: counter}`` per input topic
    :param recording: the bag path, or None when not recording
    :param recording_error: why the recording failed, or None
    :param warnings: standing warnings, each one line
    """
    values = {'condition': condition, 'throttle': f'{throttle:.3f}', 'engine_rpm': f'{rpm:g}',
              'sim_time_s': f'{sim_time_s:.4f}'}
    values.update(timing.values())
    for key, counter in inputs.items():
        values.update(counter.values(key))
    values['recording'] = str(recording) if recording else 'off'
    if recording_error:
        values['recording_error'] = recording_error
    parts = [f'recording failed: {recording_error}'] if recording_error else []
    parts += list(warnings)
    rattling = False
    if metrics is None:
        parts.append('starting')
    else:
        for label, m in zip(metrics.labels, metrics.pairs):  # the paper's: engaged, unloaded
            values[f'{label}_impact'] = m.impact.value
            values[f'{label}_pp_acceleration_m_s2'] = f'{m.pp_acceleration_m_s2:.6g}'
            values[f'{label}_impacts_per_cycle'] = f'{m.impacts_per_cycle:.3f}'
            if m.pp_band_limited_m_s2 is not None:
                values[f'{label}_pp_band_limited_m_s2'] = f'{m.pp_band_limited_m_s2:.6g}'
        if metrics.band_hz is not None:
            values['band_hz'] = f'{metrics.band_hz:g}'
        rattling = metrics.impact != NO_IMPACT
        if rattling and not metrics.paper_gearbox:
            which = ', '.join(f'{label} {m.impact}' for label, m in
                              zip(metrics.labels, metrics.pairs) if m.impact != NO_IMPACT)
            parts.append(f'rattle: {which}')
        else:
            parts.append(f'rattle: {metrics.impact}' if rattling else 'no-impact')
    level = ERROR if recording_error else WARN if rattling or warnings else OK
    return Status(level, '; '.join(parts), values)
