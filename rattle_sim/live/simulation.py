"""Live simulation: the driveline under inputs that change while it runs.

This is the ROS-free core of the node.  :class:`LiveSimulation` owns an
engine's stepper (see :mod:`rattle_sim.solve.engines`) and rebuilds its load
(engine excitation and drags) from the current throttle, engine speed and
optional torque-profile override before every chunk, so a tip-in or tip-out
applies from the next integration step with the state carried over (paper
§4.3).  Pacing against the wall clock is :mod:`rattle_sim.live.pacing`.
"""

from dataclasses import dataclass
import math
import threading
from typing import NamedTuple, Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.model.conditions import condition_for_throttle
from rattle_sim.model.engine import blend, TorqueProfile
from rattle_sim.model.presets import load_preset
from rattle_sim.model.scenario import build_scenario, Scenario
from rattle_sim.model.schema import torque_profile_values
from rattle_sim.solve.engines import DEFAULT_ENGINE, EngineOptions, make_stepper

__all__ = ['LiveInputs', 'LiveSimulation', 'parse_torque_profile']


def parse_torque_profile(values) -> TorqueProfile:
    """Return a profile from ``[T_M, T_1..T_n, phi_1..phi_n]`` [N·m, rad].

    The values pass the bounds of a preset's torque tables (:mod:`rattle_sim.model.schema`).

    :raises ParameterError: on a wrong length, or naming the element that is NaN/inf, out
        of bounds or a negative amplitude
    """
    data = torque_profile_values(values)
    return TorqueProfile(data.mean, data.amplitudes, data.phases)


@dataclass
class LiveInputs:
    """The operator's inputs, as last received.

    :param throttle: target throttle in [0, 1]
    :param rpm: engine speed [rev/min]
    :param wot_override: a WOT profile replacing the table, or None
    """

    throttle: float
    rpm: float
    wot_override: Union[TorqueProfile, None] = None


class _EndLoads(NamedTuple):
    """The loads at one engine speed between which the throttle blends.

    :param wot: the packed WOT excitation (see :mod:`rattle_sim.model.engine`)
    :param coast: the packed coast excitation
    :param wot_padded: ``wot`` with zero harmonics up to the longer profile's count
    :param coast_padded: ``coast`` likewise
    :param drag_accel: g_D = P M^-1 T_D, the drags in relative coordinates [rad/s² or m/s²]
    """

    wot: np.ndarray
    coast: np.ndarray
    wot_padded: np.ndarray
    coast_padded: np.ndarray
    drag_accel: np.ndarray


