"""The state-transition matrix of the exact engine over a span: mode exponentials and jumps.

Between events the driveline is linear time-invariant in its mode
(:mod:`rattle_sim.solve.modes`), so a perturbation ``dx`` of the state is carried by
the mode's exponential ``Phi_m(tau) = expm(A_m tau)``.  At an event the flow
switches from the field ``f-`` of the mode before to ``f+`` of the mode after, on a
guard ``h(x, t) = 0``, possibly with a reset ``x+ = R(x-)`` (a coupling that sticks has
its rate set to zero).  A perturbation reaches the guard earlier or later,
``dt = -h_x dx / (h_x f- + h_t)``, and leaves with the saltation (jump) matrix of
Aizerman and Gantmakher (Mueller's form, with a reset)::

    S = R_x + (f+ - R_x f-) h_x / (h_x f- + h_t)

The guard of each event kind (:data:`rattle_sim.solve.events.EVENT_KINDS`), for
coupling ``j``:

* ``stage``, ``contact``, ``separation``, ``hold``: its deflection reaches a
  breakpoint, ``h_x = e_j`` (so ``h_x f- = delta_j'``); at a ``hold`` the coupling is
  then held there (its rate reset to zero);
* ``stick``, ``reversal``, ``graze``: its slip rate reaches zero,
  ``h_x = e_(n+j)`` (``h_x f-`` is its slip acceleration); at a ``stick`` the rate is
  held at zero from then on;
* ``breakaway``: a stuck coupling's constraint force reaches the edge of its friction
  band, ``h_x = fx_j`` (its row of the force map), ``h_t = fe_j T_E'(t)``.  The force is
  continuous there, so ``f+ = f-`` and the jump is the identity, except where the
  band's edge is a held preload step.

``R_x`` zeroes the rate of every coupling stuck before or after the event: a stuck
coupling's rate is constrained to zero (Karnopp), the reduced dimension of stick.
The same projection applies at the start of the span to the couplings stuck there.
Where one switch at an instant releases further stuck couplings (the engine
re-checks their bands), ``f+`` is the field of the final mode.

The product over a span, ``M = Phi_K S_K ... S_1 Phi_0 P_0``, is the monodromy
matrix when the span is one forcing period; its eigenvalues are the Floquet
multipliers of the periodic orbit.
"""

import math
from typing import Sequence

import numpy as np

from rattle_sim.errors import SimulationError
from rattle_sim.model.engine import unpack_excitation
from rattle_sim.solve import events as ev
from rattle_sim.solve.modes import balance, balanced_expm, ModeMatrices

__all__ = ['balanced_expm', 'engine_torque_and_rate', 'jump_matrix', 'Monodromy']

#: Event kinds whose guard is a deflection reaching a breakpoint.
POSITION_EVENTS = (ev.EV_STAGE, ev.EV_CONTACT, ev.EV_SEPARATION, ev.EV_HOLD)

#: Event kinds whose guard is a slip rate reaching zero.
RATE_EVENTS = (ev.EV_STICK, ev.EV_REVERSAL, ev.EV_GRAZE)

#: Event kinds whose guard is a constraint force leaving its friction band.
BAND_EVENTS = (ev.EV_BREAKAWAY,)


def engine_torque_and_rate(t: float, excitation: np.ndarray) -> tuple:
    """Return the engine torque T_E(t) [N·m] and its rate T_E'(t) [N·m/s].

    ``T_E = T_M + sum_k Re((C_k + i S_k) exp(i k Omega t))`` of a packed excitation
    ``[T_M, Omega, n_h, C_1..C_nh, S_1..S_nh]``.
    """
    mean, omega, nh, c, s = unpack_excitation(excitation, 0)
    torque, rate, omega, c, s = float(mean), 0.0, float(omega), c.tolist(), s.tolist()
    for k in range(nh):  # a few harmonics: scalar arithmetic beats numpy's overhead
        w = (k + 1) * omega
        cos, sin = math.cos(w * t), math.sin(w * t)
        torque += c[k] * cos - s[k] * sin
        rate -= w * (c[k] * sin + s[k] * cos)
    return torque, rate


