"""How a recording session ended, as a bag records it, and the verdict on it (ROS-free).

The bag writer (:mod:`rattle_sim.ros.recording`) records in ``metadata.yaml``'s
``custom_data`` (keys prefixed :data:`CUSTOM_PREFIX`) how the session it
recorded ended, one of:

``stopped``
    the recorder was closed (the node stopped: a signal, ``duration_s``, its
    parent's death): the node's last word reached the writer;
``recording_failed``
    writing failed (a full disk, an I/O error): the bag keeps what was on disk
    before the failure, finalised if the writer could still write its summary,
    and the session went on without recording;
``node_died``
    the writer's input ended without the node's last word: the node was
    killed or crashed.  ``sim_time_reached_s`` is the simulated time of the
    last message the node had handed to its recorder, so whatever is missing
    lies between the end of the bag's samples and that time.

A bag without these keys (written before they existed, or by another tool)
says nothing about its end; a finalised one counts as complete.
"""

from dataclasses import dataclass
import math
from typing import Mapping, Union

__all__ = ['CUSTOM_PREFIX', 'NODE_DIED', 'RECORDING_FAILED', 'SessionEnd', 'STOPPED']

#: Prefix of the ``custom_data`` keys of ``metadata.yaml`` written by rattle_sim.
CUSTOM_PREFIX = 'rattle_sim.'

#: The recorder was closed: the node's last word reached the writer.
STOPPED = 'stopped'
#: Writing failed; the bag keeps what was written before.
RECORDING_FAILED = 'recording_failed'
#: The writer's input ended without the node's last word.
NODE_DIED = 'node_died'

#: The ``custom_data`` keys (without the prefix).
KEYS = {'how': 'session_end', 'reason': 'stop_reason', 'error': 'recording_error',
        'reached_s': 'sim_time_reached_s'}


@dataclass(frozen=True)
class SessionEnd:
    """How a recording session ended.

    :param how: :data:`STOPPED`, :data:`RECORDING_FAILED`, :data:`NODE_DIED`, or None
        when the bag does not say
    :param reason: why the node stopped, as it said (``SIGINT``, ``the simulation ended``)
    :param error: the recording failure, one line
    :param reached_s: simulated time of the last message handed to the recorder [s]
    """

    how: Union[str, None] = None
    reason: Union[str, None] = None
    error: Union[str, None] = None
    reached_s: Union[float, None] = None

    @classmethod
    def from_custom_data(cls, custom: Union[Mapping, None]) -> 'SessionEnd':
        """Return the session end recorded in a ``custom_data`` mapping (prefixed keys)."""
        custom = custom if isinstance(custom, Mapping) else {}
        values = {field: custom.get(CUSTOM_PREFIX + key) for field, key in KEYS.items()}
        try:
            reached = float(values['reached_s'])
        except (TypeError, ValueError):
            reached = None
        values['reached_s'] = reached if reached is not None and math.isfinite(reached) else None
        return cls(**{k: (None if v is None else v if k == 'reached_s' else str(v))
                      for k, v in values.items()})

    def custom_data(self) -> dict:
        """Return the ``custom_data`` entries (unprefixed keys, string values) of this end."""
        out = {}
        for field, key in KEYS.items():
            value = getattr(self, field)
            if value is not None:
                out[key] = f'{value:.9f}' if field == 'reached_s' else str(value)
        return out

    @property
    def complete(self) -> bool:
        """Return True unless the session ended by the node's death or a recording failure."""
        return self.how not in (RECORDING_FAILED, NODE_DIED)

    def missing_s(self, end_s: Union[float, None]) -> Union[float, None]:
        """Return the most simulated time that can be missing after ``end_s``, or None.

        :param end_s: where the bag's samples end [s]
        """
        if self.how != NODE_DIED or self.reached_s is None or end_s is None:
            return None
        return max(self.reached_s - end_s, 0.0)

    def describe(self, end_s: Union[float, None] = None) -> str:
        """Return how the session ended, in a few words.

        :param end_s: where the bag's samples end [s], for what may be missing after a death
        """
        if self.how == STOPPED:
            return 'the session stopped' + (f' ({self.reason})' if self.reason else '')
        if self.how == RECORDING_FAILED:
            return 'the recording FAILED' + (f' ({self.error})' if self.error else '') + \
                '; the session went on without it'
        if self.how == NODE_DIED:
            missing = self.missing_s(end_s)
            if missing is None:
                return 'the node DIED (killed or crashed)'
            return (f'the node DIED (killed or crashed) after {self.reached_s:.3f} s simulated: '
                    f'up to {missing:.3f} s before its death is missing')
        return 'how the session ended is not recorded'