class LiveSimulation:
    """A driveline integrated in chunks under live inputs.

    The driveline always includes the coast stopper (it is hardware; in WOT
    the clutch never reaches it).  Damping is resolved once, at the initial
    operating point, and stays fixed.

    :param preset: preset name or file path
    :param rpm: initial engine speed [rev/min]
    :param throttle: initial throttle in [0, 1]
    :param damping_ratio: damping ratio zeta, or None for the preset's
    :param ramp_s: time for the throttle to travel 0 -> 1 [s]; 0 is abrupt
    :param engine: the engine (see :mod:`rattle_sim.solve.engines`)
    :param options: the engine's settings (internal sample rate, tolerance)
    """

    def __init__(self, preset: str, *, rpm: float = 1800.0, throttle: float = 1.0,
                 damping_ratio: Union[float, None] = None, ramp_s: float = 0.0,
                 engine: str = DEFAULT_ENGINE, options: EngineOptions = EngineOptions()) -> None:
        self.preset = load_preset(preset)
        self.engine = self.preset.engine_map()
        self.drags = self.preset.drag_table()
        self.speed_range = (max(self.engine.speed_range[0], self.drags.speed_range[0]),
                            min(self.engine.speed_range[1], self.drags.speed_range[1]))
        rpm, _ = self.clamp_rpm(rpm)
        self.scenario: Scenario = build_scenario(self.preset, 'coast', rpm, throttle=throttle,
                                                 damping_ratio=damping_ratio)
        self._engine_name, self._options = engine, options
        self.stepper = make_stepper(engine, self.scenario, options)
        self.inputs = LiveInputs(throttle, rpm)
        self.throttle = float(throttle)
        self.ramp_s = float(ramp_s)
        self._lock = threading.Lock()
        self._load_key = None
        self._ends = None
        layout = self.stepper.layout
        self._state_columns = np.array([layout.column(name, quantity)
                                        for quantity in ('delta', 'rate', 'force')
                                        for name in layout.names])
        #: The gear pairs' couplings, in the gearbox's order (the paper's: engaged_mesh,
        #: unloaded_mesh): the entries of ``driveline/mesh_accelerations``.
        self.mesh_names = tuple(self.scenario.driveline.gear_pairs.values())
        self._accel_columns = np.array([layout.column(name, 'accel')
                                        for name in self.mesh_names])

    # Inputs (thread-safe) ------------------------------------------------------------------

    def clamp_rpm(self, rpm: float) -> tuple:
        """Return ``(rpm clamped to the tables' range, whether it was clamped)``."""
        lo, hi = self.speed_range
        clamped = min(max(float(rpm), lo), hi)
        return clamped, clamped != float(rpm)

    def set_throttle(self, throttle: float) -> None:
        """Set the target throttle in [0, 1]; it applies from the next chunk."""
        if not math.isfinite(throttle) or not 0.0 <= throttle <= 1.0:
            raise ParameterError('throttle', throttle, 'must lie in [0, 1]')
        with self._lock:
            self.inputs.throttle = float(throttle)

    def set_engine_speed(self, rpm: float) -> bool:
        """Set the engine speed [rev/min]; return True if it had to be clamped."""
        if not math.isfinite(rpm) or rpm <= 0.0:
            raise ParameterError('engine_speed', rpm, 'must be a finite positive speed [rpm]')
        rpm, clamped = self.clamp_rpm(rpm)
        with self._lock:
            self.inputs.rpm = rpm
        return clamped

    def set_wot_profile(self, profile: Union[TorqueProfile, None]) -> None:
        """Override the WOT torque profile (None restores the table)."""
        with self._lock:
            self.inputs.wot_override = profile

    def set_ramp(self, ramp_s: float) -> None:
        """Set the throttle ramp time [s] (0 is an abrupt change)."""
        if not math.isfinite(ramp_s) or ramp_s < 0.0:
            raise ParameterError('throttle_ramp_s', ramp_s, 'must be finite and >= 0')
        self.ramp_s = float(ramp_s)

    # Load ----------------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Return the simulated time [s]."""
        return self.stepper.t

    @property
    def condition(self) -> str:
        """Return ``wot``, ``coast`` or ``mixed`` for the effective throttle."""
        return condition_for_throttle(self.throttle)

    @property
    def firing_hz(self) -> float:
        """Return the current firing frequency [Hz]."""
        return self.engine.omega(self.inputs.rpm) / (2.0 * math.pi)

    @property
    def lowest_firing_hz(self) -> float:
        """Return the firing frequency at the lowest engine speed of the tables [Hz]."""
        return self.engine.omega(self.speed_range[0]) / (2.0 * math.pi)

    def profile(self) -> TorqueProfile:
        """Return the engine torque profile for the current inputs."""
        rpm = self.inputs.rpm
        wot = self.inputs.wot_override or self.engine.wot_profile(rpm)
        coast = self.engine.coast_profile(rpm)
        if self.throttle >= 1.0:
            return wot
        if self.throttle <= 0.0:
            return coast
        return blend(wot, coast, self.throttle)

    def _update_load(self, dt: float) -> None:
        with self._lock:
            target = self.inputs.throttle
            rpm = self.inputs.rpm
        if self.ramp_s > 0.0:
            step = dt / self.ramp_s
            self.throttle += max(-step, min(step, target - self.throttle))
        else:
            self.throttle = target
        key = (self.throttle, rpm, id(self.inputs.wot_override))
        if key == self._load_key:
            return
        self._load_key = key
        ends = self._end_loads(rpm)
        if self.throttle >= 1.0:
            excitation = ends.wot
        elif self.throttle <= 0.0:
            excitation = ends.coast
        else:  # blend() phasor by phasor: the packed excitation is linear in the throttle
            w = self.throttle
            excitation = w * ends.wot_padded + (1.0 - w) * ends.coast_padded
            excitation[1:3] = ends.wot_padded[1:3]  # the firing frequency and harmonic count
        self.stepper.set_load(excitation, ends.drag_accel)

    def _end_loads(self, rpm: float) -> '_EndLoads':
        """Return the WOT and coast excitations and the drags at ``rpm`` (kept per speed).

        A controller moves the throttle every few milliseconds at one speed: the load of
        each throttle is then a blend of two arrays, not of two interpolated profiles.
        """
        key = (rpm, id(self.inputs.wot_override))
        if self._ends is None or self._ends[0] != key:
            omega = self.engine.omega(rpm)
            wot = self.inputs.wot_override or self.engine.wot_profile(rpm)
            coast = self.engine.coast_profile(rpm)
            n = max(wot.n_harmonics, coast.n_harmonics)
            drags = self.scenario.driveline.drag_vector(self.drags.at(rpm))
            self._ends = (key, _EndLoads(
                wot.excitation(omega), coast.excitation(omega), wot.padded(n).excitation(omega),
                coast.padded(n).excitation(omega), self.scenario.model.drag_accel(drags)))
        return self._ends[1]

    def reset(self) -> None:
        """Start again at t = 0 from the static operating point of the current inputs.

        The throttle jumps to its target (a ramp starts afresh); the damping stays the
        coefficients resolved at start-up.  The static point is that of the tables'
        torque at the current throttle and speed; a WOT profile override applies from
        t = 0 on.
        """
        with self._lock:
            throttle, rpm = self.inputs.throttle, self.inputs.rpm
        damping = dict(zip(self.scenario.driveline.coupling_names, self.scenario.damping))
        self.scenario = build_scenario(self.preset, 'coast', rpm, throttle=throttle,
                                       damping=damping,
                                       damping_ratio=self.scenario.damping_ratio)
        self.stepper = make_stepper(self._engine_name, self.scenario, self._options)
        self.throttle, self._load_key = throttle, None
        self._update_load(0.0)

    @property
    def sample_dt(self) -> float:
        """Return the interval of the integrator's sample rows [s]."""
        return 1.0 / self.stepper.sample_rate_hz

    def advance(self, t_end: float, *, out: Union[np.ndarray, None] = None) -> np.ndarray:
        """Apply the current inputs and integrate to ``t_end`` [s]; return the new samples.

        :param out: a row buffer to reuse (see the stepper's ``advance``)
        """
        self._update_load(max(t_end - self.t, 0.0))
        return self.stepper.advance(t_end, out=out)

    def outputs(self, rows: Union[np.ndarray, None] = None,
                index: Union[np.ndarray, None] = None) -> tuple:
        """Return the states to publish: position, velocity, effort, mesh accel.

        :param rows: a chunk's sample rows, or None for the initial (static) state
        :param index: the rows whose samples to publish (one message set each, a list or
            an array); None
            publishes the stepper's state now, with the forces and accelerations of
            the last row
        :return: arrays of one row per message set: per coupling the relative
            displacement [rad or m], its rate and the coupling force [N·m or N]; the
            [engaged, unloaded] relative mesh accelerations [m/s²] (zero in the static
            state)
        """
        n = len(self.stepper.layout.names)
        if rows is None or not len(rows):
            y = self.stepper.y
            return y[None, :n], y[None, n:], np.asarray(self.scenario.static_forces)[None], \
                np.zeros((1, len(self._accel_columns)))
        rows_at = rows[-1:] if index is None else rows[index]
        state = rows_at[:, self._state_columns]
        if index is None:
            state[0, :2 * n] = self.stepper.y
        return state[:, :n], state[:, n:2 * n], state[:, 2 * n:], rows_at[:, self._accel_columns]

    def headline(self) -> str:
        """Return a line naming the preset, speed, throttle, engine and resolved damping."""
        scenario = self.scenario
        names = scenario.driveline.coupling_names
        damping = ', '.join(f'{n}={c:.4g}' for n, c in zip(names, scenario.damping))
        return (f'{self.preset.name} at {self.inputs.rpm:g} rpm, throttle {self.throttle:g}, '
                f'engine {self.stepper.name}; damping (zeta={scenario.damping_ratio:g}): '
                f'{damping}')
