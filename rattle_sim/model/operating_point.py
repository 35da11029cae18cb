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

from rattle_sim.errors import ParameterError
from rattle_sim.model.driveline import Driveline, RelativeModel
from rattle_sim.model.motion import acceleration

__all__ = ['effective_masses', 'linear_stiffness', 'resolve_damping', 'static_deflections',
           'static_forces']


#: Deflection tolerance of the static solution [rad or m].
STATIC_XTOL = 1e-15


def static_forces(model: RelativeModel, mean_torque: float,
                  drag_accel: np.ndarray) -> np.ndarray:
    """Return the static coupling forces f_s [N·m or N], shape (n,).

    At rest the equation of motion (:func:`rattle_sim.model.motion.acceleration`) reads
    ``0 = g_E T_M + g_D - A f_s``: its value at zero forces is ``A f_s``.

    :param model: assembled relative model
    :param mean_torque: mean engine torque T_M [N·m]
    :param drag_accel: g_D = P M^-1 T_D, shape (n,)
    """
    unloaded = np.zeros(model.n)
    loads = [acceleration(model.mobility[i], model.engine_gain[i], mean_torque, drag_accel[i],
                          unloaded) for i in range(model.n)]
    return np.linalg.solve(model.mobility, np.array(loads, dtype=float))


def static_deflections(driveline: Driveline, forces: np.ndarray) -> np.ndarray:
    """Return the static deflection of each coupling [rad or m] under ``forces``.

    Each law's centre line (its elastic force at zero rate) is inverted: first
    its piecewise-linear limit, exactly, then the smoothed law itself from
    there (they differ only within a smoothing width of a breakpoint).

    :raises ParameterError: if a coupling cannot carry its static force
    """
    result = []
    for c, f in zip(driveline.couplings, forces):
        try:
            guess = c.law.pieces().deflection(f, field='static force')
        except ParameterError as exc:
            raise ParameterError(f'couplings.{c.name}', f'{f:.6g} N m or N',
                                 f'no deflection carries this static load: {exc.reason}'
                                 ) from None
        result.append(_refine(c.law, f, guess))
    return np.array(result)


def _refine(law, force: float, guess: float) -> float:
    """Return the root of the smoothed ``law.elastic(x) = force`` next to ``guess``."""
    def residual(x: float) -> float:
        return float(law.elastic(x)) - force
    if residual(guess) == 0.0:
        return guess
    width = 1e-9 * max(1.0, abs(guess))
    for _ in range(80):
        lo, hi = guess - width, guess + width
        if residual(lo) * residual(hi) <= 0.0:
            return _bisect(residual, lo, hi)
        width *= 2.0
    return guess  # the smoothed law never crosses: keep its piecewise-linear limit


def _bisect(residual, lo: float, hi: float) -> float:
    """Return the root of ``residual`` in ``[lo, hi]`` (opposite signs) to :data:`STATIC_XTOL`.

    Bisection: the bracket starts a few smoothing widths wide at most, so some 60
    halvings reach the tolerance (plain code: scipy.optimize would add a quarter of a
    second to every start of the node, for one root per coupling).
    """
    low = residual(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if hi - lo <= STATIC_XTOL + 4 * np.finfo(float).eps * abs(mid) or mid in (lo, hi):
            return mid
        value = residual(mid)
        if value == 0.0:
            return mid
        if (value < 0.0) == (low < 0.0):
            lo, low = mid, value
        else:
            hi = mid
    return 0.5 * (lo + hi)


def linear_stiffness(driveline: Driveline, deflections: np.ndarray) -> np.ndarray:
    """Return each coupling's stage stiffness at ``deflections`` [N·m/rad or N/m]."""
    return np.array([c.law.stage_stiffness(d) for c, d in zip(driveline.couplings, deflections)])


def effective_masses(model: RelativeModel) -> np.ndarray:
    """Return m_j = 1 / (P M^-1 P^T)_jj, each coupling's effective mass [kg·m² or kg]."""
    return 1.0 / np.diag(model.mobility)


def resolve_damping(driveline: Driveline, stiffness: np.ndarray, masses: np.ndarray,
                    ratio: float, explicit=None) -> np.ndarray:
    """Return each coupling's viscous damping c_j = 2 zeta_j sqrt(k_j m_j) (MODEL_NOTES §7).

    zeta_j is the coupling's own ``damping_ratio`` where it has one (a preset's
    ``damping.coupling_ratios``), else ``ratio`` times its ``damping_scale``.  Explicit
    coefficients (``explicit[name]``, then the coupling's own) take precedence.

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
            zeta = c.damping_ratio if c.damping_ratio is not None else ratio * c.damping_scale
            result.append(2.0 * zeta * math.sqrt(max(k, 0.0) * m))
    return np.array(result)
