"""The node's topics: names, message types and QoS, in one place (ROS-free).

Names are *relative* (``driveline/joint_states``, ``throttle``) or private
(``~/description``), so that a namespace (``-r __ns:=/car1``) or a launch
file's ``namespace`` moves them.  ``/clock`` and ``/diagnostics`` stay global,
as ROS convention has it: ``use_sim_time`` clients listen to ``/clock``, and
diagnostic tools to ``/diagnostics``.  Two simulators on one ROS domain
therefore share those two topics: ``docs/guides/node.md`` says how to set them up.

A bag records every topic under its *canonical* name, the name it resolves to
in the root namespace with the default node name (``/driveline/joint_states``,
``/rattle_sim/description``), whatever namespace the node ran in, so that
``rattle-analyze`` reads every bag alike; ``rattle-replay`` republishes under
relative names again (:func:`replay_name`), so that a namespace moves a replay
as well.

QoS: outputs are reliable with a short history (a late subscriber gets the
newest samples, a slow one is never waited for); the description is latched
(transient local).  Inputs are reliable, keep-last :data:`INPUT_DEPTH` (the torque
profile 10): each chunk applies the newest value, so a queue absorbs a burst, and
under a flood the oldest queued values are overwritten by newer ones; the node counts
what it received and what it lost in ``/diagnostics``.

The simulation-control services (:data:`SERVICES`) are private (``~/pause``
resolves to ``/rattle_sim/pause``, under the namespace if there is one) and of
type ``std_srvs/srv/Trigger``: each replies with success and the simulated time
afterwards in ``message``, or with the reason it refused.
"""

from dataclasses import dataclass
from importlib import import_module
import math
from typing import Sequence

__all__ = [
    'CLOCK', 'DESCRIPTION', 'DIAGNOSTICS', 'ENGINE_SPEED', 'ENGINE_TORQUE_PROFILE', 'help_text',
    'INPUT_DEPTH', 'INPUTS', 'JOINT_STATES', 'MESH_ACCELERATION_LABEL',
    'MESH_ACCELERATIONS', 'message_class', 'NODE_NAME', 'OUTPUTS', 'PUBLISHED_STATE', 'Qos',
    'RECORDED_TYPES', 'replay_name', 'Service', 'SERVICES', 'split_stamp', 'STATE', 'THROTTLE',
    'Topic', 'TOPICS',
]

#: The node's default name.
NODE_NAME = 'rattle_sim'

#: History depth of the input subscriptions.
INPUT_DEPTH = 100

#: The label of ``driveline/mesh_accelerations``' one dimension: its entries, in order (the
#: paper's gearbox; any other lists its pairs' couplings, ``<pair>_mesh``, in its order).
MESH_ACCELERATION_LABEL = 'engaged_mesh,unloaded_mesh'


@dataclass(frozen=True)
class Qos:
    """A QoS profile, as plain data.

    :param depth: keep-last history depth
    :param reliable: reliable (True) or best-effort delivery
    :param latched: transient-local durability (late joiners get the last messages)
    """

    depth: int
    reliable: bool = True
    latched: bool = False


@dataclass(frozen=True)
class Topic:
    """One topic of the node.

    :param name: the name as the node creates it: relative, ``~/`` private or ``/`` global
    :param msgtype: ROS message type, ``pkg/msg/Name``
    :param role: ``published``, ``subscribed`` or ``recorded`` (in bags only)
    :param qos: its QoS
    :param summary: what it carries, with units
    """

    name: str
    msgtype: str
    role: str
    qos: Qos
    summary: str

    @property
    def recorded_name(self) -> str:
        """Return the canonical name, under which a bag records the topic."""
        if self.name.startswith('~/'):
            return f'/{NODE_NAME}/{self.name[2:]}'
        return self.name if self.name.startswith('/') else f'/{self.name}'


JOINT_STATES = Topic(
    'driveline/joint_states', 'sensor_msgs/msg/JointState', 'published', Qos(10),
    'per coupling: position = relative displacement [rad or m], velocity = its rate, '
    'effort = coupling torque [N m] or mesh force [N]')
MESH_ACCELERATIONS = Topic(
    'driveline/mesh_accelerations', 'std_msgs/msg/Float64MultiArray', 'published', Qos(10),
    '[engaged, unloaded] relative mesh acceleration [m/s^2]')
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', 'published', Qos(10),
              'simulation time, for use_sim_time clients (global)')
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'published', Qos(10),
                    'rattle, timing, inputs and recording, about 1 Hz (global)')
DESCRIPTION = Topic('~/description', 'std_msgs/msg/String', 'published', Qos(1, latched=True),
                    'the resolved SI parameter set as JSON (latched)')
THROTTLE = Topic('throttle', 'std_msgs/msg/Float64', 'subscribed', Qos(INPUT_DEPTH),
                 'throttle 0..1: 1 = WOT torque, 0 = coast torque')
ENGINE_SPEED = Topic('engine_speed', 'std_msgs/msg/Float64', 'subscribed', Qos(INPUT_DEPTH),
                     'engine speed [rpm], clamped to the tables')
