"""The ``rattle_sim`` ROS 2 node: the driveline in soft real time under live inputs.

A thin layer over :mod:`rattle_sim.live.simulation`: parameters map into the live
simulation, topics into its inputs, and its state into standard messages.
The integration runs on its own thread (the compiled integrator releases
the GIL), paced against the wall clock; the executor thread serves the
subscriptions, parameters and diagnostics.

Topics (all stamps are simulation time):

* ``/driveline/joint_states`` (sensor_msgs/JointState), one entry per coupling:
  position = relative displacement [rad or m], velocity = its rate,
  effort = coupling torque [N·m] or mesh force [N];
* ``/driveline/mesh_accelerations`` (std_msgs/Float64MultiArray):
  [engaged, unloaded] relative mesh acceleration [m/s²];
* ``/clock`` (rosgraph_msgs/Clock);
* ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), about 1 Hz.

Inputs: ``/throttle`` (std_msgs/Float64, 0..1), ``/engine_speed``
(std_msgs/Float64, rpm), ``/engine_torque_profile`` (std_msgs/Float64MultiArray,
[T_M, T_1..T_n, phi_1..phi_n] in N·m and rad; empty restores the table).
"""

import json
import math
import os
import sys
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType, SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException
import rclpy.logging
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension, String

from rattle_sim.errors import RattleSimError, SimulationError
from rattle_sim.live.simulation import LiveSimulation, Pacer, parse_torque_profile
from rattle_sim.model.scenario import describe
from rattle_sim.ros.parameters import check_parameters, PARAMETER_SPECS
from rattle_sim.ros.recording import BagRecorder
from rattle_sim.ros.state_recorder import StateRecorder
from rattle_sim.solve.simulate import warm_up
from rattle_sim.solve.trace import NO_IMPACT, RollingWindow, TraceSpec

NODE_NAME = 'rattle_sim'

#: Seconds between two repeats of the same input warning.
WARN_THROTTLE_S = 2.0

#: Python's thread switch interval in the node [s].  The default 5 ms would let the
#: recorder thread hold the GIL for several 1 ms ticks of the integration thread.
SWITCH_INTERVAL_S = 2e-4


def _range(lo: float, hi: float) -> list:
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


#: name: (default, description, range or None, read-only), from rattle_sim.ros.parameters
PARAMETERS = {s.name: (s.default, s.description,
                       'int' if s.kind is int else _range(*s.range) if s.range else None,
                       s.read_only) for s in PARAMETER_SPECS}

#: Message types of the recorded topics.
TYPES = {
    '/driveline/joint_states': 'sensor_msgs/msg/JointState',
    '/driveline/mesh_accelerations': 'std_msgs/msg/Float64MultiArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/throttle': 'std_msgs/msg/Float64',
    '/engine_speed': 'std_msgs/msg/Float64',
    '/engine_torque_profile': 'std_msgs/msg/Float64MultiArray',
    '/rattle_sim/description': 'std_msgs/msg/String',
}


def process_age_s() -> float:
    """Return seconds since this process started (Linux /proc; NaN elsewhere)."""
    try:
        fields = open('/proc/self/stat').read().rsplit(')', 1)[1].split()
        start = int(fields[19]) / os.sysconf('SC_CLK_TCK')
        uptime = float(open('/proc/uptime').read().split()[0])
        return uptime - start
    except (OSError, ValueError, IndexError):
        return float('nan')


def to_time(t: float) -> Time:
    """Return a builtin_interfaces/Time for ``t`` seconds."""
    sec = int(math.floor(t))
    return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


