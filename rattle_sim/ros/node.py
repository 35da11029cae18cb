"""The ``rattle_sim`` ROS 2 node: the driveline in soft real time under live inputs.

A thin shell over ROS-free parts: parameters (:mod:`~rattle_sim.ros.parameters`), topics
(:mod:`~rattle_sim.ros.topics`), diagnostics (:mod:`~rattle_sim.ros.diagnostics`), the live
simulation on its thread (:mod:`rattle_sim.live`) and stop requests
(:mod:`~rattle_sim.ros.shutdown`); :mod:`~rattle_sim.ros.lifecycle` spins it until a stop
is requested, then :meth:`SimNode.finish` stops the thread and finalises the bag.
"""

from functools import partial
import json
import math
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from std_srvs.srv import Trigger

from rattle_sim.errors import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, RattleSimError
from rattle_sim.live.pacing import injected_delays, Pacer, process_age_s
from rattle_sim.live.runner import JOIN_TIMEOUT_S, LiveRunner
from rattle_sim.live.simulation import LiveSimulation, parse_torque_profile
from rattle_sim.live.window import CycleWindow
from rattle_sim.model.scenario import describe
from rattle_sim.ros import diagnostics, lifecycle, messages as ros
from rattle_sim.ros import topics as tp
from rattle_sim.ros.inputs import TakenInput
from rattle_sim.ros.logs import NodeLog
from rattle_sim.ros.parameters import PARAMETER_SPECS, validate_parameters
from rattle_sim.ros.shutdown import StopRequest
from rattle_sim.ros.wire import ClockWire, float64_value, JointStateWire, MeshAccelerationWire
from rattle_sim.solve.trace import TraceSpec
from rattle_sim.solve.warming import start_side_compile, warm_up, warm_up_beside

#: The parameters, by name.
SPECS = {spec.name: spec for spec in PARAMETER_SPECS}
#: Parameters that rclpy declares itself (and ``ros2 param dump`` writes).
RCLPY_OWNED = ('use_sim_time', 'start_type_description_service', 'qos_overrides.')
#: Seconds between two repeats of the same warning.
WARN_THROTTLE_S = 2.0
#: Seconds between two updates of the parameters that the input topics set.
PARAMETER_SYNC_S = 0.1
#: Parameters of the node itself (not of the simulation's run-time settings).
NODE_SETTINGS = ('step_s',)
#: The simulation-control services (std_srvs/srv/Trigger), private names: ``~/pause`` ...
CONTROL_SERVICES = tuple(s.name[len('~/'):] for s in tp.SERVICES)
#: The recorded name and type of each state topic, in the order they are published.
_RECORDED_STATE = tuple((t.recorded_name, t.msgtype) for t in tp.PUBLISHED_STATE)


