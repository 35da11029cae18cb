"""A scenario: one preset under one operating condition, fully resolved in SI.

:func:`build_scenario` is the single boundary where a preset, a condition,
an engine speed and damping options become the packed model, the excitation,
the static operating point and the resolved damping.  Simulation, linear
analysis, the command line and the node all start from here.
"""

from dataclasses import dataclass, field
import math
from typing import Mapping, Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.model import operating_point as op
from rattle_sim.model.conditions import condition_for_throttle, CONDITIONS
from rattle_sim.model.driveline import Driveline, RelativeModel
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.presets import load_preset, Preset

__all__ = ['build_scenario', 'describe', 'Scenario']


@dataclass(frozen=True)
class Scenario:
    """Everything needed to simulate or linearise one operating condition.

    :param preset: the source preset
    :param condition: ``wot``, ``coast`` or ``mixed``
    :param rpm: engine speed [rev/min]
    :param throttle: throttle in [0, 1] (1 WOT, 0 coast)
    :param driveline: the driveline structure
    :param model: the packed relative model, damping included
    :param profile: engine torque profile [N·m, rad]
    :param omega: firing angular frequency [rad/s]
    :param drag_torques: generalized drag torques T_D [N·m], shape (n_dof,)
    :param static_forces: coupling forces at the static point [N·m or N]
    :param static_deflections: coupling deflections at the static point [rad or m]
    :param stiffness: linearised stiffness at the static point
    :param damping: resolved coupling damping
    :param damping_ratio: damping ratio zeta used
    """

    preset: Preset
    condition: str
    rpm: float
    throttle: float
    driveline: Driveline
    model: RelativeModel
    profile: TorqueProfile
    omega: float
    drag_torques: np.ndarray
    static_forces: np.ndarray
    static_deflections: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    damping_ratio: float
    notes: tuple = field(default=())

    @property
    def firing_hz(self) -> float:
        """Return the firing frequency [Hz]."""
        return self.omega / (2.0 * math.pi)

    @property
    def excitation(self) -> np.ndarray:
        """Return the packed engine excitation for the kernels."""
        return self.profile.excitation(self.omega)

    @property
    def drag_accel(self) -> np.ndarray:
        """Return g_D = P M^-1 T_D, shape (n,)."""
        return self.model.drag_accel(self.drag_torques)

    def initial_state(self) -> np.ndarray:
        """Return the static operating point as a state [delta_s, 0]."""
        return np.concatenate((self.static_deflections, np.zeros(self.model.n)))

    def half_backlash(self, coupling: str) -> float:
        """Return b/2 of a mesh coupling [m]."""
        return 0.5 * self.driveline.coupling(coupling).law.backlash


