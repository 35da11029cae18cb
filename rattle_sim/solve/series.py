"""The forcing series: the harmonic torque's moments over many fine steps at once.

Over a fine step of length h from grid time t_i the exact engine's state takes the
forced part ``int_0^h exp(A (h - s)) be H(t_i + s) ds = sum_p (A h)^p be mu_p(i)``
(:func:`rattle_sim.solve.modes._series_matrix`), with the moments of the harmonic
torque ``H = sum_k Re q_k``

    ``mu_p(i) = int_0^h ((h - s) / h)^p / p! H(t_i + s) ds``
    ``= Re sum_k q_k(t_i) h phi_(p+1)(i w_k h)``

(``phi_j(z) = int_0^1 exp((1 - s) z) s^(j-1) / (j-1)! ds``, ``w_k = k Omega``).  With H
and H' at the step's end, they are what a mode's series matrix multiplies; none of them
depends on the mode.  Since ``q_k(t_(i0+j)) = q_k(t_i0) exp(i w_k h j)``, each is a
chirp z-transform over the harmonics, sampled at ``count`` steps at once
(:class:`scipy.signal.CZT`): ``O((nh + count) log)`` per moment for ``count`` steps, where
the whole-step matrix's harmonic columns cost ``O(rows nh)`` per step.
"""

import numpy as np
from scipy.signal import CZT

from rattle_sim.model.engine import unpack_excitation
from rattle_sim.solve.modes import SERIES_COLUMNS, SERIES_TERMS

__all__ = ['ForcingSeries', 'moment_weights', 'SERIES_MIN_HARMONICS', 'SERIES_STEPS']

#: Harmonics from which the engine takes the forcing series (fewer: the whole-step
#: matrix's harmonic columns, as cheap and bitwise as before).
SERIES_MIN_HARMONICS = 64

#: Fine steps of one table of moments (it is recomputed when a run leaves it).
SERIES_STEPS = 1024

#: Gauss-Legendre nodes of the moments' weights (exact for the polynomial part, and to
#: rounding for the exponential of a harmonic turning up to a few radians per step).
QUADRATURE_NODES = 64


def moment_weights(theta: np.ndarray, terms: int = SERIES_TERMS) -> np.ndarray:
    """Return ``phi_(p+1)(i theta)`` for every angle and ``p < terms``, shape (len, terms).

    ``phi_(p+1)(i theta) = int_0^1 (1 - s)^p / p! exp(i theta s) ds``, by Gauss-Legendre
    quadrature (no cancellation at small or large angles).

    :param theta: the harmonics' angles over a step ``w_k h`` [rad]
    """
    nodes, weights = np.polynomial.legendre.leggauss(QUADRATURE_NODES)
    s = 0.5 * (nodes + 1.0)
    w = 0.5 * weights
    powers = np.empty((s.size, terms))
    powers[:, 0] = w
    for p in range(1, terms):
        powers[:, p] = powers[:, p - 1] * (1.0 - s) / p
    return np.exp(1j * np.outer(np.asarray(theta, dtype=float), s)) @ powers


class ForcingSeries:
    """The table of the forcing series over a run of fine steps, for one load.

    Row ``j`` of :attr:`values` is ``[mu_0 .. mu_(P-1), H, H', 1]`` of the step from grid
    step ``i0 + j`` to the next (H and H' at its end) [N·m s, N·m, N·m/s]; :attr:`span`
    holds ``[i0, rows valid]`` (no rows: the engine takes the whole-step matrix).

    :param excitation: packed excitation ``[T_M, Omega_p, n, C.., S..]``
    :param h: the fine step [s]
    :param steps: rows of a table
    """

    def __init__(self, excitation: np.ndarray, h: float, steps: int = SERIES_STEPS) -> None:
        _, omega, nh, cosines, sines = unpack_excitation(np.asarray(excitation, dtype=float), 0)
        self.h = float(h)
        self.omega = float(omega)
        self.n_harmonics = int(nh)
        self.enabled = nh >= SERIES_MIN_HARMONICS
        self.steps = int(steps)
        self.values = np.zeros((self.steps if self.enabled else 1, SERIES_COLUMNS))
        self.values[:, SERIES_COLUMNS - 1] = 1.0
        self.span = np.zeros(2, dtype=np.int64)
        if not self.enabled:
            return
        self.amplitudes = np.asarray(cosines) + 1j * np.asarray(sines)
        self.w = omega * np.arange(1, nh + 1)
        theta = self.w * self.h
        rotation = np.exp(1j * theta)
        gains = np.empty((nh, SERIES_TERMS + 2), dtype=complex)
        gains[:, :SERIES_TERMS] = self.h * moment_weights(theta)
        gains[:, SERIES_TERMS] = rotation
        gains[:, SERIES_TERMS + 1] = 1j * self.w * rotation
        self.gains = gains
        self._czt = {}

    def covers(self, first: int, last: int) -> bool:
        """Return True if the table holds the steps from grid step ``first`` to ``last``."""
        i0, count = int(self.span[0]), int(self.span[1])
        return count > 0 and i0 <= first and last <= i0 + count

    def fill(self, first: int, count: int) -> None:
        """Compute the table for ``count`` steps from grid step ``first`` (at most its rows)."""
        count = max(1, min(int(count), self.values.shape[0]))
        transform = self._czt.get(count)
        if transform is None:
            transform = CZT(self.n_harmonics + 1, count, w=np.exp(1j * self.omega * self.h))
            self._czt[count] = transform
        phase = self.w * (first * self.h)
        q = self.amplitudes * (np.cos(phase) + 1j * np.sin(phase))
        x = np.zeros((SERIES_TERMS + 2, self.n_harmonics + 1), dtype=complex)
        x[:, 1:] = (q[:, None] * self.gains).T
        self.values[:count, :SERIES_TERMS + 2] = transform(x, axis=-1).real.T
        self.span[0] = first
        self.span[1] = count
