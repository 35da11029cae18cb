"""A driveline as data: inertias plus couplings, and its assembled equations.

One assembler serves every configuration: the 6-DOF single-mass flywheel and
the 7-DOF dual-mass flywheel differ only in their lists of inertias and
couplings.  Coupling ``j`` measures the relative displacement
``delta_j = P[j] . theta`` (Eqs. 25-26); its force ``f_j`` acts on the
inertias as ``-P[j]^T f_j``.  In relative coordinates the equations of motion
are exactly::

    ddelta = -A f(delta, ddelta) + P M^-1 (e_E T_E(t) + T_D),   A = P M^-1 P^T

(Eq. 28 with ``P`` of full row rank), so no absolute angle is integrated.
"""

from dataclasses import dataclass, field
import math
from typing import Mapping, Union

import numpy as np

from rattle_sim.errors import ParameterError
from rattle_sim.model.laws import CouplingLaw

__all__ = ['Coupling', 'Driveline', 'Inertia', 'RelativeModel', 'ROLES']

#: Roles a driveline names couplings for: the analysed gear pairs, the clutch (the
#: coupling that transmits T_C) and the multi-staged torsional damper.
ROLES = ('engaged_mesh', 'unloaded_mesh', 'clutch', 'damper')


@dataclass(frozen=True)
class Inertia:
    """A rotating inertia.

    :param name: identifier, e.g. ``flywheel``
    :param value: mass moment of inertia [kg·m²]
    """

    name: str
    value: float

    def __post_init__(self) -> None:
        """Reject missing, non-finite or non-positive inertias."""
        try:
            value = float(self.value)
        except (TypeError, ValueError):
            raise ParameterError(f'inertias.{self.name}', self.value, 'must be a number')
        if not math.isfinite(value) or value <= 0.0:
            raise ParameterError(f'inertias.{self.name}', self.value,
                                 'must be a finite positive inertia [kg m^2]')
        object.__setattr__(self, 'value', value)


@dataclass(frozen=True)
class Coupling:
    """A coupling between inertias.

    :param name: identifier, published as the JointState name
    :param law: the coupling law
    :param row: ``{inertia name: coefficient}`` so that delta = sum(c * theta);
        coefficients are 1 for a shaft and gear radii [m] for a mesh
    :param damping_scale: multiplier of the default damping ratio (0.2 on the
        unloaded mesh, MODEL_NOTES §7)
    :param damping: explicit damping coefficient [N·m·s/rad or N·s/m], or None
        to derive it from the damping ratio
    :param damping_ratio: the coupling's own damping ratio zeta_j (a calibrated value),
        used instead of the common ratio times ``damping_scale``; None: not set
    """

    name: str
    law: CouplingLaw
    row: Mapping[str, float]
    damping_scale: float = 1.0
    damping: Union[float, None] = None
    damping_ratio: Union[float, None] = None

    @property
    def translational(self) -> bool:
        """Return True for a gear mesh (displacement in m, force in N), else rad and N·m."""
        return self.law.translational