class SimNode(Node):
    """ROS 2 node running the rattle simulation in soft real time."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, description, limits, read_only) in PARAMETERS.items():
            descriptor = ParameterDescriptor(description=description, read_only=read_only)
            if limits == 'int':
                descriptor.integer_range = [IntegerRange(from_value=1, to_value=1000, step=1)]
            elif limits is not None:
                descriptor.floating_point_range = limits
            self.declare_parameter(name, default, descriptor)
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        problem = self._check(p)
        if problem:
            raise RattleSimError(problem)
        self.sim = LiveSimulation(p['preset'], rpm=p['engine_rpm'], throttle=p['throttle'],
                                  damping_ratio=p['damping_ratio'], ramp_s=p['throttle_ramp_s'])
        scenario = self.sim.scenario
        self.names = list(scenario.driveline.coupling_names)
        self.layout = self.sim.stepper.layout
        self.window = RollingWindow(TraceSpec.from_driveline(scenario.driveline),
                                    p['diagnostics_window_cycles'] / self.sim.firing_hz)
        self.window_cycles = p['diagnostics_window_cycles']
        self.duration_s = p['duration_s']
        self.pacer = Pacer(1.0 / p['publish_rate_hz'], p['real_time_factor'])
        self.jit_s = warm_up()
        self.recorder = BagRecorder(p['record_path']) if p['record_path'] else None
        self.state_recorder = StateRecorder(
            self.recorder, self.layout, profile=p['record_profile'],
            rate_hz=p['record_rate_hz']) if self.recorder else None
        self._wall_start = time.monotonic()
        self._wall_end = None
        self._stop = threading.Event()
        self._window_lock = threading.Lock()
        self._last_warning = {}
        self.finished = False
        self.failed = False

        self.pub_joints = self.create_publisher(JointState, '/driveline/joint_states', 10)
        self.pub_accel = self.create_publisher(Float64MultiArray,
                                               '/driveline/mesh_accelerations', 10)
        self.pub_clock = self.create_publisher(Clock, '/clock', 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_description = self.create_publisher(String, '/rattle_sim/description', latched)
        description = String(data=json.dumps(describe(scenario), default=float))
        self.pub_description.publish(description)
        self._record('/rattle_sim/description', description)
        self.create_subscription(Float64, '/throttle', self._on_throttle, 10)
        self.create_subscription(Float64, '/engine_speed', self._on_engine_speed, 10)
        self.create_subscription(Float64MultiArray, '/engine_torque_profile',
                                 self._on_torque_profile, 10)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0, self._publish_diagnostics)

        damping = ', '.join(f'{n}={c:.4g}' for n, c in zip(self.names, scenario.damping))
        self.get_logger().info(
            f'{scenario.preset.name} at {self.sim.inputs.rpm:g} rpm, throttle '
            f'{self.sim.throttle:g}; damping (zeta={scenario.damping_ratio:g}): {damping}; '
            f'JIT ready in {self.jit_s:.2f} s' +
            (f'; recording to {self.recorder.path}' if self.recorder else ''))
        self._thread = threading.Thread(target=self._run, name='rattle_sim_integrator',
                                        daemon=True)
        self._thread.start()

    # Validation -----------------------------------------------------------------------------

    #: Return why a set of parameter values is invalid, or None.
    _check = staticmethod(check_parameters)

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = {}
        for param in params:
            if param.name not in PARAMETERS:
                continue
            expected = PARAMETERS[param.name][0]
            value = param.value
            if isinstance(expected, float) and param.type_ == ParameterType.PARAMETER_INTEGER:
                value = float(value)
            if isinstance(expected, float) and not isinstance(value, float):
                return SetParametersResult(successful=False,
                                           reason=f'{param.name} must be a number')
            values[param.name] = value
        problem = self._check(values)
        if problem:
            return SetParametersResult(successful=False, reason=problem)
        try:
            self._apply(values)
        except RattleSimError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, values: dict) -> None:
        if 'throttle' in values:
            self.sim.set_throttle(values['throttle'])
        if 'engine_rpm' in values:
            self.sim.set_engine_speed(values['engine_rpm'])
        if 'throttle_ramp_s' in values:
            self.sim.set_ramp(values['throttle_ramp_s'])
        if 'duration_s' in values:
            self.duration_s = values['duration_s']
        if 'real_time_factor' in values or 'publish_rate_hz' in values:
            rate = values.get('publish_rate_hz')
            self.pacer.reset(self.sim.t, period_s=None if rate is None else 1.0 / rate,
                             real_time_factor=values.get('real_time_factor'))
        if 'diagnostics_window_cycles' in values:
            self.window_cycles = values['diagnostics_window_cycles']

    # Inputs ---------------------------------------------------------------------------------

    def _warn(self, topic: str, message: str) -> None:
        now = time.monotonic()
        if now - self._last_warning.get(topic, -math.inf) >= WARN_THROTTLE_S:
            self._last_warning[topic] = now
            self.get_logger().warning(f'{topic}: {message}; keeping the last good input')

    def _record(self, topic: str, msg) -> None:
        if getattr(self, 'recorder', None) is not None:
            self.recorder.write(topic, TYPES[topic], int(round(self.sim.t * 1e9)),
                                serialize_message(msg))

    def _on_throttle(self, msg: Float64) -> None:
        self._record('/throttle', msg)
        try:
            self.sim.set_throttle(msg.data)
        except RattleSimError as exc:
            self._warn('/throttle', f'rejected {exc}')

    def _on_engine_speed(self, msg: Float64) -> None:
        self._record('/engine_speed', msg)
        try:
            if self.sim.set_engine_speed(msg.data):
                lo, hi = self.sim.speed_range
                self._warn('/engine_speed', f'{msg.data:g} rpm is outside the tables '
                           f'[{lo:g}, {hi:g}] rpm: clamped')
        except RattleSimError as exc:
            self._warn('/engine_speed', f'rejected {exc}')

    def _on_torque_profile(self, msg: Float64MultiArray) -> None:
        self._record('/engine_torque_profile', msg)
        try:
            profile = parse_torque_profile(msg.data) if len(msg.data) else None
        except RattleSimError as exc:
            self._warn('/engine_torque_profile', f'rejected {exc}')
            return
        self.sim.set_wot_profile(profile)

    # Integration thread ---------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # an integration failure, or publishing during shutdown
            if self.context.ok() and not self._stop.is_set():
                what = str(exc) if isinstance(exc, SimulationError) else repr(exc)
                self.get_logger().error(f'simulation stopped: {what}; shutting down')
                self.failed = True
                self.context.try_shutdown()
        finally:
            self._wall_end = time.monotonic()
            self.finished = True

    def _loop(self) -> None:
        self.pacer.reset(0.0)
        self._publish(None)  # the initial (static) state, at once
        self.get_logger().info(f'first state published {process_age_s():.2f} s after the '
                               'process started')
        while not self._stop.is_set():
            period = self.pacer.period_s
            t_next = self.sim.t + period
            if self.duration_s > 0.0:
                t_next = min(t_next, self.duration_s)
            if not self.pacer.wait_for(t_next, self._stop):
                break
            rows = self.sim.advance(t_next)
            self.pacer.record(self.sim.t)
            with self._window_lock:
                self.window.add(rows)
            self._publish(rows)
            if self.duration_s > 0.0 and self.sim.t >= self.duration_s - 1e-12:
                self.get_logger().info(f'reached duration_s = {self.duration_s:g} s')
                self._publish_diagnostics()
                self._stop.set()
                self.context.try_shutdown()

    def _publish(self, rows) -> None:
        y = self.sim.stepper.y
        n = len(self.names)
        stamp = to_time(self.sim.t)
        if rows is not None and len(rows):
            last = rows[-1]
            forces = [float(v) for v in last[1 + 3 * n:1 + 4 * n]]
            accel = [float(last[self.layout.column('engaged_mesh', 'accel')]),
                     float(last[self.layout.column('unloaded_mesh', 'accel')])]
        else:
            forces = [float(f) for f in self.sim.scenario.static_forces]
            accel = [0.0, 0.0]
        joints = JointState()
        joints.header.stamp = stamp
        joints.name = self.names
        joints.position = [float(v) for v in y[:n]]
        joints.velocity = [float(v) for v in y[n:]]
        joints.effort = forces
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label='engaged_mesh,unloaded_mesh', size=2,
                                              stride=2)]
        msg.data = accel
        clock = Clock(clock=stamp)
        if self.recorder is not None:
            # Recorded before they are published: whatever a subscriber saw is in the bag.
            if rows is not None and len(rows):
                self.state_recorder.add(rows, self.sim.throttle, self.sim.inputs.rpm,
                                        self.sim.firing_hz)
            self._record('/driveline/joint_states', joints)
            self._record('/driveline/mesh_accelerations', msg)
            self._record('/clock', clock)
        self.pub_joints.publish(joints)
        self.pub_accel.publish(msg)
        self.pub_clock.publish(clock)

    # Diagnostics ----------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        try:
            self._diagnose()
        except Exception as exc:  # never let a diagnostics failure stop the simulation
            self.get_logger().error(f'diagnostics failed: {exc!r}')

    def _diagnose(self) -> None:
        with self._window_lock:
            # The window spans a number of firing cycles, so it follows the engine speed.
            self.window.window_s = self.window_cycles / self.sim.firing_hz
            metrics = self.window.metrics(self.sim.firing_hz)
        status = DiagnosticStatus(name='rattle_sim: driveline', hardware_id=NODE_NAME)
        values = {'condition': self.sim.condition, 'throttle': f'{self.sim.throttle:.3f}',
                  'engine_rpm': f'{self.sim.inputs.rpm:g}',
                  'sim_time_s': f'{self.sim.t:.4f}',
                  'real_time_factor': f'{self.pacer.achieved_factor():.3f}',
                  'missed_deadlines': str(self.pacer.missed)}
        if metrics is None:
            status.level = DiagnosticStatus.OK
            status.message = 'starting'
        else:
            for label, m in (('engaged', metrics.engaged), ('unloaded', metrics.unloaded)):
                values[f'{label}_impact'] = m.impact.value
                values[f'{label}_pp_acceleration_m_s2'] = f'{m.pp_acceleration_m_s2:.6g}'
                values[f'{label}_impacts_per_cycle'] = f'{m.impacts_per_cycle:.3f}'
            impact = metrics.impact
            rattling = impact != NO_IMPACT
            status.level = DiagnosticStatus.WARN if rattling else DiagnosticStatus.OK
            status.message = f'rattle: {impact}' if rattling else 'no-impact'
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = to_time(self.sim.t)
        self.pub_diag.publish(array)
        self._record('/diagnostics', array)
        if self.recorder is not None:
            self.recorder.flush()

    def summary(self) -> str:
        """Return a one-line account of the run so far."""
        wall = (self._wall_end or time.monotonic()) - self._wall_start
        line = (f'simulated {self.sim.t:.3f} s in {wall:.3f} s wall (real-time factor '
                f'{self.sim.t / wall if wall > 0 else 0.0:.3f}), missed deadlines '
                f'{self.pacer.missed}')
        return line

    def destroy_node(self) -> None:
        """Stop the integration thread, finalize the recording, then destroy the node."""
        self._stop.set()
        if getattr(self, '_thread', None) is not None and self._thread.is_alive():
            self._thread.join(timeout=5.0)
        # After SIGINT/SIGTERM the context is already shut down, so /rosout is gone: report
        # through a logger that is not bound to the node.
        logger = rclpy.logging.get_logger(f'{NODE_NAME}.shutdown')
        summary = self.summary() if hasattr(self, 'sim') else None
        recorder = getattr(self, 'recorder', None)
        if recorder is not None:
            self.state_recorder.flush()
            recorder.close()
            if recorder.error:
                logger.error(f'recording error: {recorder.error}')
            summary += (f', recorded {recorder.written} messages to {recorder.path}'
                        f' ({recorder.dropped} dropped)')
        if summary:
            logger.info(summary)
        super().destroy_node()


def help_text() -> str:
    """Return the ``sim_node --help`` text: what it does, its parameters and topics."""
    lines = ['usage: sim_node [-h] [--ros-args -p NAME:=VALUE ... | --params-file FILE]', '',
             'Run the rattle_sim driveline (Yoon & Kim 2015) in soft real time as the ROS 2 '
             f'node "{NODE_NAME}".', '', 'parameters:']
    for name, (default, description, limits, read_only) in PARAMETERS.items():
        if limits == 'int':
            bounds = ' [1, 1000]'
        elif limits:
            bounds = f' [{limits[0].from_value:g}, {limits[0].to_value:g}]'
        else:
            bounds = ''
        lines.append(f'  {name} (default {default!r}{bounds}{", read-only" if read_only else ""})')
        lines.append(f'      {description}')
    lines += ['', 'topics:']
    inputs = ('/throttle', '/engine_speed', '/engine_torque_profile')
    lines += [f'  {topic} ({msgtype}, {"subscribed" if topic in inputs else "published"})'
              for topic, msgtype in TYPES.items()]
    lines.append('  /driveline/state (std_msgs/msg/Float32MultiArray, or Float64MultiArray with '
                 'record_profile full; recorded only)')
    lines += ['', 'example: sim_node --ros-args -p preset:=clutch_c -p engine_rpm:=3000.0']
    return '\n'.join(lines)


def main(args=None) -> int:
    """Run the node until shutdown (SIGINT/SIGTERM) or ``duration_s``; return the exit code."""
    argv = sys.argv[1:] if args is None else list(args)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if '-h' in own or '--help' in own:
        print(help_text())
        return 0
    try:
        rclpy.init(args=args)
    except RuntimeError as exc:  # rclpy's RCLError: a malformed params file or argument
        print(f'{NODE_NAME}: error: cannot start: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 2
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    node = None
    code = 0
    try:
        node = SimNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RattleSimError as exc:
        print(f'{NODE_NAME}: error: {exc}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
            if node.failed:
                code = 1
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