#: Largest condition number of a mode's eigenvector basis used for its exponentials.
MAX_BASIS_CONDITION = 1e8


def _eigenbasis(a: np.ndarray):
    """Return (eigenvalues, eigenvectors, inverse) of ``a``, or False if ill-conditioned."""
    balanced, scale = balance(a)
    values, vectors = np.linalg.eig(balanced)
    try:
        inverse = np.linalg.inv(vectors)
    except np.linalg.LinAlgError:
        return False
    if not np.all(np.isfinite(inverse)) or \
            np.linalg.norm(vectors, 1) * np.linalg.norm(inverse, 1) > MAX_BASIS_CONDITION:
        return False
    return values, scale[:, None] * vectors, inverse / scale[None, :]


def jump_matrix(kind: int, j: int, before: ModeMatrices, after: ModeMatrices,
                field_before: np.ndarray, field_after: np.ndarray,
                torque_rate: float) -> np.ndarray:
    """Return the saltation matrix of one event (see the module docstring).

    :param kind: event kind (index into :data:`rattle_sim.solve.events.EVENT_KINDS`)
    :param j: the coupling whose guard fired
    :param before: the system of the mode before the event
    :param after: the system of the mode after it (after every switch at that instant)
    :param field_before: x' in the mode before, at the state reaching the guard, shape (2n,)
    :param field_after: x' in the mode after, at the state leaving it, shape (2n,)
    :param torque_rate: T_E'(t) at the event [N·m/s]
    :raises SimulationError: if the flow is tangent to the guard (a grazing event has no
        saltation matrix: the map is not differentiable there)
    """
    n = before.fx.shape[0]
    d = 2 * n
    keep = np.ones(d)
    keep[n:][before.stuck | after.stuck] = 0.0
    normal = np.zeros(d)
    time_rate = 0.0
    if kind in POSITION_EVENTS:
        normal[j] = 1.0
    elif kind in RATE_EVENTS:
        normal[n + j] = 1.0
    elif kind in BAND_EVENTS:
        normal[:] = before.fx[j]
        time_rate = float(before.fe[j]) * torque_rate
    else:
        msg = f'no saltation matrix for an event of kind {ev.EVENT_KINDS[kind]}'
        raise SimulationError(msg)
    crossing = float(normal @ field_before) + time_rate
    jump = field_after - keep * field_before
    if not jump.any():
        return np.diag(keep)
    scale = float(np.abs(normal * field_before).max()) + abs(time_rate)
    if not abs(crossing) > 1e-300 or abs(crossing) <= 1e-14 * scale:
        msg = (f'the flow is tangent to the {ev.EVENT_KINDS[kind]} guard of coupling {j}: '
               'the period map is not differentiable there (a grazing orbit)')
        raise SimulationError(msg)
    return np.diag(keep) + np.outer(jump, normal) / crossing