ENGINE_TORQUE_PROFILE = Topic(
    'engine_torque_profile', 'std_msgs/msg/Float64MultiArray', 'subscribed', Qos(10),
    '[T_M, T_1..T_n, phi_1..phi_n] [N m, rad] overrides the WOT profile; [] restores it')
STATE = Topic('driveline/state', 'std_msgs/msg/Float32MultiArray', 'recorded', Qos(10),
              'the integrator samples at record_rate_hz, in batches (bags only; '
              'Float64MultiArray with record_profile full)')

#: Every topic, outputs first.
TOPICS = (JOINT_STATES, MESH_ACCELERATIONS, CLOCK, DIAGNOSTICS, DESCRIPTION, THROTTLE,
          ENGINE_SPEED, ENGINE_TORQUE_PROFILE, STATE)

#: The inputs.
INPUTS = tuple(t for t in TOPICS if t.role == 'subscribed')

#: The state published once per publish period, in the order it is published.
PUBLISHED_STATE = (JOINT_STATES, MESH_ACCELERATIONS, CLOCK)

#: The published topics.
OUTPUTS = tuple(t for t in TOPICS if t.role == 'published')

#: Message type of each topic a bag holds, by canonical name.
RECORDED_TYPES = {t.recorded_name: t.msgtype for t in TOPICS}


@dataclass(frozen=True)
class Service:
    """One simulation-control service of the node.

    :param name: the name as the node creates it (``~/`` private)
    :param srvtype: ROS service type, ``pkg/srv/Name``
    :param summary: what a call does and what the reply says
    """

    name: str
    srvtype: str
    summary: str


#: The simulation-control services, in the order the node creates them.
SERVICES = (
    Service('~/pause', 'std_srvs/srv/Trigger',
            'stop the simulation and /clock at the next chunk boundary (inputs are still '
            'taken); reply: the simulated time there'),
    Service('~/resume', 'std_srvs/srv/Trigger',
            'run on, paced by real_time_factor from the present on; reply: the simulated time'),
    Service('~/step', 'std_srvs/srv/Trigger',
            'advance a paused simulation by step_s (whole publish periods, at least one), '
            'publishing every period; reply: the simulated time after it; refused while '
            'running'),
    Service('~/reset', 'std_srvs/srv/Trigger',
            'start again at t = 0 from the static point of the current inputs (a recording '
            'goes on as a new run); reply: the simulated time, 0'),
)


def message_class(msgtype: str):
    """Return the rclpy message class of ``pkg/msg/Name`` (imported on first use)."""
    package, kind, name = msgtype.split('/')
    return getattr(import_module(f'{package}.{kind}'), name)


def replay_name(recorded_name: str) -> str:
    """Return the name under which a recorded topic is republished.

    ``/clock`` and ``/diagnostics`` stay global; any other name becomes
    relative, so that the replaying node's namespace moves it.
    """
    if recorded_name in (CLOCK.name, DIAGNOSTICS.name):
        return recorded_name
    return recorded_name.lstrip('/')


def split_stamp(t: float) -> tuple:
    """Return ``(sec, nanosec)`` of ``t`` seconds, as builtin_interfaces/Time holds them."""
    sec = int(math.floor(t))
    return sec, min(int(round((t - sec) * 1e9)), 999_999_999)


def help_text(parameters: Sequence) -> str:
    """Return the ``sim_node --help`` text: what it does, its parameters, topics and services.

    :param parameters: parameter specs (name, default, description, range, read-only,
        choices), :data:`rattle_sim.ros.parameters.PARAMETER_SPECS`
    """
    lines = ['usage: sim_node [-h] [--warm-up [ENGINE ...]] '
             '[--ros-args -p NAME:=VALUE ... | --params-file FILE]', '',
             'Run the rattle_sim driveline (Yoon & Kim 2015) in soft real time as the ROS 2 '
             f'node "{NODE_NAME}".', '',
             '--warm-up [ENGINE ...]: compile the engines (default: all) into the JIT cache '
             'and exit; a first start after an install or upgrade compiles otherwise (one '
             'to two minutes)', '', 'parameters:']
    for spec in parameters:
        bounds = f' [{spec.range[0]:g}, {spec.range[1]:g}]' if spec.range else ''
        choices = f' one of {", ".join(spec.choices)}' if spec.choices else ''
        lines.append(f'  {spec.name} (default {spec.default!r}{bounds}{choices}'
                     f'{", read-only" if spec.read_only else ""})')
        lines.append(f'      {spec.description}')
    lines += ['', 'topics (relative names move with the namespace, -r __ns:=/car1):']
    lines += [f'  {t.name} ({t.msgtype}, {t.role}): {t.summary}' for t in TOPICS]
    lines += ['', 'services (simulation control; reply: success, and the simulated time in '
              'message):']
    lines += [f'  {s.name} ({s.srvtype}): {s.summary}' for s in SERVICES]
    lines += ['', 'stopping: SIGINT, SIGTERM and SIGHUP stop the node cleanly and finalise its '
              'bag, and so does the end of the process that started it (stop_with_parent); '
              'further signals during shutdown are ignored', '',
              'exit codes: 0 after a clean stop, 1 when the simulation or the recording '
              'failed, 2 for a bad start-up value', '',
              'example: sim_node --ros-args -p preset:=clutch_c -p engine_rpm:=3000']
    return '\n'.join(lines)
