"""The node's messages as CDR bytes: serialized once, then rewritten in place.

Building a ROS message in Python and converting it for rcl costs some 15 to 30 µs;
the node publishes three per 1 ms period.  The messages' structure never changes
(the same coupling names, the same layout label), only their numbers do.  So a
:class:`WireTemplate` serializes a message once, with a distinct sentinel in each
number it will rewrite, finds the sentinels' bytes in the result and keeps numpy
views of them.  Filling a template writes the numbers into those views and returns
``bytes``, which ``Publisher.publish`` sends as a serialized message (rclpy's
``publish_raw``) and a bag records as they are.  The bytes decode to the same
message, field by field, as the one built from scratch (a test checks it).

Inputs go the other way: :func:`float64_value` reads a ``std_msgs/msg/Float64`` from
its CDR bytes.
"""

import struct
from typing import Sequence

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from rattle_sim.errors import InputError, NodeError
from rattle_sim.ros.topics import MESH_ACCELERATION_LABEL, split_stamp

__all__ = ['ClockWire', 'float64_value', 'JointStateWire', 'MeshAccelerationWire',
           'WireTemplate']

#: CDR encapsulation identifiers (the first two bytes): plain CDR and XCDR2, big or little
#: endian; the low bit is the byte order (1: little endian).
_ENCAPSULATIONS = {0x0000: '>', 0x0001: '<', 0x0006: '>', 0x0007: '<', 0x0008: '>',
                   0x0009: '<', 0x000a: '>', 0x000b: '<'}

#: The sentinel stamp: a second count and a nanosecond count that no template holds
#: elsewhere (checked: each sentinel must occur exactly once).
_SENTINEL_SEC, _SENTINEL_NANOSEC = 0x5E17_A3C1, 0x3ADE_68B1


def _sentinels(start: int, count: int) -> list:
    """Return ``count`` distinct doubles whose bytes occur nowhere else in a template."""
    return [-1.234567890123e-301 * (1.0 + (start + k) * 2.0 ** -30) for k in range(count)]


class WireTemplate:
    """A serialized message whose stamp and float64 arrays are rewritten in place.

    :meth:`batch` returns the bytes of several messages at once: a buffer holds one
    copy of the template per message, its numbers rewritten by array operations.

    :param msg: the message, with the sentinel stamp (if ``stamped``) and each
        rewritten array filled with :func:`_sentinels` (arrays in the order given)
    :param arrays: the length of each rewritten float64 array, in sentinel order
    :param stamped: whether the message has a ``builtin_interfaces/Time`` to rewrite
    :raises NodeError: if a sentinel is not found exactly once (a changed message
        definition), so that a template is never silently wrong
    """

    def __init__(self, msg, arrays: Sequence[int], *, stamped: bool) -> None:
        template = serialize_message(msg)
        self._order = _ENCAPSULATIONS.get(int.from_bytes(template[:2], 'big'))
        if self._order is None:
            raise NodeError(f'unknown CDR encapsulation {template[:2].hex()}')
        self._template = np.frombuffer(template, dtype=np.uint8)
        self._pack_stamp = struct.Struct(f'{self._order}iI').pack_into
        self._stamp_at = _find(template, struct.pack(f'{self._order}iI', _SENTINEL_SEC,
                                                     _SENTINEL_NANOSEC)) if stamped else None
        self._arrays = []
        start = 0
        for count in arrays:
            pattern = struct.pack(f'{self._order}{count}d', *_sentinels(start, count))
            self._arrays.append((_find(template, pattern), count))
            start += count
        self._grow(1)

    def _grow(self, rows: int) -> None:
        """Make room for ``rows`` messages: the template, once per row, and views of it."""
        size = len(self._template)
        self._buffer = bytearray(self._template.tobytes() * rows)
        self._memory = memoryview(self._buffer)
        self._views = [np.ndarray((rows, count), dtype=f'{self._order}f8', buffer=self._buffer,
                                  offset=offset, strides=(size, 8))
                       for offset, count in self._arrays]
        self._rows = rows

    def batch(self, stamps: Sequence[tuple], *arrays: np.ndarray) -> list:
        """Return the bytes of one message per stamp.

        :param stamps: per message ``(sec, nanosec)`` (:func:`rattle_sim.ros.topics.split_stamp`;
            ignored by an unstamped message)
        :param arrays: the values of each rewritten array, shape (messages, its length) each
        """
        k, size = len(stamps), len(self._template)
        if k > self._rows:
            self._grow(k)
        if self._stamp_at is not None:
            pack, at, buffer = self._pack_stamp, self._stamp_at, self._buffer
            for j, (sec, nanosec) in enumerate(stamps):
                pack(buffer, at + j * size, sec, nanosec)
        for view, values in zip(self._views, arrays):
            view[:k] = values
        memory = self._memory
        return [bytes(memory[j * size:(j + 1) * size]) for j in range(k)]

    def fill(self, t: float, *arrays) -> bytes:
        """Return the bytes of one message with stamp ``t`` [s] and these arrays' values."""
        return self.batch((split_stamp(t),), *(np.asarray(a)[None] for a in arrays))[0]


def _find(template: bytes, pattern: bytes) -> int:
    at = template.find(pattern)
    if at < 0 or template.find(pattern, at + 1) >= 0:
        raise NodeError('a message template sentinel is not found exactly once')
    return at


class JointStateWire(WireTemplate):
    """``sensor_msgs/msg/JointState`` of the couplings: position, velocity and effort.

    :param names: the coupling names, one entry each
    """

    def __init__(self, names: Sequence[str]) -> None:
        n = len(names)
        msg = JointState(name=list(names), position=_sentinels(0, n),
                         velocity=_sentinels(n, n), effort=_sentinels(2 * n, n))
        msg.header.stamp.sec, msg.header.stamp.nanosec = _SENTINEL_SEC, _SENTINEL_NANOSEC
        super().__init__(msg, (n, n, n), stamped=True)


class MeshAccelerationWire(WireTemplate):
    """``std_msgs/msg/Float64MultiArray`` of the relative mesh accelerations, labelled.

    :param names: the gear pairs' couplings, one entry each, in the gearbox's order (the
        label joins them with commas; the paper's: :data:`MESH_ACCELERATION_LABEL`)
    """

    def __init__(self, names: Sequence[str] = MESH_ACCELERATION_LABEL.split(',')) -> None:
        count = len(names)
        msg = Float64MultiArray(data=_sentinels(0, count))
        msg.layout.dim = [MultiArrayDimension(label=','.join(names), size=count,
                                              stride=count)]
        super().__init__(msg, (count,), stamped=False)


class ClockWire(WireTemplate):
    """``rosgraph_msgs/msg/Clock``."""

    def __init__(self) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = _SENTINEL_SEC, _SENTINEL_NANOSEC
        super().__init__(msg, (), stamped=True)


def float64_value(data: bytes) -> float:
    """Return the value of a serialized ``std_msgs/msg/Float64``.

    :raises InputError: if the bytes are not one (a malformed message)
    """
    order = _ENCAPSULATIONS.get(int.from_bytes(data[:2], 'big')) if len(data) >= 12 else None
    if order is None:
        try:
            return float(deserialize_message(bytes(data), Float64).data)
        except Exception:  # rclpy raises its own types for malformed CDR
            raise InputError(f'a malformed std_msgs/msg/Float64 of {len(data)} bytes') from None
    return struct.unpack_from(f'{order}d', data, 4)[0]