class SimNode(Node):
    """ROS 2 node running the rattle simulation in soft real time.

    :param stop: the stop request it obeys (the one of the signal handlers, from ``main``)
    """

    def __init__(self, *, stop=None, **kwargs) -> None:
        super().__init__(tp.NODE_NAME, **kwargs)
        #: The node's log lines (rclpy's logger, without its caller search: see logs).
        self.log = NodeLog(self.get_logger().name)
        self.stop_request = stop if stop is not None else StopRequest()
        self._code = self.runner = self.recorder = self.record_error = None
        self._last_warning, self._warnings, self._drops = {}, {}, 0
        self._taken, self._parameter_updates, self._syncing = [], {}, False
        self._sync_due, self._published = None, False
        # the recording's time: the simulated time, continued across resets
        self._record_offset, self._t_published = 0.0, 0.0
        p = self._declare_parameters()
        if p.stop_with_parent:  # from the start: a first start may compile for minutes
            self.stop_request.watch_parent()
        # The topics first: DDS discovers them while the engine loads (or compiles).
        self.inputs = {t.name: diagnostics.InputCounter() for t in tp.INPUTS}
        # in lock-step the state keeps every message until each reliable subscriber has it:
        # a step's burst of messages never overruns the history (a slow reader slows steps)
        self.pubs = {t.name: self.create_publisher(
            ros.MSG[t.name], t.name, ros.qos_profile(
                t.qos, keep_all=p.start_paused and t in tp.PUBLISHED_STATE))
            for t in tp.OUTPUTS}
        # rclpy's publish(bytes) without its per-call guard (the publishers outlive the loop)
        self._publish_raw = [self.pubs[t.name].handle.publish_raw for t in tp.PUBLISHED_STATE]
        self._taken = [(t, TakenInput(self, t.name, ros.MSG[t.name], ros.qos_profile(t.qos)))
                       for t in tp.INPUTS]
        jit_s = warm_up_beside(p.engine, log=self.log.info)  # said first, if cold
        self.sim = LiveSimulation(p.preset, rpm=p.engine_rpm, throttle=p.throttle,
                                  damping_ratio=p.damping_ratio, ramp_s=p.throttle_ramp_s,
                                  engine=p.engine)
        driveline = self.sim.scenario.driveline
        self.names, self.layout = list(driveline.coupling_names), self.sim.stepper.layout
        self.window = CycleWindow(TraceSpec.from_driveline(driveline),
                                  p.diagnostics_window_cycles, self.sim.lowest_firing_hz,
                                  sample_rate_hz=1.0 / self.sim.sample_dt,
                                  band_hz=p.diagnostics_band_hz or None)
        self.wires = {tp.JOINT_STATES.name: JointStateWire(self.names),
                      tp.MESH_ACCELERATIONS.name: MeshAccelerationWire(self.sim.mesh_names),
                      tp.CLOCK.name: ClockWire()}
        self.pacer = Pacer(1.0 / p.publish_rate_hz, p.real_time_factor,
                           max_catch_up_s=p.max_catch_up_s)
        self.delays = injected_delays()
        self.runner = LiveRunner(self.sim, self.pacer, self.window, on_chunk=self._publish,
                                 take_inputs=self._take_inputs, stop=self.stop_request,
                                 duration_s=p.duration_s, log=self.log.info,
                                 chunk_delay_s=self.delays.get('chunk', 0.0),
                                 on_reset=self._on_reset, paused=p.start_paused,
                                 chunk_wall_s=p.loop_period_s)
        for name in CONTROL_SERVICES:
            self.create_service(Trigger, f'~/{name}', partial(self._on_control, name))
        self.create_timer(1.0, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        # the integration loop wakes the executor to sync parameters (at most every 0.1 s)
        self._sync_due, self._last_sync = self.create_guard_condition(self._sync_parameters), 0.0
        self._start_recording(p)
        description = ros.MSG[tp.DESCRIPTION.name](
            data=json.dumps(describe(self.sim.scenario), default=float))
        self.pubs[tp.DESCRIPTION.name].publish(description)
        self._record(tp.DESCRIPTION, serialize_message(description))
        self.log.info(f'{self.sim.headline()}; JIT ready in {jit_s:.2f} s' + (
            f'; recording to {self.recorder.path}' if self.recorder else ''))
        self.runner.start()

    # Parameters: one schema at start-up and at run time; an int is taken for a float -------

    def _declare_parameters(self):
        given = {name: p.value for name, p in self._parameter_overrides.items()}
        unknown = sorted(n for n in given if n not in SPECS and not n.startswith(RCLPY_OWNED))
        if unknown:
            self.log.warning(f'ignoring unknown parameters: {", ".join(unknown)}')
        self.params = validate_parameters({n: v for n, v in given.items() if n in SPECS})
        for name, spec in SPECS.items():  # the validated values: an int given for a float, a float
            self.declare_parameter(name, getattr(self.params, name), ros.descriptor(spec),
                                   ignore_override=True)
        self.add_pre_set_parameters_callback(ros.floats_for_ints)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        return self.params

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        changed = {p.name: p.value for p in params if p.name in SPECS}
        try:
            values = validate_parameters(changed, base=self.params)
            if not self._syncing:  # a synced value is the simulation's already
                self.runner.configure(**{n: v for n, v in changed.items()
                                         if not SPECS[n].read_only and n not in NODE_SETTINGS})
        except RattleSimError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.params = values
        return SetParametersResult(successful=True)

    # Inputs, taken on the integration thread at each chunk boundary ------------------------

    def _warn(self, key: str, message: str) -> None:
        now = time.monotonic()
        if now - self._last_warning.get(key, -math.inf) >= WARN_THROTTLE_S:
            self._last_warning[key] = now
            self.log.warning(message)

    def _take_inputs(self) -> None:
        """Apply every input message that has arrived since the last chunk, in order.

        The order received across the topics too (their receive stamps), so that the bag
        and the warnings follow it; one topic's messages keep their queue's order.
        """
        arrived = []
        for topic, taken in self._taken:
            message = taken.take_one()
            while message is not None:
                arrived.append((topic, message))
                message = taken.take_one()
        if len(arrived) > 1 and any(topic is not arrived[0][0] for topic, _ in arrived):
            arrived.sort(key=lambda item: item[1][1].get('received_timestamp', 0))  # stable
        for topic, message in arrived:
            self._apply_input(topic, *message)

    def _apply_input(self, topic: tp.Topic, data: bytes, info: dict) -> None:
        """Count, record and apply one input message (its CDR bytes); warn if rejected."""
        counter = self.inputs[topic.name]
        counter.receive(info.get('publication_sequence_number'))
        self._record(topic, data)
        try:
            note = getattr(self, f'_set_{topic.name}')(data)
        except RattleSimError as exc:
            counter.reject()
            self._warn(topic.name, f'{topic.name}: rejected {exc}; keeping the last good input')
            return
        if note:
            self._warn(topic.name, f'{topic.name}: {note}')

    def _set_throttle(self, data: bytes) -> None:
        self.sim.set_throttle(float64_value(data))
        self._update_parameter('throttle', self.sim.inputs.throttle)

    def _set_engine_speed(self, data: bytes) -> str:
        rpm = float64_value(data)
        clamped = self.sim.set_engine_speed(rpm)
        self._update_parameter('engine_rpm', self.sim.inputs.rpm)
        lo, hi = self.sim.speed_range
        return (f'{rpm:g} rpm is outside the tables [{lo:g}, {hi:g}] rpm: applying '
                f'{self.sim.inputs.rpm:g} rpm') if clamped else ''

    def _set_engine_torque_profile(self, data: bytes) -> None:
        values = deserialize_message(data, ros.MSG[tp.ENGINE_TORQUE_PROFILE.name]).data
        self.sim.set_wot_profile(parse_torque_profile(values) if len(values) else None)

    def _update_parameter(self, name: str, value: float) -> None:
        """Have the executor set parameter ``name`` to what an input topic set (soon)."""
        self._parameter_updates[name] = value
        now = time.monotonic()
        if self._sync_due is not None and now - self._last_sync >= PARAMETER_SYNC_S:
            self._last_sync = now
            self._sync_due.trigger()

    def _sync_parameters(self) -> None:
        """Set the parameters that input topics changed (on the executor; at most 10 Hz).

        So ``ros2 param get`` and a parameter dump show what the topics set, without a
        parameter update (and its /parameter_events message) per input message.  The
        1 Hz tick syncs what arrived after the last wake-up.
        """
        updates, self._parameter_updates = self._parameter_updates, {}
        changed = [Parameter(name, value=float(value)) for name, value in updates.items()
                   if self.get_parameter(name).value != value]
        if changed:
            self._syncing = True
            try:
                self.set_parameters(changed)
            finally:
                self._syncing = False

    # Outputs, on the integration thread -----------------------------------------------------

    def _publish(self, rows, stamps, index) -> None:
        """Publish (and record) one message set per stamp of a chunk."""
        position, velocity, effort, accel = self.sim.outputs(rows, index)
        self._t_published = stamps[-1]
        joint_states, accelerations, clock = (self.wires[t.name] for t in tp.PUBLISHED_STATE)
        split = [tp.split_stamp(t) for t in stamps]
        sets = list(zip(joint_states.batch(split, position, velocity, effort),
                        accelerations.batch(split, accel), clock.batch(split)))
        self._record_state(rows)  # recorded before published: what a subscriber saw is in the bag
        if self.recorder is not None:
            offset, messages = self._record_offset, []
            for t, payloads in zip(stamps, sets):
                stamp = int(round((offset + t) * 1e9))
                messages += [(name, msgtype, stamp, data)
                             for (name, msgtype), data in zip(_RECORDED_STATE, payloads)]
            self.recorder.write_many(messages)
        for payloads in sets:
            for publish, data in zip(self._publish_raw, payloads):
                publish(data)
        if not self._published:  # the static state; in lock-step, the first step or reset
            self._published = True
            self.log.info(f'first state published {process_age_s():.2f} s after the '
                          'process started')

    # Simulation control: ~/pause, ~/resume, ~/step, ~/reset (std_srvs/srv/Trigger) ---------

    def _on_control(self, name: str, request, response):
        """Serve a control service: success and the simulated time after it, or the reason."""
        try:
            if name == 'step':
                t = self.runner.step(self._step_periods())
            else:
                t = getattr(self.runner, name)()
        except RattleSimError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = True, f'{t:.9f}'
        return response

    def _step_periods(self) -> int:
        """Return the publish periods of one ~/step: step_s in whole periods, at least one."""
        step_s = self.params.step_s
        return max(1, round(step_s / self.pacer.period_s)) if step_s > 0.0 else 1

    def _on_reset(self) -> None:
        """Log a reset; a recording goes on after the run that ended, as a new run."""
        if self._t_published > 0.0:  # a reset before any step starts no new run
            self._record_offset += self._t_published + self.sim.sample_dt
            self._t_published = 0.0
            if self.state_recorder is not None:
                self.state_recorder.reset(self._record_offset)
        self.log.info('reset: t = 0 from the static point of the current inputs' + (
            f'; recorded from {self._record_offset:.6f} s on' if self.recorder else ''))

    # Every second: the ROS graph, the pacing, the recording's health, /diagnostics ---------

    def _tick(self) -> None:
        self._sync_parameters()
        try:
            for topic in tp.INPUTS:
                self.inputs[topic.name].set_publishers(self.count_publishers(topic.name))
            self._warnings = diagnostics.graph_warnings(
                clock_publishers=self.count_publishers(tp.CLOCK.name),
                node_name=self.get_fully_qualified_name(),
                same_name=self.get_node_names_and_namespaces().count(
                    (self.get_name(), self.get_namespace())))
            for key, text in self._warnings.items():
                self._warn(key, text)
            if self.pacer.drops > self._drops:
                self._drops = self.pacer.drops
                self._warn('timing', diagnostics.Timing.of(self.pacer).drop_warning(
                    self.pacer.max_catch_up_s))
            self._check_recording()
            self._publish_diagnostics()
        except Exception as exc:  # never let a diagnostics failure stop the simulation
            self.log.error(f'diagnostics failed: {exc!r}')

    def _publish_diagnostics(self) -> None:
        status = diagnostics.status(
            condition=self.sim.condition, throttle=self.sim.throttle, rpm=self.sim.inputs.rpm,
            sim_time_s=self.sim.t, timing=diagnostics.Timing.of(self.pacer),
            metrics=self.window.metrics(self.sim.firing_hz), inputs=self.inputs,
            recording=self.recorder and self.recorder.path, recording_error=self.record_error,
            warnings=list(self._warnings.values()))
        array = ros.diagnostic_array(status, self.sim.t, self.get_fully_qualified_name())
        self.pubs[tp.DIAGNOSTICS.name].publish(array)
        self._record(tp.DIAGNOSTICS, serialize_message(array))

    # Recording: every call of the recorder is in this block ---------------------------------

    def _start_recording(self, p) -> None:
        self.recorder = self.state_recorder = None
        if not p.record_path:
            return
        # imported here: the bag writer's modules (rosbags, mcap, ruamel.yaml) cost a tenth
        # of a second, on the start-up's path, of a node that does not record
        from rattle_sim.ros.recording import BagRecorder
        from rattle_sim.ros.state_recorder import StateRecorder

        self.recorder = BagRecorder(p.record_path)
        self.state_recorder = StateRecorder(self.recorder, self.layout, profile=p.record_profile,
                                            rate_hz=p.record_rate_hz)

    def _record(self, topic: tp.Topic, data: bytes, t: float = None) -> None:
        """Hand a message's CDR bytes to the bag, logged at ``t`` (default: now) [s].

        After a failure too: the recorder counts what it can no longer write as dropped.
        """
        if self.recorder is not None:
            stamp = self._record_offset + (self.sim.t if t is None else t)
            self.recorder.write(topic.recorded_name, topic.msgtype, int(round(stamp * 1e9)), data)
            if topic is tp.DIAGNOSTICS:
                self.recorder.flush()

    def _record_state(self, rows, *, flush: bool = False) -> None:
        """Hand the chunk's samples (with throttle and speed) to /driveline/state."""
        if self.recorder is not None:
            if rows is not None and len(rows):
                self.state_recorder.add(rows, self.sim.throttle, self.sim.inputs.rpm,
                                        self.sim.firing_hz)
            if flush:
                self.state_recorder.flush()

    def _check_recording(self) -> None:
        error = self.recorder.error if self.recorder is not None else None
        if error and self.record_error is None:
            self.record_error = error
            going_on = '' if self.stop_request.is_set() else 'the simulation goes on without it; '
            self.log.error(f'recording to {self.recorder.path} failed: {error}; '
                           f'{going_on}exit code 1 at the end')

    def _finish_recording(self) -> str:
        if self.recorder is None:
            return ''
        self._record_state(None, flush=True)
        self.recorder.close(reason=self.stop_request.reason or 'shutdown')
        self._check_recording()
        return (f', recorded {self.recorder.written} messages to {self.recorder.path}'
                f' ({self.recorder.dropped} dropped)')

    def _input_summary(self) -> str:
        counts = [f'{name} {c.received} received, {c.values(name)[f"{name}_lost"]} lost, '
                  f'{c.rejected} rejected' for name, c in self.inputs.items() if c.received]
        return f'; inputs: {"; ".join(counts)}' if counts else ''

    # Shutdown -------------------------------------------------------------------------------

    def finish(self) -> int:
        """Stop the integration, publish the last diagnostics, finalise the bag; return 0 or 1.

        1 if the simulation or the recording failed; signals meanwhile are logged, not obeyed.
        """
        if self._code is None:
            log = self.log
            self.stop_request.request('shutdown')
            log.info(f'shutting down ({self.stop_request.reason})')
            time.sleep(self.delays.get('shutdown', 0.0))  # test-only: a slow shutdown
            if not self.runner.join(JOIN_TIMEOUT_S):
                log.error(f'the integration thread did not stop within {JOIN_TIMEOUT_S:g} s')
            if self.runner.failure:
                log.error(f'simulation stopped: {self.runner.failure}')
            self._check_recording()
            self._publish_diagnostics()
            summary = self.runner.summary() + self._input_summary() + self._finish_recording()
            for name in self.stop_request.unreported():
                log.warning(f'{name} during shutdown: ignored, finished first')
            failed = self.runner.failure or self.record_error or self.runner.wall_end is None
            self._code = EXIT_FAILURE if failed else EXIT_OK
            log.info(summary)
        return self._code

    def destroy_node(self) -> None:
        """Shut down (see :meth:`finish`), then destroy the node."""
        self.finish()
        for _, taken in self._taken:
            taken.destroy()
        self._taken = []
        super().destroy_node()


def main(args=None, *, stop=None) -> int:
    """Run the node until a stop request (a signal, ``duration_s``); return the exit code."""
    argv = sys.argv[1:] if args is None else list(args)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if {'-h', '--help'} & set(own):
        print(tp.help_text(PARAMETER_SPECS))
        return EXIT_OK
    if '--warm-up' in own:
        return warm_up_engines(own[own.index('--warm-up') + 1:])
    return lifecycle.run(SimNode, tp.NODE_NAME, args=args, stop=stop)


def warm_up_engines(engines) -> int:
    """``sim_node --warm-up [ENGINE ...]``: compile the engines (default: all); exit code."""
    from rattle_sim.solve.engines import ENGINE_NAMES

    unknown = [e for e in engines if e not in ENGINE_NAMES]
    if unknown:
        print(f'sim_node: error: --warm-up {unknown[0]}: unknown engine; choose from '
              f'{", ".join(ENGINE_NAMES)}', file=sys.stderr)
        return EXIT_USAGE
    engines = list(engines or ENGINE_NAMES)
    beside = start_side_compile(engines)  # on a second core, while this one compiles
    try:
        for engine in engines:
            if beside is not None and engine != 'exact':
                beside.wait()  # it compiled this engine: what follows loads it
            seconds = warm_up(engine, log=lambda line: print(f'sim_node: {line}', flush=True))
            print(f'sim_node: the {engine} engine is ready ({seconds:.1f} s)', flush=True)
        if beside is not None:
            beside.wait()
    finally:
        if beside is not None and beside.poll() is None:  # stopped by an error or a signal
            beside.kill()
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