class Monodromy:
    """The state-transition matrices of an :class:`~rattle_sim.solve.exact.ExactStepper`.

    Built from the stepper's event log over a span from the mode table's systems, with
    each mode's eigenbasis kept by code; the load (engine excitation, drags) is read from
    the stepper at each call.

    :param stepper: the exact engine's stepper (made with ``record_events=True``)
    """

    def __init__(self, stepper) -> None:
        self.stepper = stepper
        self.data = stepper.data
        self._eigen = {}

    def system(self, code: int) -> ModeMatrices:
        """Return the linear system of mode ``code`` (the mode table's, built once)."""
        return self.stepper.table.matrices(code)

    def stuck(self, code: int) -> np.ndarray:
        """Return which couplings stick in mode ``code``, shape (n,), bool."""
        return self.system(code).stuck

    def field(self, code: int, x: np.ndarray, torque: float) -> np.ndarray:
        """Return x' = A x + b0 + B g_D + e T_E of mode ``code`` at state ``x``.

        :param torque: the engine torque T_E at that time [N·m]
        """
        m = self.system(code)
        return m.a @ x + m.b0 + m.bd @ self.stepper.drag_accel + m.be * torque

    def flow(self, code: int, tau: float) -> np.ndarray:
        """Return Phi(tau) = expm(A tau) of mode ``code``, shape (2n, 2n).

        From the mode's eigendecomposition (cached) where A is diagonalizable with a
        well-conditioned basis, else (a mesh in its backlash: a free coordinate, a Jordan
        block) from a balanced scaling-and-squaring exponential.
        """
        a = self.system(code).a
        if tau <= 0.0:
            return np.eye(a.shape[0])
        basis = self._eigen.get(int(code))
        if basis is None:
            basis = self._eigen[int(code)] = _eigenbasis(a)
        if basis is False:
            return balanced_expm(a * tau)
        values, vectors, inverse = basis
        return ((vectors * np.exp(values * tau)) @ inverse).real

    def propagate(self, code: int, x0: np.ndarray, t0: float, tau: float) -> np.ndarray:
        """Return the state after ``tau`` [s] in mode ``code`` from ``x0`` at ``t0`` (exactly).

        The affine system with its harmonic forcing as one augmented linear system
        ``z = [x, 1, cos k Omega t, sin k Omega t]``, one exponential.
        """
        m = self.system(code)
        mean, omega, nh, cosines, sines = unpack_excitation(self.stepper.excitation, 0)
        d = m.a.shape[0]
        size = d + 1 + 2 * nh
        big = np.zeros((size, size))
        big[:d, :d] = m.a
        big[:d, d] = m.b0 + m.bd @ self.stepper.drag_accel + m.be * mean
        z0 = np.zeros(size)
        z0[:d] = x0
        z0[d] = 1.0
        for k in range(nh):
            w = (k + 1) * omega
            u, v = d + 1 + k, d + 1 + nh + k
            big[:d, u] = m.be * cosines[k]
            big[:d, v] = -m.be * sines[k]
            big[u, v] = -w
            big[v, u] = w
            z0[u], z0[v] = math.cos(w * t0), math.sin(w * t0)
        return (balanced_expm(big * tau) @ z0)[:d]

    def jump(self, row: np.ndarray, x_before: np.ndarray = None) -> np.ndarray:
        """Return the saltation matrix of one event-log row (time, kind, coupling, codes, state).

        :param row: a row of :meth:`ExactStepper.event_log`
        :param x_before: the state reaching the guard, where it differs from the logged
            state after the switch by more than rounding (a ``hold`` resets a finite rate)
        """
        t, kind, j, before, after = float(row[0]), int(row[1]), int(row[2]), int(row[3]), \
            int(row[4])
        x_after = np.asarray(row[5:], dtype=float)
        x_before = x_after if x_before is None else x_before
        torque, torque_rate = engine_torque_and_rate(t, self.stepper.excitation)
        return jump_matrix(kind, j, self.system(before), self.system(after),
                           self.field(before, x_before, torque),
                           self.field(after, x_after, torque), torque_rate)

    def matrix(self, t0: float, t1: float, start_code: int, x0: np.ndarray,
               events: Sequence[np.ndarray]) -> np.ndarray:
        """Return the state-transition matrix from ``t0`` to ``t1`` [s].

        :param t0: start of the span [s]
        :param t1: its end [s]
        :param start_code: the mode at ``t0`` (after the configuration was settled)
        :param x0: the state at ``t0``, shape (2n,)
        :param events: the event-log rows inside the span, in order
        """
        n = self.data.n
        keep = np.ones(2 * n)
        keep[n:][self.stuck(start_code)] = 0.0
        total = np.diag(keep)
        t, code, x = float(t0), int(start_code), np.asarray(x0, dtype=float)
        for row in events:
            t_event, kind = float(row[0]), int(row[1])
            x_before = None
            if kind == ev.EV_HOLD:  # the hold resets a finite (small) rate: recover it
                x_before = self.propagate(code, x, t, t_event - t)
            total = self.jump(row, x_before) @ (self.flow(code, t_event - t) @ total)
            t, code, x = t_event, int(row[4]), np.asarray(row[5:], dtype=float)
        return self.flow(code, float(t1) - t) @ total
