"""The relative equation of motion (Eqs. 25-28), written once.

In relative coordinates (see :mod:`rattle_sim.model.driveline`) coupling ``i``
accelerates as::

    ddelta_i = g_E,i T_E + g_D,i - sum_j A_ij f_j

with ``A = P M^-1 P^T`` (the mobility), ``g_E = P M^-1 e_E`` (the engine gain),
``g_D = P M^-1 T_D`` (the drags' acceleration) and ``f`` the coupling forces.
:func:`acceleration` is the one place it is evaluated: the DOPRI5 right-hand side
(:mod:`rattle_sim.solve.rhs`), the exact engine's outputs and events
(:mod:`rattle_sim.solve.exact`, :mod:`rattle_sim.solve.events`), each mode's linear
system and whole-step matrix (:mod:`rattle_sim.solve.modes`, which take its
coefficients by evaluating it on unit inputs) and the static operating point
(:mod:`rattle_sim.model.operating_point`, where ``ddelta = 0``).  A driveline whose
couplings act otherwise changes here.
"""

from rattle_sim.jit import jitable

__all__ = ['acceleration']


@jitable(inline=True)
def acceleration(mobility_row, engine_gain, torque, drag, forces):
    """Return the relative acceleration ddelta_i of one coupling ``i`` [rad/s² or m/s²].

    ``g_E,i T_E + g_D,i - A_i . f``; linear in ``(torque, drag, forces)``: with unit or
    zero inputs it returns the equation's coefficients (a linear map's column).

    :param mobility_row: row ``i`` of A = P M^-1 P^T, shape (n,) [1/(kg·m²) or 1/kg]
    :param engine_gain: g_E,i, entry ``i`` of P M^-1 e_E [1/(kg·m²) or 1/(kg·m)]
    :param torque: the engine torque T_E [N·m]
    :param drag: g_D,i, the drags' acceleration of coupling ``i`` [rad/s² or m/s²]
    :param forces: the coupling forces f, shape (n,) [N·m or N]
    """
    acc = engine_gain * torque + drag
    for j in range(forces.shape[0]):
        acc -= mobility_row[j] * forces[j]
    return acc
