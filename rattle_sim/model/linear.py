"""Linear analysis at the static operating point: modes and mobility.

The linearised system uses the same projection as the nonlinear model:
``K = P^T diag(k) P`` and ``C = P^T diag(c) P`` with ``k`` each coupling's
stage stiffness at the static point (Eqs. 1-4) and ``c`` its damping.  Modes
solve the generalized symmetric eigenproblem ``K v = w^2 M v``.
"""

from dataclasses import dataclass
import math
from typing import Union

import numpy as np
import scipy.linalg

from rattle_sim.model.scenario import Scenario

__all__ = ['damped_modes', 'damping_matrix', 'loose_gear', 'loose_gears', 'mobilities',
           'mobility', 'Modes', 'modes', 'slowest_decay_s', 'stiffness_matrix']

#: Frequencies below this are reported as rigid-body modes [Hz].
RIGID_BODY_HZ = 1e-3


@dataclass(frozen=True)
class Modes:
    """Natural frequencies and mode shapes of the linearised driveline.

    :param frequencies_hz: natural frequencies, ascending [Hz], shape (n_dof,)
    :param shapes: mode shapes as columns, each scaled to a largest entry of +1,
        shape (n_dof, n_dof)
    :param inertia_names: row labels of ``shapes``
    :param energy_fractions: strain-energy fraction of each coupling in each mode,
        shape (n_couplings, n_dof); columns sum to 1 (0 for the rigid-body mode)
    :param coupling_names: row labels of ``energy_fractions``
    """

    frequencies_hz: np.ndarray
    shapes: np.ndarray
    inertia_names: list
    energy_fractions: np.ndarray
    coupling_names: list

    def dominant_coupling(self, mode: int) -> str:
        """Return the coupling holding most strain energy in ``mode`` ('rigid body' at 0 Hz)."""
        if self.frequencies_hz[mode] < RIGID_BODY_HZ:
            return 'rigid body'
        return self.coupling_names[int(np.argmax(self.energy_fractions[:, mode]))]

    def mode_of(self, coupling: str) -> int:
        """Return the index of the mode with the largest strain-energy share in ``coupling``."""
        row = self.energy_fractions[self.coupling_names.index(coupling)]
        return int(np.argmax(row))

    def to_dict(self) -> dict:
        """Return a JSON-ready description."""
        return {
            'natural_frequencies_hz': [float(f) for f in self.frequencies_hz],
            'dominant_coupling': [self.dominant_coupling(i)
                                  for i in range(len(self.frequencies_hz))],
            'mode_shapes': {name: [float(v) for v in self.shapes[i]]
                            for i, name in enumerate(self.inertia_names)},
        }


def stiffness_matrix(scenario: Scenario) -> np.ndarray:
    """Return K = P^T diag(k) P at the static point [N·m/rad], shape (n_dof, n_dof)."""
    p = scenario.driveline.projection()
    return p.T @ np.diag(scenario.stiffness) @ p


def damping_matrix(scenario: Scenario) -> np.ndarray:
    """Return C = P^T diag(c) P [N·m·s/rad], shape (n_dof, n_dof)."""
    p = scenario.driveline.projection()
    return p.T @ np.diag(scenario.damping) @ p


def modes(scenario: Scenario) -> Modes:
    """Return the undamped modes of the linearised driveline."""
    k = stiffness_matrix(scenario)
    m = scenario.driveline.mass_matrix()
    eigenvalues, vectors = scipy.linalg.eigh(k, m)
    frequencies = np.sqrt(np.clip(eigenvalues, 0.0, None)) / (2.0 * np.pi)
    order = np.argsort(frequencies)
    frequencies, vectors = frequencies[order], vectors[:, order]
    peaks = vectors[np.argmax(np.abs(vectors), axis=0), np.arange(vectors.shape[1])]
    shapes = vectors / peaks
    strain = (scenario.driveline.projection() @ vectors) ** 2 * scenario.stiffness[:, None]
    totals = strain.sum(axis=0)
    fractions = np.divide(strain, totals, out=np.zeros_like(strain), where=totals > 1e-12 *
                          max(totals.max(), 1e-300))
    return Modes(frequencies, shapes, scenario.driveline.inertia_names, fractions,
                 scenario.driveline.coupling_names)