@dataclass(frozen=True)
class Driveline:
    """Inertias, couplings, where the engine acts and which way the drags act.

    :param name: configuration name, e.g. ``smf`` or ``dmf``
    :param inertias: the inertias, in state order
    :param couplings: the couplings, in relative-coordinate order
    :param engine_inertia: name of the inertia the engine torque acts on
    :param drag_signs: ``{inertia name: +1 or -1}``, the direction in which a
        drag magnitude acts on that inertia (MODEL_NOTES §5)
    :param roles: ``{role: coupling name}`` for the roles of :data:`ROLES` that
        the driveline has (the analyses find the engaged pair and the clutch here;
        ``unloaded_mesh`` is the first loose pair, where there is one)
    :param gear_pairs: ``{label: coupling name}`` of every gear pair, in the gearbox's
        order (the engaged one is ``roles['engaged_mesh']``, the others are loose); the
        paper's drivelines have ``engaged`` and ``unloaded``; empty: taken from the roles
    """

    name: str
    inertias: tuple
    couplings: tuple
    engine_inertia: str
    drag_signs: Mapping[str, float] = field(default_factory=dict)
    roles: Mapping[str, str] = field(default_factory=dict)
    gear_pairs: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Check names and the rank of the projection."""
        if not self.gear_pairs:
            pairs = {label: self.roles[f'{label}_mesh'] for label in ('engaged', 'unloaded')
                     if f'{label}_mesh' in self.roles}
            object.__setattr__(self, 'gear_pairs', pairs)
        for label, coupling in self.gear_pairs.items():
            if coupling not in self.coupling_names:
                raise ParameterError(f'gear_pairs.{label}', coupling,
                                     f'not one of the couplings {self.coupling_names}')
        names = [i.name for i in self.inertias]
        if len(set(names)) != len(names):
            raise ParameterError('inertias', names, 'names must be unique')
        if self.engine_inertia not in names:
            raise ParameterError('engine_inertia', self.engine_inertia,
                                 f'not one of the inertias {names}')
        for c in self.couplings:
            for inertia in c.row:
                if inertia not in names:
                    raise ParameterError(f'couplings.{c.name}.row', inertia,
                                         f'not one of the inertias {names}')
        for inertia in self.drag_signs:
            if inertia not in names:
                raise ParameterError('drag_signs', inertia, f'not one of the inertias {names}')
        for role, coupling in self.roles.items():
            if role not in ROLES:
                raise ParameterError('roles', role, f'not one of the roles {list(ROLES)}')
            if coupling not in self.coupling_names:
                raise ParameterError(f'roles.{role}', coupling,
                                     f'not one of the couplings {self.coupling_names}')
        p = self.projection()
        if np.linalg.matrix_rank(p) != len(self.couplings):
            raise ParameterError('couplings', [c.name for c in self.couplings],
                                 'relative coordinates are not independent')

    @property
    def n_dof(self) -> int:
        """Return the number of absolute degrees of freedom."""
        return len(self.inertias)

    @property
    def n_couplings(self) -> int:
        """Return the number of couplings (relative coordinates)."""
        return len(self.couplings)

    @property
    def inertia_names(self) -> list:
        """Return the inertia names in state order."""
        return [i.name for i in self.inertias]

    @property
    def coupling_names(self) -> list:
        """Return the coupling names in relative-coordinate order."""
        return [c.name for c in self.couplings]

    def coupling(self, name: str) -> Coupling:
        """Return the coupling called ``name``."""
        for c in self.couplings:
            if c.name == name:
                return c
        raise ParameterError('coupling', name, f'the {self.name} driveline has no such '
                             f'coupling (it has {list(self.coupling_names)})')

    def index(self, name: str) -> int:
        """Return the relative-coordinate index of coupling ``name``."""
        return self.coupling_names.index(name)

    def role(self, role: str) -> Coupling:
        """Return the coupling that plays ``role`` (one of :data:`ROLES`)."""
        if role not in self.roles:
            raise ParameterError('roles', role, f'the {self.name} driveline names no such '
                                                f'coupling (it has {dict(self.roles)})')
        return self.coupling(self.roles[role])

    @property
    def engaged_pair(self) -> Union[str, None]:
        """Return the label of the engaged gear pair (None without one)."""
        engaged = self.roles.get('engaged_mesh')
        return next((label for label, c in self.gear_pairs.items() if c == engaged), None)

    @property
    def loose_pairs(self) -> list:
        """Return the labels of the loose gear pairs, in the gearbox's order."""
        return [label for label in self.gear_pairs if label != self.engaged_pair]

    def mass_matrix(self) -> np.ndarray:
        """Return M = diag(I), shape (n_dof, n_dof) [kg·m²]."""
        return np.diag([i.value for i in self.inertias])

    def projection(self) -> np.ndarray:
        """Return P with delta = P theta, shape (n_couplings, n_dof) (Eq. 26d)."""
        names = self.inertia_names
        p = np.zeros((self.n_couplings, self.n_dof))
        for j, c in enumerate(self.couplings):
            for inertia, coefficient in c.row.items():
                p[j, names.index(inertia)] = coefficient
        return p

    def engine_vector(self) -> np.ndarray:
        """Return e_E, the generalized-force direction of the engine torque."""
        e = np.zeros(self.n_dof)
        e[self.inertia_names.index(self.engine_inertia)] = 1.0
        return e

    def drag_vector(self, magnitudes: Mapping[str, float]) -> np.ndarray:
        """Return the generalized drag torques T_D [N·m] from drag magnitudes.

        :param magnitudes: ``{inertia name: drag magnitude [N·m]}``
        """
        d = np.zeros(self.n_dof)
        names = self.inertia_names
        for inertia, value in magnitudes.items():
            if inertia in self.drag_signs:
                d[names.index(inertia)] += self.drag_signs[inertia] * value
        return d

    def assemble(self, damping: np.ndarray) -> 'RelativeModel':
        """Return the packed relative-coordinate model with coupling dampings ``damping``.

        :param damping: damping coefficient of each coupling, shape (n_couplings,)
        """
        return RelativeModel.from_driveline(self, np.asarray(damping, dtype=float))


@dataclass(frozen=True)
class RelativeModel:
    """The assembled equations of motion in relative coordinates.

    :param driveline: the source driveline
    :param mobility: A = P M^-1 P^T, shape (n, n)
    :param force_map: P M^-1, shape (n, n_dof): generalized torque to ddelta
    :param engine_gain: P M^-1 e_E, shape (n,)
    :param damping: viscous damping of each coupling [N·m·s/rad or N·s/m], shape (n,)
    """

    driveline: Driveline
    mobility: np.ndarray
    force_map: np.ndarray
    engine_gain: np.ndarray
    damping: np.ndarray

    @classmethod
    def from_driveline(cls, driveline: Driveline, damping: np.ndarray) -> 'RelativeModel':
        """Assemble the model; see :meth:`Driveline.assemble`."""
        damping = np.asarray(damping, dtype=float)
        if damping.shape != (driveline.n_couplings,):
            raise ParameterError('damping', damping.tolist(),
                                 f'needs one coefficient per coupling ({driveline.n_couplings})')
        p = driveline.projection()
        force_map = p @ np.diag(1.0 / np.diag(driveline.mass_matrix()))
        return cls(driveline, force_map @ p.T, force_map, force_map @ driveline.engine_vector(),
                   damping)

    @property
    def n(self) -> int:
        """Return the number of relative coordinates."""
        return self.mobility.shape[0]

    @property
    def laws(self) -> tuple:
        """Return the coupling laws in relative-coordinate order."""
        return tuple(c.law for c in self.driveline.couplings)

    def drag_accel(self, drag_torques: np.ndarray) -> np.ndarray:
        """Return g_D = P M^-1 T_D for generalized drag torques ``drag_torques`` [N·m]."""
        return self.force_map @ drag_torques

    def forces(self, delta: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Return the coupling forces f(delta, rate) [N·m or N], shape (n,)."""
        return np.array([float(law.force(d, r, c)) for law, d, r, c in
                         zip(self.laws, delta, rate, self.damping)])
