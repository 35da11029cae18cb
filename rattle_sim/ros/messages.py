"""ROS message and QoS conversions of the node's ROS-free data (topics, parameters, status).

The node (:mod:`rattle_sim.ros.node`) and the replay (:mod:`rattle_sim.ros.replay`)
build their messages, QoS profiles and parameter descriptors here, from
:mod:`rattle_sim.ros.topics`, :mod:`rattle_sim.ros.parameters` and
:mod:`rattle_sim.ros.diagnostics`.
"""

from typing import Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from rattle_sim.ros import topics
from rattle_sim.ros.diagnostics import Status
from rattle_sim.ros.parameters import PARAMETER_SPECS

__all__ = ['descriptor', 'diagnostic_array', 'floats_for_ints', 'joint_state',
           'mesh_accelerations', 'MSG', 'qos_profile', 'to_time']


#: Whether each of the node's parameters is a float, by name.
FLOATS = {spec.name: spec.kind is float for spec in PARAMETER_SPECS}

#: The message class of each of the node's topics, by name.
MSG = {t.name: topics.message_class(t.msgtype) for t in topics.TOPICS}


def qos_profile(qos: topics.Qos, *, keep_all: bool = False) -> QoSProfile:
    """Return the rclpy profile of a :class:`~rattle_sim.ros.topics.Qos`.

    :param qos: the QoS as data
    :param keep_all: keep every unacknowledged message (no history depth)
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.latched else DurabilityPolicy.VOLATILE)


def to_time(t: float) -> Time:
    """Return a builtin_interfaces/Time for ``t`` seconds."""
    sec, nanosec = topics.split_stamp(t)
    return Time(sec=sec, nanosec=nanosec)


def joint_state(t: float, names: Sequence[str], position: Sequence[float],
                velocity: Sequence[float], effort: Sequence[float]) -> JointState:
    """Return the JointState of the couplings at simulated time ``t`` [s]."""
    msg = JointState(name=list(names), position=[float(v) for v in position],
                     velocity=[float(v) for v in velocity], effort=[float(v) for v in effort])
    msg.header.stamp = to_time(t)
    return msg


def mesh_accelerations(accel: Sequence[float],
                       names: Sequence[str] = topics.MESH_ACCELERATION_LABEL.split(',')
                       ) -> Float64MultiArray:
    """Return the relative mesh accelerations [m/s²] of the pairs ``names``, labelled."""
    msg = Float64MultiArray(data=[float(a) for a in accel])
    msg.layout.dim = [MultiArrayDimension(label=','.join(names), size=len(msg.data),
                                          stride=len(msg.data))]
    return msg


def diagnostic_array(status: Status, t: float, node_name: str) -> DiagnosticArray:
    """Return ``status`` as a DiagnosticArray stamped ``t`` [s].

    :param status: the assembled status
    :param t: simulated time [s]
    :param node_name: the node's fully qualified name, which names the status
    """
    name = node_name.lstrip('/')
    msg = DiagnosticArray(status=[DiagnosticStatus(
        level=bytes([status.level]), name=f'{name}: driveline', message=status.message,
        hardware_id=name, values=[KeyValue(key=k, value=v) for k, v in status.values.items()])])
    msg.header.stamp = to_time(t)
    return msg


def descriptor(spec) -> ParameterDescriptor:
    """Return the ROS descriptor of a :class:`~rattle_sim.ros.parameters.ParameterSpec`."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.kind is float and spec.range is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.range[0]),
                                                     to_value=float(spec.range[1]), step=0.0)]
    elif spec.kind is int and spec.range is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.range[0]),
                                        to_value=int(spec.range[1]), step=1)]
    if spec.choices:
        d.additional_constraints = f'one of {", ".join(spec.choices)}'
    return d


def floats_for_ints(params: list) -> list:
    """Return ``params`` with each int given for a float parameter of the node made a float.

    rclpy refuses a value whose type differs from the declared one, so
    ``ros2 param set /rattle_sim engine_rpm 2000`` needs this, as a
    pre-set-parameters callback (the schema takes an int for a float too).

    :param params: rclpy Parameters, as set
    """
    return [Parameter(p.name, value=float(p.value))
            if p.type_ == Parameter.Type.INTEGER and FLOATS.get(p.name) else p for p in params]
