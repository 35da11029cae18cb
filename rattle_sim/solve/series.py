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
chirp z-transform over the harmonics, sampled at ``count`` steps at once (Bluestein's
convolution by :mod:`scipy.fft`): ``O((nh + count) log)`` per moment for ``count`` steps,
where the whole-step matrix's harmonic columns cost ``O(rows nh)`` per step.
"""

import math

import numpy as np

from rattle_sim.model.engine import unpack_excitation
from rattle_sim.solve.modes import SERIES_COLUMNS, SERIES_TERMS

__all__ = ['ForcingSeries', 'moment_weights', 'SERIES_MIN_HARMONICS', 'SERIES_STEPS']

#: Harmonics from which the engine takes the forcing series (fewer: the whole-step
#: matrix's harmonic columns, as cheap and bitwise as before).
SERIES_MIN_HARMONICS = 64

#: Fewest fine steps of one table of moments (a table takes what its transform's power-of-two
#: length leaves).  While a run uses one table the next is computed ahead, a pair of columns
#: per advance (:meth:`ForcingSeries.prepare`), so that no advance pays for a whole table.
SERIES_STEPS = 2048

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
    holds ``[i0, rows valid]`` (no rows: the engine takes the whole-step matrix).  The
    table that follows it is computed ahead, a few columns per :meth:`prepare`, in a
    second array (the two swap).

    :param excitation: packed excitation ``[T_M, Omega_p, n, C.., S..]``
    :param h: the fine step [s]
    :param steps: fewest rows of a table
    """

    def __init__(self, excitation: np.ndarray, h: float, steps: int = SERIES_STEPS) -> None:
        _, omega, nh, cosines, sines = unpack_excitation(np.asarray(excitation, dtype=float), 0)
        self.h = float(h)
        self.omega = float(omega)
        self.n_harmonics = int(nh)
        self.enabled = nh >= SERIES_MIN_HARMONICS
        # the transform's length: a power of two with room for the steps and 2 nh + 1 lags
        self.size = 1 << int(math.ceil(math.log2(2 * nh + int(steps))))
        self.steps = self.size - 2 * nh
        self.values = np.zeros((self.steps if self.enabled else 1, SERIES_COLUMNS))
        self.values[:, SERIES_COLUMNS - 1] = 1.0
        self.span = np.zeros(2, dtype=np.int64)
        if not self.enabled:
            return
        self.amplitudes = np.asarray(cosines) + 1j * np.asarray(sines)
        self.w = omega * np.arange(1, nh + 1)
        theta = omega * self.h
        rotation = np.exp(1j * self.w * self.h)
        gains = np.empty((nh, SERIES_TERMS + 2), dtype=complex)
        gains[:, :SERIES_TERMS] = self.h * moment_weights(self.w * self.h)
        gains[:, SERIES_TERMS] = rotation
        gains[:, SERIES_TERMS + 1] = 1j * self.w * rotation
        # (each column at unit scale: a pair's smaller part keeps its own rounding)
        self.scales = np.abs(gains).max(axis=0) + 1e-300
        self.gains = gains / self.scales
        # A column's real part Re sum_k a_k z^(k j) (z = exp(i theta)) is the sum over
        # k = -nh .. nh of the Hermitian a_k / 2, conj(a_-k) / 2: two columns go in one
        # complex transform, as its real and imaginary parts.  With k' = k + nh, Bluestein's
        # k' j = (k'^2 + j^2 - (j - k')^2) / 2 makes it a convolution with a chirp.
        import scipy.fft  # here, not at the top: a tenth of a second at every start-up

        k = np.arange(2 * nh + 1, dtype=float)
        self.chirp_in = 0.5 * np.exp(0.5j * theta * k * k)
        m = np.arange(self.size, dtype=float)
        m[m >= self.steps] -= self.size          # the negative lags wrap around
        self.kernel = scipy.fft.fft(np.exp(-0.5j * theta * m * m))
        j = np.arange(self.steps, dtype=float)
        self.chirp_out = np.exp(1j * theta * (0.5 * j * j - nh * j))
        self._ahead = self.values.copy()
        self._ahead_first = -1
        self._ahead_columns = 0
        self._phasors = (None, None)

    def covers(self, first: int, last: int) -> bool:
        """Return True if the table holds the steps from grid step ``first`` to ``last``."""
        i0, count = int(self.span[0]), int(self.span[1])
        return count > 0 and i0 <= first and last <= i0 + count

    def prepare(self, first: int, last: int) -> None:
        """Have the table hold the steps from grid step ``first`` to ``last``; work ahead.

        The next table starts three quarters into this one (so that a run of steps across
        their seam lies in one of them).  Where this table holds the steps, a few columns
        of the next are computed, enough to finish it before the run reaches its start at
        this pace, and the next is taken once the run is in it; where neither holds them,
        the table is computed afresh from ``first``.
        """
        columns = SERIES_TERMS + 2
        if self.covers(first, last):
            start = int(self.span[0]) + (3 * self.steps) // 4
            if self._ahead_first != start:
                self._ahead_first, self._ahead_columns = start, 0
            left = (columns - self._ahead_columns) // 2
            if left > 0:
                calls = max(1, (start - last) // max(last - first, 1))
                count = 2 * (left if first >= start else -(-left // calls))
                self._columns(self._ahead, start, self._ahead_columns, count)
                self._ahead_columns += count
            if first >= start and last <= start + self.steps:
                self._take_ahead()
            return
        start = self._ahead_first
        if start >= 0 and start <= first and last <= start + self.steps:
            self._columns(self._ahead, start, self._ahead_columns, columns - self._ahead_columns)
            self._ahead_columns = columns
            self._take_ahead()
            return
        self.fill(first)

    def _take_ahead(self) -> None:
        """Make the table computed ahead the table."""
        self.values, self._ahead = self._ahead, self.values
        self.span[0], self.span[1] = self._ahead_first, self.steps
        self._ahead_first = -1

    def fill(self, first: int) -> None:
        """Compute the table from grid step ``first`` at once."""
        self._columns(self.values, first, 0, SERIES_TERMS + 2)
        self.span[0] = first
        self.span[1] = self.steps
        self._ahead_first = -1

    def _columns(self, values: np.ndarray, first: int, column: int, count: int) -> None:
        """Set ``count`` columns of a table from column ``column``, its steps from ``first``.

        (``column`` and ``count`` even: the columns go in pairs.)
        """
        if count <= 0:
            return
        cached, q = self._phasors
        if cached != first:
            phase = self.w * (first * self.h)
            q = self.amplitudes * (np.cos(phase) + 1j * np.sin(phase))
            self._phasors = (first, q)
        nh = self.n_harmonics
        pairs = count // 2
        a = q[:, None] * self.gains[:, column:column + count]
        x = np.zeros((pairs, self.size), dtype=complex)
        x[:, nh + 1:2 * nh + 1] = (a[:, 0::2] + 1j * a[:, 1::2]).T
        x[:, nh - 1::-1] = (a[:, 0::2].conj() + 1j * a[:, 1::2].conj()).T
        x[:, :2 * nh + 1] *= self.chirp_in
        import scipy.fft  # loaded by __init__ already

        y = scipy.fft.ifft(scipy.fft.fft(x, axis=-1, overwrite_x=True) * self.kernel, axis=-1,
                           overwrite_x=True)[:, :self.steps] * self.chirp_out
        scales = self.scales[column:column + count]
        values[:, column:column + count:2] = y.real.T * scales[0::2]
        values[:, column + 1:column + count:2] = y.imag.T * scales[1::2]