def _velocities(scenario: Scenario, frequencies_hz: np.ndarray) -> np.ndarray:
    """Return j w Theta / T_E of every inertia [rad/(s·N·m)], shape (n_f, n_dof).

    The engine torque acts where the driveline's engine acts.
    """
    k = stiffness_matrix(scenario)
    c = damping_matrix(scenario)
    m = scenario.driveline.mass_matrix()
    force = scenario.driveline.engine_vector()
    frequencies = np.asarray(frequencies_hz, dtype=float)
    result = np.empty((len(frequencies), scenario.driveline.n_dof), dtype=complex)
    for i, f in enumerate(frequencies):
        w = 2.0 * np.pi * f
        result[i] = 1j * w * np.linalg.solve(k + 1j * w * c - w * w * m, force)
    return result


def mobility(scenario: Scenario, frequencies_hz: np.ndarray,
             response: Union[str, None] = None) -> np.ndarray:
    """Return the mobility Y(f) = j w Theta_response / T_E [rad/(s·N·m)] (Figs. 5b, 12b).

    The engine torque acts where the driveline's engine acts; the response is
    the angular velocity of inertia ``response``.

    :param scenario: the linearised scenario
    :param frequencies_hz: frequencies [Hz], shape (n_f,)
    :param response: inertia name of the response; None: the first loose gear (the
        paper's ``unloaded_gear``), or the output shaft without a loose pair
    :return: complex mobility, shape (n_f,)
    """
    if response is None:
        response = loose_gear(scenario.driveline)
    row = scenario.driveline.inertia_names.index(response)
    return _velocities(scenario, frequencies_hz)[:, row]


def mobilities(scenario: Scenario, frequencies_hz: np.ndarray) -> dict:
    """Return the mobility at each loose gear, by pair, in the gearbox's order.

    :param scenario: the linearised scenario
    :param frequencies_hz: frequencies [Hz], shape (n_f,)
    :return: ``{pair label: complex mobility [rad/(s·N·m)], shape (n_f,)}``; empty
        without a loose pair
    """
    gears = loose_gears(scenario.driveline)
    if not gears:
        return {}
    velocities = _velocities(scenario, frequencies_hz)
    names = scenario.driveline.inertia_names
    return {label: velocities[:, names.index(gear)] for label, gear in gears.items()}


def loose_gears(driveline) -> dict:
    """Return ``{pair label: loose-gear inertia}`` of each loose pair, in the gearbox's order.

    A loose gear is the inertia its pair drives (the other one is the input shaft).
    """
    return {label: next(name for name in driveline.coupling(driveline.gear_pairs[label]).row
                        if name != 'input_shaft')
            for label in driveline.loose_pairs}


def loose_gear(driveline) -> str:
    """Return the inertia of the first loose gear (the paper's ``unloaded_gear``).

    Without a loose pair: the output shaft.
    """
    return next(iter(loose_gears(driveline).values()), 'output_shaft')


def damped_modes(scenario: Scenario) -> np.ndarray:
    """Return the eigenvalues of the damped linearised driveline [1/s].

    In relative coordinates, ``ddelta = -A (diag(k) delta + diag(c) rate)``, so the
    rigid-body mode is absent by construction.  The clutch sits in its static
    stage and the viscous damping of each coupling acts (the hysteresis does
    not: it is not viscous).  Eigenvalues come in conjugate pairs
    ``-sigma +- j omega_d``.
    """
    a = scenario.model.mobility
    n = a.shape[0]
    system = np.block([[np.zeros((n, n)), np.eye(n)],
                       [-a @ np.diag(scenario.stiffness), -a @ np.diag(scenario.damping)]])
    return np.linalg.eigvals(system)


def slowest_decay_s(scenario: Scenario) -> float:
    """Return the longest decay time 1/sigma of the damped linear modes [s].

    This is the time constant of the slowest transient (in the paper's
    drivelines the drive-shaft mode near 7.6 Hz, whose modal damping is far
    below the coupling's own ratio): a steady state needs several of it.
    Free motions (a coupling of zero stiffness, e.g. a mesh resting inside its
    backlash: eigenvalue 0) are no transient and are skipped; ``inf`` when some
    vibration mode is undamped.
    """
    eigenvalues = damped_modes(scenario)
    scale = float(np.max(np.abs(eigenvalues))) if eigenvalues.size else 0.0
    rates = -np.real(eigenvalues[np.abs(eigenvalues) > 1e-9 * scale])
    slowest = float(np.min(rates)) if rates.size else math.inf
    return 1.0 / slowest if slowest > 0.0 else math.inf
