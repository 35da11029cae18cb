"""Static operating point, linearised stiffness and damping resolution.

Under constant (mean) loads the relative coordinates settle where
``A f(delta_s, 0) = g_E T_M + g_D``, i.e. ``f_s = A^-1 (g_E T_M + g_D)``.
This holds in WOT, where the loads balance, and in coast, where the whole
driveline decelerates: the rigid-body acceleration is already in the
projected loads.  Each coupling's deflection then follows from inverting its
own law at zero rate (the centre line of the hysteresis loop).
"""

import math

import numpy as np
from scipy.optimize import brentq

from rattle_sim.errors import ParameterError
from rattle_sim.model.couplings import ClutchDamper, GearMesh
from rattle_sim.model.driveline import Driveline, RelativeModel

#: Deflection tolerance of the static solution [rad or m].
STATIC_XTOL = 1e-15


def static_forces(model: RelativeModel, mean_torque: float,
                  drag_accel: np.ndarray) -> np.ndarray:
    """Return the static coupling forces f_s [N·m or N], shape (n,).

    :param model: assembled relative model
    :param mean_torque: mean engine torque T_M [N·m]
    :param drag_accel: g_D = P M^-1 T_D, shape (n,)
    """
    return np.linalg.solve(model.mobility, model.engine_gain * mean_torque + drag_accel)


def _elastic(law, delta: float) -> float:
    if isinstance(law, ClutchDamper):
        return float(law.elastic_torque(delta))
    if isinstance(law, GearMesh):
        return float(law.force(delta, 0.0))
    return law.stiffness * delta


def _invert(law, force: float) -> float:
    if not isinstance(law, (ClutchDamper, GearMesh)):
        return force / law.stiffness
    scale = 0.5 * law.backlash + abs(force) / law.stiffness if isinstance(law, GearMesh) \
        else 0.1
    lo, hi = -scale, scale
    for _ in range(200):
        if _elastic(law, lo) <= force <= _elastic(law, hi):
            break
        lo, hi = 2.0 * lo, 2.0 * hi
    else:  # only with a law whose elastic force saturates (a zero-stiffness last stage)
        raise ParameterError('', float(force), 'no static deflection carries this mean load: '
                             f'the elastic force stays within [{_elastic(law, lo):.6g}, '
                             f'{_elastic(law, hi):.6g}]')
    return brentq(lambda x: _elastic(law, x) - force, lo, hi, xtol=STATIC_XTOL, maxiter=500)


def static_deflections(driveline: Driveline, forces: np.ndarray) -> np.ndarray:
    """Return the static deflection of each coupling [rad or m] under ``forces``.

    :raises ParameterError: naming the coupling whose law cannot carry its static force
    """
    result = []
    for c, f in zip(driveline.couplings, forces):
        try:
            result.append(_invert(c.law, f))
        except ParameterError as exc:
            raise exc.within(c.name) from None
    return np.array(result)


def linear_stiffness(driveline: Driveline, deflections: np.ndarray) -> np.ndarray:
    """Return each coupling's stage stiffness at ``deflections`` [N·m/rad or N/m]."""
    return np.array([c.law.stage_stiffness(d) for c, d in zip(driveline.couplings, deflections)])


def effective_masses(model: RelativeModel) -> np.ndarray:
    """Return m_j = 1 / (P M^-1 P^T)_jj, each coupling's effective mass [kg·m² or kg]."""
    return 1.0 / np.diag(model.mobility)


def resolve_damping(driveline: Driveline, stiffness: np.ndarray, masses: np.ndarray,
                    ratio: float, explicit=None) -> np.ndarray:
    """Return each coupling's viscous damping c_j = 2 zeta_j sqrt(k_j m_j) (MODEL_NOTES §7).

    zeta_j is ``ratio`` times the coupling's ``damping_scale``.  Explicit
    coefficients (the coupling's own, then ``explicit[name]``) take precedence.

    :param driveline: the driveline
    :param stiffness: linearised stiffness per coupling
    :param masses: effective mass per coupling
    :param ratio: damping ratio zeta
    :param explicit: optional ``{coupling name: c}``
    """
    explicit = explicit or {}
    result = []
    for c, k, m in zip(driveline.couplings, stiffness, masses):
        if c.name in explicit:
            result.append(float(explicit[c.name]))
        elif c.damping is not None:
            result.append(float(c.damping))
        else:
            result.append(2.0 * ratio * c.damping_scale * math.sqrt(max(k, 0.0) * m))
    return np.array(result)