def build_scenario(preset: Union[str, Preset], condition: str = 'wot', rpm: float = 1800.0, *,
                   throttle: Union[float, None] = None, damping_ratio: Union[float, None] = None,
                   damping: Union[Mapping[str, float], None] = None,
                   inertia_reading: str = 'corrected') -> Scenario:
    """Resolve a preset under a condition into a :class:`Scenario`.

    :param preset: preset name, file path or loaded :class:`Preset`
    :param condition: ``wot`` or ``coast``; coast adds the clutch stopper
    :param rpm: engine speed [rev/min], clamped to the tables' range
    :param throttle: override the throttle (default 1 for wot, 0 for coast)
    :param damping_ratio: damping ratio zeta (default from the preset, 0.124)
    :param damping: explicit damping coefficients by coupling name
    :param inertia_reading: ``corrected`` or ``as_printed`` (MODEL_NOTES §2)
    """
    if not isinstance(preset, Preset):
        preset = load_preset(preset, inertia_reading=inertia_reading)
    if condition not in CONDITIONS:
        raise ParameterError('condition', condition, f'must be one of {list(CONDITIONS)}')
    if not isinstance(rpm, (int, float)) or not math.isfinite(rpm) or rpm <= 0:
        raise ParameterError('rpm', rpm, 'must be a finite positive engine speed')
    if throttle is None:
        throttle = 1.0 if condition == 'wot' else 0.0
    if not math.isfinite(throttle) or not 0.0 <= throttle <= 1.0:
        raise ParameterError('throttle', throttle, 'must lie in [0, 1]')
    zeta = preset.damping_defaults() if damping_ratio is None else float(damping_ratio)
    if not math.isfinite(zeta) or zeta < 0.0:
        raise ParameterError('damping_ratio', damping_ratio, 'must be finite and >= 0')
    for name, value in (damping or {}).items():
        if not math.isfinite(value) or value < 0.0:
            raise ParameterError(f'damping.{name}', value, 'must be finite and >= 0')
    driveline = preset.driveline(condition)
    unknown = set(damping or {}) - set(driveline.coupling_names)
    if unknown:
        raise ParameterError('damping', sorted(unknown),
                             f'unknown couplings; choose from {driveline.coupling_names}')
    engine, drags = preset.engine_map(), preset.drag_table()
    notes = []
    lo = max(engine.speed_range[0], drags.speed_range[0])
    hi = min(engine.speed_range[1], drags.speed_range[1])
    if not lo <= rpm <= hi:
        notes.append(f'engine speed {rpm:g} rpm clamped to the table range [{lo:g}, {hi:g}]')
        rpm = min(max(rpm, lo), hi)
    profile = engine.profile(rpm, throttle)
    drag_torques = driveline.drag_vector(drags.at(rpm))
    undamped = driveline.assemble(np.zeros(driveline.n_couplings))
    forces = op.static_forces(undamped, profile.mean, undamped.drag_accel(drag_torques))
    deflections = op.static_deflections(driveline, forces)
    stiffness = op.linear_stiffness(driveline, deflections)
    coefficients = op.resolve_damping(driveline, stiffness, op.effective_masses(undamped), zeta,
                                      damping)
    return Scenario(preset, condition_for_throttle(throttle), float(rpm), float(throttle),
                    driveline, driveline.assemble(coefficients), profile,
                    engine.omega(rpm), drag_torques, forces, deflections, stiffness,
                    coefficients, zeta, tuple(notes))


def describe(scenario: Scenario) -> dict:
    """Return the fully resolved SI parameter set of ``scenario`` (JSON/YAML-ready)."""
    from rattle_sim.model.operating_point import effective_masses

    d = scenario.driveline
    masses = effective_masses(scenario.model)
    couplings = {}
    for j, c in enumerate(d.couplings):
        entry = c.law.describe()
        entry['row'] = {k: float(v) for k, v in c.row.items()}
        unit = 'm' if c.translational else 'rad'
        entry.update({
            'effective_mass': float(masses[j]),
            'linear_stiffness': float(scenario.stiffness[j]),
            'damping': float(scenario.damping[j]),
            'damping_ratio': float(scenario.damping[j] / (2.0 * math.sqrt(
                scenario.stiffness[j] * masses[j]))) if scenario.stiffness[j] > 0 else None,
            'static_force': float(scenario.static_forces[j]),
            f'static_deflection_{unit}': float(scenario.static_deflections[j])})
        couplings[c.name] = entry
    p = scenario.profile
    described = {
        'preset': scenario.preset.name, 'description': scenario.preset.description,
        'inertia_reading': scenario.preset.inertia_reading, 'condition': scenario.condition,
        'rpm': scenario.rpm, 'throttle': scenario.throttle, 'firing_hz': scenario.firing_hz,
        'damping_ratio': scenario.damping_ratio,
        'inertias_kg_m2': {i.name: i.value for i in d.inertias},
        'engine_inertia': d.engine_inertia,
        'roles': dict(d.roles),
        'engine_torque': {'mean_n_m': p.mean, 'harmonics': [
            {'order': i + 1, 'amplitude_n_m': a, 'phase_rad': ph}
            for i, (a, ph) in enumerate(zip(p.amplitudes, p.phases))]},
        'drag_torques_n_m': {name: float(v) for name, v in
                             zip(d.inertia_names, scenario.drag_torques) if v != 0.0},
        'couplings': couplings,
        'notes': list(scenario.notes),
    }
    if tuple(d.gear_pairs) != ('engaged', 'unloaded'):  # a gearbox of the preset's own
        described['gear_pairs'] = dict(d.gear_pairs)
    return described
