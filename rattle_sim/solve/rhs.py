"""The right-hand side of the smoothed model in relative coordinates (Eqs. 25-28).

``ddelta = -A f(delta, ddelta) + g_E T_E(t) + g_D`` with ``A = P M^-1 P^T``,
``g_E = P M^-1 e_E`` and ``g_D = P M^-1 T_D`` (see
:mod:`rattle_sim.model.driveline`; the equation itself is
:func:`rattle_sim.model.motion.acceleration`).  This is exact: the coupling forces
depend on relative motion only, so the rigid-body mode drops out.

:func:`rhs` is the one right-hand side.  The compiled DOPRI5 engine calls it
(as :func:`rhs_at_phase`, with the engine phase rotated from the step's
start), the scipy reference path calls the same function, and
:func:`evaluate` serves Python callers (sampling, linearisation, tests).  It
reads one contiguous *packed model* built by :func:`pack_model`::

    [n, i_mobility, i_gain, i_drag, i_excitation, i_records,
     A (n*n, row-major), g_E (n), g_D (n),
     excitation [T_M, Omega_p, n_h, C_1..C_nh, S_1..S_nh],
     (kind, i_params) per coupling, the laws' packed parameters]

with ``i_*`` the start index of each section (:func:`unpack_model` takes it apart);
each law's parameters (its damping first) are those of its ``parameters(damping)``
method, read by its force kernel through :func:`rattle_sim.model.laws.coupling_force`.
"""

import math

import numpy as np

from rattle_sim.errors import InputError
from rattle_sim.jit import jitable
from rattle_sim.model.driveline import RelativeModel
from rattle_sim.model.engine import EXCITATION_OMEGA, torque_at_phase
from rattle_sim.model.laws import coupling_force
from rattle_sim.model.motion import acceleration

__all__ = ['evaluate', 'excitation_omega', 'pack_model', 'rhs', 'rhs_at_phase', 'unpack_model']

#: Header slots of a packed model: n and the start index of each section.
PACK_N = 0
PACK_MOBILITY = 1
PACK_GAIN = 2
PACK_DRAG = 3
PACK_EXCITATION = 4
PACK_RECORDS = 5
PACK_HEADER = 6


def pack_model(model: RelativeModel, excitation: np.ndarray,
               drag_accel: np.ndarray) -> np.ndarray:
    """Return the packed model read by :func:`rhs` (see the module docstring).

    :param model: the assembled relative model (matrices, laws, damping)
    :param excitation: packed engine excitation ``[T_M, Omega_p, n, C.., S..]``
    :param drag_accel: g_D = P M^-1 T_D, shape (n,)
    """
    n = model.n
    excitation = np.asarray(excitation, dtype=float).ravel()
    drag_accel = np.asarray(drag_accel, dtype=float).ravel()
    if drag_accel.shape != (n,):
        msg = f'drag_accel needs {n} entries, got {drag_accel.shape}'
        raise InputError(msg)
    i_mobility = PACK_HEADER
    i_gain = i_mobility + n * n
    i_drag = i_gain + n
    i_excitation = i_drag + n
    i_records = i_excitation + len(excitation)
    params = [law.parameters(c) for law, c in zip(model.laws, model.damping)]
    records = np.zeros((n, 2))
    start = i_records + 2 * n
    for j, (law, block) in enumerate(zip(model.laws, params)):
        records[j] = (law.KIND, start)
        start += len(block)
    header = [n, i_mobility, i_gain, i_drag, i_excitation, i_records]
    return np.ascontiguousarray(np.concatenate(
        [np.array(header, dtype=float), np.ravel(model.mobility), model.engine_gain,
         drag_accel, excitation, records.ravel()] + params), dtype=float)


@jitable(inline=True)
def unpack_model(model):
    """Return the sections of a packed model (see the module docstring).

    :param model: packed model (see :func:`pack_model`)
    :return: ``(n, i_mobility, i_gain, i_drag, i_excitation, i_records)``: the number of
        couplings and the start of each section (A row-major, g_E, g_D, the excitation,
        the couplings' (kind, i_params) records)
    """
    return (int(model[PACK_N]), int(model[PACK_MOBILITY]), int(model[PACK_GAIN]),
            int(model[PACK_DRAG]), int(model[PACK_EXCITATION]), int(model[PACK_RECORDS]))


@jitable
def excitation_omega(model):
    """Return the firing angular frequency Omega_p of a packed model [rad/s]."""
    return model[int(model[PACK_EXCITATION]) + EXCITATION_OMEGA]


@jitable
def rhs_at_phase(cos_phase, sin_phase, y, out, forces, model):
    """Evaluate the equations of motion of a packed model at the engine phase Omega_p t.

    :param cos_phase: cos(Omega_p t)
    :param sin_phase: sin(Omega_p t)
    :param y: state [delta (n), rate (n)] [rad or m, rad/s or m/s]
    :param out: the derivative [rate (n), ddelta (n)], written in place
    :param forces: the n coupling forces [N·m or N], written in place
    :param model: packed model (see :func:`pack_model`)
    """
    n, row, gain, drag, i_excitation, rec = unpack_model(model)
    for j in range(n):
        forces[j] = coupling_force(int(model[rec]), y[j], y[n + j], model, int(model[rec + 1]))
        rec += 2
    torque = torque_at_phase(cos_phase, sin_phase, model, i_excitation)
    for i in range(n):
        out[i] = y[n + i]
        out[n + i] = acceleration(model[row:row + n], model[gain + i], torque, model[drag + i],
                                  forces)
        row += n


@jitable
def rhs(t, y, out, forces, model):
    """Evaluate the equations of motion of a packed model at time ``t`` [s].

    :param t: time [s]
    :param y: state [delta (n), rate (n)]
    :param out: the derivative, written in place
    :param forces: the n coupling forces [N·m or N], written in place
    :param model: packed model
    """
    phase = excitation_omega(model) * t
    rhs_at_phase(math.cos(phase), math.sin(phase), y, out, forces, model)


def evaluate(model: np.ndarray, t: float, y: np.ndarray) -> tuple:
    """Return ``(dy/dt, forces)`` of a packed model at ``(t, y)`` (Python callers).

    :param model: packed model
    :param t: time [s]
    :param y: state, shape (2n,)
    :return: the derivative, shape (2n,), and the coupling forces, shape (n,)
    """
    y = np.ascontiguousarray(y, dtype=float)
    out = np.empty_like(y)
    forces = np.empty(y.shape[0] // 2)
    rhs(float(t), y, out, forces, model)
    return out, forces
