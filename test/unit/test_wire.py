"""The node's messages from CDR templates decode to the messages built from scratch."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from rattle_sim.errors import InputError
from rattle_sim.ros import messages
from rattle_sim.ros.topics import split_stamp
from rattle_sim.ros.wire import ClockWire, float64_value, JointStateWire, MeshAccelerationWire

pytestmark = pytest.mark.ros

NAMES = ['dmf_spring', 'clutch_damper', 'input_shaft', 'engaged_mesh', 'unloaded_mesh',
         'drive_shaft']


@pytest.mark.parametrize('n', [1, 5, 6])
def test_a_batch_of_joint_states_decodes_to_the_messages_built_from_scratch(n):
    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(1e-4, 2.0, size=7))
    values = [rng.normal(scale=10.0 ** rng.integers(-9, 4), size=(7, n)) for _ in range(3)]
    wire = JointStateWire(NAMES[:n])
    for k, data in enumerate(wire.batch([split_stamp(x) for x in t], *values)):
        expected = messages.joint_state(t[k], NAMES[:n], *(v[k] for v in values))
        assert deserialize_message(data, JointState) == expected


def test_stamps_round_as_split_stamp_does():
    """A second's edge and the last nanosecond: the same (sec, nanosec) as the messages module."""
    wire = ClockWire()
    for t in (0.0, 1e-3, 0.9999999999, 1.0, 2.4999999995, 12345.678901234):
        clock = deserialize_message(wire.fill(t), Clock).clock
        assert (clock.sec, clock.nanosec) == split_stamp(t)


def test_mesh_accelerations_are_labelled_and_rewritten_in_place():
    wire = MeshAccelerationWire()
    first = deserialize_message(wire.fill(0.0, [1.5, -2.5]), Float64MultiArray)
    second = deserialize_message(wire.fill(0.0, [3.0, 4.0]), Float64MultiArray)
    assert first == messages.mesh_accelerations([1.5, -2.5])
    assert list(second.data) == [3.0, 4.0] and second.layout == first.layout


def test_a_batch_longer_than_the_last_grows_its_buffer():
    wire = JointStateWire(NAMES[:2])
    small = wire.batch([split_stamp(1.0)], np.ones((1, 2)), np.ones((1, 2)), np.ones((1, 2)))
    big = wire.batch([split_stamp(k) for k in range(30)], *(np.full((30, 2), 2.0),) * 3)
    assert len(big) == 30 and deserialize_message(big[-1], JointState).header.stamp.sec == 29
    assert list(deserialize_message(small[0], JointState).position) == [1.0, 1.0]


@pytest.mark.parametrize('value', [0.0, -1.25, 1e300, float('nan'), float('inf')])
def test_a_float64_is_read_from_its_bytes(value):
    read = float64_value(serialize_message(Float64(data=value)))
    assert read == value or (np.isnan(value) and np.isnan(read))


def test_malformed_float64_bytes_are_an_input_error():
    with pytest.raises(InputError):
        float64_value(b'\x00\x01\x00')
