"""Modes of the piecewise-linear driveline: their exact LTI systems and cached exponentials.

In the non-smooth limit sigma -> infinity every coupling law is piecewise linear
(:meth:`rattle_sim.model.laws.base.PiecewiseLinear`).  A *mode* fixes, for every
coupling, the piece its deflection lies in and, for a coupling with Coulomb
friction (a clutch damper, the DMF spring), whether it slips forward, slips
back or sticks.  Within a mode the relative equations
``ddelta = -A f + g_E T_E(t) + g_D`` are exactly linear::

    x' = A_m x + b_m + B_m g_D + e_m T_E(t),       x = [delta, rate]

with the friction force ``+-½H`` of a slipping coupling in ``b_m``.  A sticking
coupling (Karnopp) has its rate held at zero; its force is the constraint
force lambda that keeps its acceleration zero, linear in x, g_D and T_E too.
The same rows give each coupling's force (lambda for a stuck one) and the
accelerations, exactly, at any state.

The forcing is split off so that a change of load (throttle, speed, torque
profile) never rebuilds a mode's exponentials:

    x(t0 + tau) = Phi(tau) w0 + Psi(tau) c_m + p_m(t0 + tau),    w0 = x(t0) - p_m(t0)

where ``Phi = expm(A_m tau)``, ``Psi = int_0^tau expm(A_m s) ds`` (one balanced
``scipy.linalg.expm`` of ``[[A, I], [0, 0]]`` at the fine step's fraction; a coarse
step's is its power), ``c_m = b_m + B_m g_D + e_m T_M``
and ``p_m(t) = sum_k Re(P_k exp(i k Omega t) X_k)`` is the mode's periodic
response to the harmonics ``P_k = C_k + i S_k`` with ``X_k = (i k Omega - A_m)^-1 e_m``.
``Phi`` and ``Psi`` are cached per mode on first visit at ``G + 1`` points of
each step length (the step and its fractions ``j/G``, used to land events and
finish a step); the load-dependent ``c_m``, ``Psi c_m`` and ``X_k`` are refreshed by
:func:`refresh_load` whenever the load changes.  The Taylor coefficients of the guard
rows, ``R A_m^k / (k + 1)!`` with ``R`` the state's rows and then ``F_x``'s (the forces),
are kept for the guards' polynomials (``gpw``, :mod:`rattle_sim.solve.events`).

The matrices the kernels multiply per step or per event are stored column-major
with each column padded to a multiple of 4 rows, for the explicit SIMD products of
:mod:`rattle_sim.solve.simd`: the whole-step matrix ``ft``, each cached fraction's
``[Phi | Psi c]`` (``flow``), ``[A | c]`` (``ac``) and the harmonic responses
``[Re X_1 .. Re X_nh, -Im X_1 .. -Im X_nh]`` (``resp``), so that ``p_m = resp [Re q, Im q]``,
and each guard row's Taylor coefficients (``gpw``, one column per state entry).

For a state-transition matrix over a period (shooting, Floquet), :class:`ModeTable`
keeps each mode's ``A_m``, its input and output rows and its exponentials
accessible by mode code (:meth:`ModeTable.matrices`).
"""

from dataclasses import dataclass
import math
import time
from typing import NamedTuple

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dgebal

from rattle_sim.errors import InputError, ParameterError, SimulationError
from rattle_sim.jit import njit
from rattle_sim.model.engine import unpack_excitation
from rattle_sim.model.motion import acceleration
from rattle_sim.solve.simd import aligned_zeros, padded_rows

__all__ = ['balance', 'balanced_expm', 'cache_fractions', 'Couplings', 'decode',
           'describe_mode', 'encode', 'GRID', 'guard_taylor_rows', 'matrix_powers', 'ModeArrays',
           'ModeMatrices', 'ModeTable', 'PiecewiseData', 'refresh_load', 'SLIP_NEG', 'SLIP_POS',
           'SERIES_COLUMNS', 'SERIES_TERMS', 'STATE_NAMES', 'STICK', 'TAYLOR_ROWS',
           'taylor_terms']

#: Friction states of a coupling with Coulomb friction (and a coupling's code digit).
SLIP_POS = 0
SLIP_NEG = 1
STICK = 2

#: Names of the friction states.
STATE_NAMES = ('slip+', 'slip-', 'stick')

#: Fractions of a step at which exponentials are cached: tau = j h / GRID, j = 0..GRID.
GRID = 16

#: Most Taylor terms a guard polynomial or a flow remainder may need.
MAX_TAYLOR = 40

#: Rows of a guard row's Taylor table (:func:`guard_taylor_rows`): MAX_TAYLOR, padded.
TAYLOR_ROWS = padded_rows(MAX_TAYLOR)

#: Most Taylor terms between two cached fractions of a step.
MAX_REMAINDER = 16

#: Truncation of a Taylor series, relative to its largest term: the unit roundoff of
#: float64, below which a term no longer changes the sum.
TAYLOR_TOLERANCE = 2.0 ** -53

#: Largest number of mode codes (the product of pieces and friction states per coupling).
MAX_CODES = 1 << 24

#: Terms of the forcing series of a whole fine step (the moments of its harmonic torque,
#: see :func:`_series_matrix`): a mode whose exponential series needs more falls back on the
#: harmonic columns of its whole-step matrix.
SERIES_TERMS = 14

#: Columns of a series matrix after the state's: the moments, H and H' at the step's end, 1.
SERIES_COLUMNS = SERIES_TERMS + 3

#: Mode slots a new table has room for (it doubles on demand): a quiet cell visits 2 to 5
#: modes, a rattling one up to 13 (a table that grows copies every array).
INITIAL_CAPACITY = 16


def taylor_terms(rho: float) -> int:
    """Return the degree K at which the exponential series in ``rho`` may stop.

    The first neglected term ``rho^(K+1) / (K+1)!`` is below :data:`TAYLOR_TOLERANCE`
    times the series' largest term.

    :param rho: norm (or spectral radius) of the matrix times the time span
    :raises SimulationError: if more than :data:`MAX_TAYLOR` terms would be needed
    """
    degree = _taylor_degree(float(rho))
    if degree < 0:
        msg = (f'a time span of {rho:.3g} natural periods/(2 pi) needs more than '
               f'{MAX_TAYLOR} Taylor terms; raise the sample rate')
        raise SimulationError(msg)
    return degree


@njit
def _taylor_degree(rho):
    """Return :func:`taylor_terms` of ``rho``, or -1 beyond :data:`MAX_TAYLOR`."""
    term, largest = 1.0, 1.0
    for k in range(1, MAX_TAYLOR + 2):
        term *= rho / k
        largest = max(largest, term)
        if term <= TAYLOR_TOLERANCE * largest and k > 2:
            return k - 1
    return -1


class Couplings(NamedTuple):
    """The couplings' piecewise-linear structure as the kernels read it.

    The arrays of :class:`PiecewiseData` of the same names (see there for their shapes
    and units), without the names: :meth:`PiecewiseData.arrays`.
    """

    mobility: np.ndarray
    engine_gain: np.ndarray
    damping: np.ndarray
    n_breakpoints: np.ndarray
    breakpoints: np.ndarray
    stiffness: np.ndarray
    offset: np.ndarray
    friction: np.ndarray
    gated: np.ndarray
    has_state: np.ndarray
    stride: np.ndarray
    state_index: np.ndarray


@dataclass(frozen=True)
class PiecewiseData:
    """The piecewise-linear structure of every coupling, packed for the compiled kernels.

    Coupling ``j`` has ``n_breakpoints[j]`` breakpoints ``breakpoints[j, :]``
    (padded with +inf) and, per piece ``p``, the elastic line
    ``stiffness[j, p] delta + offset[j, p]``, the Coulomb friction level
    ``friction[j, p]`` (½H) and ``gated[j, p]`` (1 where the viscous damping acts).

    :param mobility: A = P M^-1 P^T, shape (n, n)
    :param engine_gain: g_E, shape (n,)
    :param damping: viscous damping per coupling [N·m·s/rad or N·s/m], shape (n,)
    :param n_breakpoints: breakpoints per coupling, shape (n,)
    :param breakpoints: shape (n, B) [rad or m]
    :param stiffness: shape (n, B + 1) [N·m/rad or N/m]
    :param offset: shape (n, B + 1) [N·m or N]
    :param friction: shape (n, B + 1) [N·m or N]
    :param gated: shape (n, B + 1), 1.0 or 0.0
    :param has_state: 1 for a coupling with a stick/slip state (friction somewhere, or a
        force step that points back from both sides), else 0, shape (n,)
    :param stride: mixed-radix weight of each coupling's digit in a mode code, shape (n,)
    :param state_index: each coupling's index among those with a stick/slip state, or -1
    :param names: coupling names
    :param kinds: per coupling ``'mesh'`` (pieces are coast, gap, drive) or ``'stage'``
    """

    mobility: np.ndarray
    engine_gain: np.ndarray
    damping: np.ndarray
    n_breakpoints: np.ndarray
    breakpoints: np.ndarray
    stiffness: np.ndarray
    offset: np.ndarray
    friction: np.ndarray
    gated: np.ndarray
    has_state: np.ndarray
    stride: np.ndarray
    state_index: np.ndarray
    names: tuple
    kinds: tuple

    @classmethod
    def from_model(cls, model) -> 'PiecewiseData':
        """Return the packed structure of a :class:`~rattle_sim.model.driveline.RelativeModel`."""
        structures = [law.pieces() for law in model.laws]
        n = len(structures)
        width = max(1, max(s.n_pieces for s in structures))
        nbp = np.array([s.n_pieces - 1 for s in structures], dtype=np.int64)
        bp = np.full((n, max(1, width - 1)), np.inf)
        k, o, f, g = (np.zeros((n, width)) for _ in range(4))
        has_state = np.zeros(n, dtype=np.int64)
        for j, s in enumerate(structures):
            m = s.n_pieces
            bp[j, :m - 1] = s.breakpoints
            k[j, :m], o[j, :m], f[j, :m] = s.stiffness, s.offset, s.friction
            g[j, :m] = [1.0 if x else 0.0 for x in s.gated]
            jumps_up = any(s.stiffness[p + 1] * b + s.offset[p + 1] > s.stiffness[p] * b
                           + s.offset[p] for p, b in enumerate(s.breakpoints))
            has_state[j] = 1 if any(x > 0.0 for x in s.friction) or jumps_up else 0
        radix = [int(nbp[j] + 1) * (3 if has_state[j] else 1) for j in range(n)]
        total = int(np.prod(radix, dtype=object))
        if total > MAX_CODES:
            raise ParameterError('couplings', [c.name for c in model.driveline.couplings],
                                 f'{total} piecewise-linear modes are too many for the exact '
                                 'engine; use --engine dopri5')
        stride = np.ones(n, dtype=np.int64)
        for j in range(1, n):
            stride[j] = stride[j - 1] * radix[j - 1]
        kinds = tuple('mesh' if law.translational and s.n_pieces == 3 else 'stage'
                      for law, s in zip(model.laws, structures))
        state_index = np.cumsum(has_state) - 1
        state_index[has_state == 0] = -1
        return cls(np.ascontiguousarray(model.mobility, dtype=float),
                   np.ascontiguousarray(model.engine_gain, dtype=float),
                   np.ascontiguousarray(model.damping, dtype=float), nbp, bp, k, o, f, g,
                   has_state, stride, state_index.astype(np.int64),
                   tuple(model.driveline.coupling_names), kinds)

    @property
    def n(self) -> int:
        """Return the number of couplings."""
        return len(self.names)

    def arrays(self) -> Couplings:
        """Return the arrays the kernels read (:class:`Couplings`)."""
        return Couplings(*(getattr(self, name) for name in Couplings._fields))

    @property
    def n_codes(self) -> int:
        """Return the number of mode codes."""
        last = self.n - 1
        return int(self.stride[last] * (self.n_breakpoints[last] + 1)
                   * (3 if self.has_state[last] else 1))

    def piece_of(self, j: int, delta: float) -> int:
        """Return the piece of coupling ``j`` holding ``delta`` (a breakpoint: the one above)."""
        return int(np.searchsorted(self.breakpoints[j, :self.n_breakpoints[j]], delta,
                                   side='right'))


def step_rows(data: PiecewiseData) -> int:
    """Return the rows of a whole-step matrix: state, guard rows, accelerations, forces."""
    return 2 * data.n + 3 * int(np.sum(data.has_state)) + 2 * data.n


def state_stride(n: int) -> int:
    """Return the padded rows of a state column (2n rounded up to a multiple of 4)."""
    return padded_rows(2 * n)


@njit
def count_states(state_index) -> int:
    """Return how many couplings have a stick/slip state."""
    count = 0
    for i in range(state_index.shape[0]):
        if state_index[i] >= 0:
            count += 1
    return count


def encode(data: PiecewiseData, pieces, states) -> int:
    """Return the mode code of per-coupling pieces and friction states.

    A stuck coupling's piece does not enter the code: its force is the constraint force.
    """
    code = 0
    for j in range(data.n):
        if data.has_state[j]:
            digit = (0 if states[j] == STICK else int(pieces[j])) * 3 + int(states[j])
        else:
            digit = int(pieces[j])
        code += digit * int(data.stride[j])
    return code


def decode(data: PiecewiseData, code: int) -> tuple:
    """Return the pieces and friction states that a mode's code stands for (see encode)."""
    pieces = np.zeros(data.n, dtype=np.int64)
    states = np.zeros(data.n, dtype=np.int64)
    for j in range(data.n - 1, -1, -1):
        digit, code = divmod(code, int(data.stride[j]))
        if data.has_state[j]:
            pieces[j], states[j] = divmod(digit, 3)
        else:
            pieces[j] = digit
    return pieces, states


def describe_mode(data: PiecewiseData, code: int) -> str:
    """Return a readable name of a mode, e.g. ``clutch_damper piece 4/5 stick, ...``."""
    pieces, states = decode(data, code)
    parts = []
    for j, name in enumerate(data.names):
        m = int(data.n_breakpoints[j]) + 1
        if data.kinds[j] == 'mesh':
            where = ('coast contact', 'gap', 'drive contact')[pieces[j]]
        elif m == 1:
            where = 'linear'
        else:
            where = f'piece {pieces[j] + 1}/{m}'
        if data.has_state[j]:
            where = STATE_NAMES[states[j]] if states[j] == STICK else \
                f'{where} {STATE_NAMES[states[j]]}'
        parts.append(f'{name} {where}')
    return ', '.join(parts)


@dataclass(frozen=True)
class ModeMatrices:
    """The exact linear system of one mode (see the module docstring).

    ``x' = a x + b0 + bd g_D + be T_E``; coupling forces (the constraint force
    for a stuck coupling) ``f = fx x + fb0 + fbd g_D + fe T_E``.

    :param a: shape (2n, 2n)
    :param b0: shape (2n,)
    :param bd: shape (2n, n)
    :param be: shape (2n,)
    :param fx: shape (n, 2n)
    :param fb0: shape (n,)
    :param fbd: shape (n, n)
    :param fe: shape (n,)
    :param stuck: shape (n,), True for a sticking coupling
    """

    a: np.ndarray
    b0: np.ndarray
    bd: np.ndarray
    be: np.ndarray
    fx: np.ndarray
    fb0: np.ndarray
    fbd: np.ndarray
    fe: np.ndarray
    stuck: np.ndarray


def mode_matrices(data: PiecewiseData, pieces, states) -> ModeMatrices:
    """Return the exact linear system of the mode with ``pieces`` and ``states``."""
    n = data.n
    d = 2 * n
    m = ModeMatrices(np.zeros((d, d)), np.zeros(d), np.zeros((d, n)), np.zeros(d),
                     np.zeros((n, d)), np.zeros(n), np.zeros((n, n)), np.zeros(n),
                     np.zeros(n, dtype=np.bool_))
    mode_system(data.mobility, data.engine_gain, data.damping, data.stiffness, data.offset,
                data.friction, data.gated, data.has_state,
                np.ascontiguousarray(pieces, dtype=np.int64),
                np.ascontiguousarray(states, dtype=np.int64), m.a, m.b0, m.bd, m.be, m.fx,
                m.fb0, m.fbd, m.fe, m.stuck)
    return m


@njit
def mode_system(mobility, engine_gain, damping, stiffness, offset, friction, gated, has_state,
                pieces, states, a, b0, bd, be, fx, fb0, fbd, fe, stuck):
    """Set a mode's system (the fields of :class:`ModeMatrices`, zeroed on entry).

    A free coupling's force is its piece's elastic line, its gated damping and, slipping,
    the friction ``+-½H`` of its piece.  The stuck couplings' forces are the constraint
    forces ``lambda_S = A_SS^-1 (g_E,S T_E + g_D,S - A_SF f_F)`` that keep their
    accelerations zero.  The accelerations are ``g_E T_E + g_D - A f`` (zero for the stuck),
    their coefficients :func:`rattle_sim.model.motion.acceleration` at unit inputs.
    """
    n = mobility.shape[0]
    for j in range(n):
        stuck[j] = has_state[j] != 0 and states[j] == STICK
    n_stuck = 0
    for j in range(n):
        if stuck[j]:
            n_stuck += 1
            continue
        p = pieces[j]
        fx[j, j] = stiffness[j, p]
        fx[j, n + j] = damping[j] * gated[j, p]
        sign = 0.0
        if has_state[j]:
            sign = 1.0 if states[j] == SLIP_POS else -1.0
        fb0[j] = offset[j, p] + sign * friction[j, p]
    if n_stuck:
        held = np.zeros(n_stuck, dtype=np.int64)
        k = 0
        for j in range(n):
            if stuck[j]:
                held[k] = j
                k += 1
        block = np.empty((n_stuck, n_stuck))
        for r in range(n_stuck):
            for c in range(n_stuck):
                block[r, c] = mobility[held[r], held[c]]
        inverse = np.linalg.inv(block)
        for r in range(n_stuck):
            i = held[r]
            for c in range(n_stuck):
                fbd[i, held[c]] = inverse[r, c]
                fe[i] += inverse[r, c] * engine_gain[held[c]]
            # lambda_i = -sum over free f of (A_SS^-1 A_SF)[i, f] (fx[f] x + fb0[f])
            for f in range(n):
                if stuck[f]:
                    continue
                coupling = 0.0
                for c in range(n_stuck):
                    coupling += inverse[r, c] * mobility[held[c], f]
                fb0[i] -= coupling * fb0[f]
                for col in range(2 * n):
                    fx[i, col] -= coupling * fx[f, col]
    # the accelerations' coefficients: the equation of motion at unit inputs
    for i in range(n):
        if stuck[i]:
            continue
        a[i, n + i] = 1.0
        row, gain = mobility[i], engine_gain[i]
        b0[n + i] = acceleration(row, gain, 0.0, 0.0, fb0)
        be[n + i] = acceleration(row, gain, 1.0, 0.0, fe)
        for col in range(2 * n):
            a[n + i, col] = acceleration(row, gain, 0.0, 0.0, fx[:, col])
        for col in range(n):
            bd[n + i, col] = acceleration(row, gain, 0.0, 1.0 if col == i else 0.0, fbd[:, col])


def balance(a: np.ndarray) -> tuple:
    """Return ``(D^-1 a D, d)``: the diagonal balancing of a square matrix, ``D = diag(d)``.

    LAPACK's ``dgebal`` without permutation (what ``scipy.linalg.matrix_balance(a,
    permute=False, separate=True)`` computes, without its Python overhead): the rows mix
    rad and m units, and powers of 2 in ``d`` even their norms out exactly.

    :raises ValueError: if ``a`` has entries that are not finite
    """
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise InputError('array must not contain infs or NaNs')
    balanced, _, _, scale, _ = dgebal(a, scale=1, permute=0)
    return balanced, scale


def balanced_expm(m: np.ndarray) -> np.ndarray:
    """Return expm(m) computed on its diagonally balanced form (mixed rad/m units)."""
    balanced, scale = balance(m)
    e = scipy.linalg.expm(balanced)
    return (scale[:, None] * e) / scale[None, :]


@njit
def matrix_powers(a, out):
    """Set ``out[k] = a^k`` for k = 0 .. len(out) - 1, each the one before times ``a``.

    :param a: a square matrix, shape (d, d)
    :param out: the powers, shape (K, d, d), C-contiguous
    """
    out[0] = np.eye(a.shape[0])
    for k in range(out.shape[0] - 1):
        out[k + 1] = np.dot(out[k], a)


@njit
def guard_taylor_rows(a, fx, out):
    """Set ``out[r, i, k] = (R a^k)[r, i] / (k + 1)!`` for k < MAX_TAYLOR, ``R = [I; fx]``.

    Column ``i`` of row ``r`` holds the Taylor coefficients 1 .. MAX_TAYLOR of that guard
    row's response to the state's rate entry ``i`` (see :func:`rattle_sim.solve.events.
    guard_polynomial`); the padding stays zero.  The rows go on together, ``R a^(k+1) =
    (R a^k) a``: one product per term.

    :param a: the mode's A, shape (d, d)
    :param fx: its force rows, shape (n, d)
    :param out: the table, shape (d + n, d, K) with K >= MAX_TAYLOR
    """
    d = a.shape[0]
    rows = np.zeros((d + fx.shape[0], d))
    for r in range(d):
        rows[r, r] = 1.0
    rows[d:] = fx
    out[:] = 0.0
    inverse_factorial = 1.0
    for k in range(MAX_TAYLOR):
        inverse_factorial /= k + 1
        for r in range(rows.shape[0]):
            for i in range(d):
                out[r, i, k] = rows[r, i] * inverse_factorial
        rows = np.dot(rows, a)


@njit
def cache_fractions(step, frozen, flow, psi):
    """Store Phi and Psi of a mode at the fractions j / GRID of a step, j = 0 .. GRID.

    The powers ``step^j = expm(block j h / GRID) = [[Phi, Psi], [0, I]]`` of ``block = [[A,
    I], [0, 0]]``; the rows of the frozen coordinates are those of the identity (Phi) and zero
    (Psi).

    :param step: ``expm(block h / GRID)``, shape (2d, 2d)
    :param frozen: the coordinates that stay put, shape (d,), bool
    :param flow: the mode's ``ModeTable.flow`` of the level, shape (GRID + 1, d + 1, dp):
        Phi transposed goes to its first d rows and columns
    :param psi: the mode's ``ModeTable.psi`` of the level, shape (GRID + 1, d, d)
    """
    d = psi.shape[1]
    powers = np.empty((psi.shape[0], 2 * d, 2 * d))
    matrix_powers(step, powers)
    for j in range(psi.shape[0]):
        for r in range(d):
            for c in range(d):
                if frozen[r]:
                    flow[j, c, r] = 1.0 if c == r else 0.0
                    psi[j, r, c] = 0.0
                else:
                    flow[j, c, r] = powers[j, r, c]
                    psi[j, r, c] = powers[j, r, d + c]


def _balanced_norm(a: np.ndarray) -> float:
    return float(np.linalg.norm(balance(a)[0], 1))


class ModeArrays(NamedTuple):
    """A mode table's arrays as the kernels read them, by mode slot (see :class:`ModeTable`).

    With ``d = 2n``, ``L`` step levels, ``C`` slots, ``nh`` the room for harmonics and
    ``dp`` (``rp``) the padded rows of a state column (of a whole-step matrix column).
    """

    #: the slot of each mode code, -1 before its first visit, shape (n_codes,), int
    lookup: np.ndarray
    #: the mode's system (:class:`ModeMatrices`): A, shape (C, d, d), then b0, bd, be
    a: np.ndarray
    b0: np.ndarray
    bd: np.ndarray
    be: np.ndarray
    #: its force rows: fx, shape (C, n, d), then fb0, fbd, fe
    fx: np.ndarray
    fb0: np.ndarray
    fbd: np.ndarray
    fe: np.ndarray
    #: the load's constant terms ``c = b0 + bd g_D + be T_M`` (C, d) and of the forces (C, n)
    c: np.ndarray
    f0: np.ndarray
    #: the harmonic responses X_k, real and imaginary parts, shape (C, nh, d)
    xr: np.ndarray
    xi: np.ndarray
    #: their forces ``fx X_k + fe``, shape (C, nh, n)
    fxr: np.ndarray
    fxi: np.ndarray
    #: Taylor terms of a guard polynomial over a step of each level, shape (L, C), int
    kloc: np.ndarray
    #: Taylor terms of a flow's remainder between cached fractions, shape (L, C), int
    krem: np.ndarray
    #: 1 for a stuck coupling, shape (C, n), int
    stuck: np.ndarray
    #: the visits of each mode, shape (C,), int
    visits: np.ndarray
    #: Psi at the cached fractions of each level's step, shape (L, C, GRID + 1, d, d)
    psi: np.ndarray
    #: each guard row's Taylor table, shape (C, d + n, d, TAYLOR_ROWS)
    gpw: np.ndarray
    #: the whole-step matrices, transposed, shape (L, C, d + 2 nh + 1, rp)
    ft: np.ndarray
    #: ``[Phi | Psi c]`` transposed at the cached fractions, shape (L, C, GRID + 1, d + 1, dp)
    flow: np.ndarray
    #: ``[A | c]`` transposed, shape (C, d + 1, dp)
    ac: np.ndarray
    #: the harmonic responses ``[Re X_k, -Im X_k]`` transposed, shape (C, 2 nh, dp)
    resp: np.ndarray
    #: the fine step's series matrices, transposed, shape (C, d + SERIES_COLUMNS, rp)
    #: (see :func:`_series_matrix`)
    gt: np.ndarray
    #: 1 where a mode's series matrix is exact (its series needs at most SERIES_TERMS
    #: terms), shape (C,), int
    gok: np.ndarray


#: The arrays of a mode table sized by its room for harmonics.
HARMONIC_ARRAYS = ('xr', 'xi', 'fxr', 'fxi', 'ft', 'resp')


class ModeTable:
    """The modes visited so far, with their cached matrices, packed for the kernels.

    Its arrays (:class:`ModeArrays`, each an attribute of the same name) are indexed by a
    mode's slot (in order of first visit); ``lookup[code]`` is the slot of a mode code,
    or -1 before its first visit and, after a change of load, until its next use
    (:meth:`refresh`).  ``steps[l]`` is the step length of level ``l`` (0:
    the fine step that samples the output, 1: the coarse step used where no output is
    recorded).

    :param data: the piecewise structure
    :param steps: the step length of each level [s]
    :param max_harmonics: room for this many engine harmonics (grows on demand)
    """

    def __init__(self, data: PiecewiseData, steps, max_harmonics: int = 8) -> None:
        self.data = data
        self.steps = np.asarray(steps, dtype=float)
        self.lookup = np.full(data.n_codes, -1, dtype=np.int64)
        self.codes = []
        self._systems = {}
        #: ``{code: slot}`` of every mode built (``lookup`` links those of the current load).
        self._slots = {}
        #: Modes brought up to a new load (see :meth:`refresh`).
        self.refreshes = 0
        #: ``{slot: (Omega_p, n_h)}``: the tone whose harmonic responses a slot holds.
        self._tones = {}
        self._arrays = None
        self.build_s = 0.0
        self.n_harmonics_capacity = max(1, int(max_harmonics))
        self.capacity = 0
        self._allocate(INITIAL_CAPACITY)

    # Storage -------------------------------------------------------------------------------

    def shapes(self, capacity: int) -> dict:
        """Return ``{name: (shape, dtype)}`` of the arrays but ``lookup``, ``capacity`` slots."""
        n = self.data.n
        d = 2 * n
        levels = len(self.steps)
        nh = self.n_harmonics_capacity
        dp = state_stride(n)
        rp = padded_rows(step_rows(self.data))
        shapes = {
            'a': (capacity, d, d), 'b0': (capacity, d), 'bd': (capacity, d, n),
            'be': (capacity, d), 'fx': (capacity, n, d), 'fb0': (capacity, n),
            'fbd': (capacity, n, n), 'fe': (capacity, n), 'c': (capacity, d),
            'f0': (capacity, n), 'xr': (capacity, nh, d), 'xi': (capacity, nh, d),
            'fxr': (capacity, nh, n), 'fxi': (capacity, nh, n),
            'psi': (levels, capacity, GRID + 1, d, d),
            'gpw': (capacity, d + n, d, TAYLOR_ROWS),
            'ft': (levels, capacity, d + 2 * nh + 1, rp),
            'flow': (levels, capacity, GRID + 1, d + 1, dp), 'ac': (capacity, d + 1, dp),
            'resp': (capacity, 2 * nh, dp),
            'gt': (capacity, d + SERIES_COLUMNS, rp)}
        shapes = {name: (shape, float) for name, shape in shapes.items()}
        shapes.update({'kloc': ((levels, capacity), int), 'krem': ((levels, capacity), int),
                       'stuck': ((capacity, n), int), 'visits': ((capacity,), int),
                       'gok': ((capacity,), int)})
        return shapes

    def _allocate(self, capacity: int, names=None) -> None:
        """Give the arrays ``names`` (default: all) room for ``capacity`` slots, keeping them."""
        for name, (shape, dtype) in self.shapes(capacity).items():
            if names is not None and name not in names:
                continue
            array = aligned_zeros(shape) if dtype is float else np.zeros(shape, dtype=np.int64)
            old = getattr(self, name, None)
            if old is not None and names is None:
                array[tuple(slice(0, size) for size in old.shape)] = old
            setattr(self, name, array)
        self.capacity = capacity
        self._arrays = None
        if names is not None:  # the harmonic arrays start afresh
            self._tones = {}

    def ensure_harmonics(self, n_harmonics: int) -> bool:
        """Make room for ``n_harmonics`` harmonic responses; return True if arrays moved.

        The harmonic arrays start afresh (:meth:`refresh` fills them for the new load).
        """
        if n_harmonics <= self.n_harmonics_capacity:
            return False
        self.n_harmonics_capacity = max(n_harmonics, 2 * self.n_harmonics_capacity)
        self._allocate(self.capacity, HARMONIC_ARRAYS)
        return True

    def arrays(self) -> ModeArrays:
        """Return the table's arrays as the kernels take them (:class:`ModeArrays`)."""
        if self._arrays is None:
            self._arrays = ModeArrays(*(getattr(self, name) for name in ModeArrays._fields))
        return self._arrays

    # Modes ---------------------------------------------------------------------------------

    @property
    def size(self) -> int:
        """Return the number of modes built."""
        return len(self.codes)

    def add(self, code: int, excitation: np.ndarray, drag_accel: np.ndarray) -> int:
        """Build the mode ``code`` (on its first visit) and return its slot.

        :param code: the mode code
        :param excitation: the current packed excitation (for its load-dependent parts)
        :param drag_accel: the current g_D
        :raises SimulationError: if its exponential is not finite (naming the mode)
        """
        if self.lookup[code] >= 0:
            return int(self.lookup[code])
        if code in self._slots:  # built under an earlier load: its load parts only
            return self._relink(code, excitation, drag_accel)
        start = time.perf_counter()
        slot = len(self.codes)
        if slot == self.capacity:
            self._allocate(2 * self.capacity)
        m = self.matrices(code)
        n = self.data.n
        d = 2 * n
        self.a[slot] = m.a
        self.ac[slot, :d, :d] = m.a.T
        self.b0[slot], self.bd[slot], self.be[slot] = m.b0, m.bd, m.be
        self.fx[slot], self.fb0[slot], self.fbd[slot], self.fe[slot] = m.fx, m.fb0, m.fbd, m.fe
        self.stuck[slot] = m.stuck
        frozen = np.concatenate((m.stuck, m.stuck))  # a stuck coupling's deflection and rate
        norm = _balanced_norm(m.a) if m.a.any() else 0.0
        block = np.zeros((2 * d, 2 * d))
        block[:d, :d] = m.a
        block[:d, d:] = np.eye(d)
        fine = None
        for level, h in enumerate(self.steps):
            multiple = round(h / self.steps[0])
            try:
                with np.errstate(all='ignore'):
                    if fine is not None and multiple >= 1 and \
                            abs(h - multiple * self.steps[0]) <= 1e-12 * h:
                        # a whole number of fine steps: the fine fraction's power
                        step = np.linalg.matrix_power(fine, multiple)
                    else:
                        step = balanced_expm(block * (h / GRID))
            except (ValueError, np.linalg.LinAlgError) as exc:
                step, reason = None, str(exc)
            else:
                reason = 'non-finite entries'
            if level == 0:
                fine = step
            if step is None or not np.isfinite(step).all():
                msg = (f'the exponential of mode {describe_mode(self.data, code)} failed '
                       f'({reason})')
                raise SimulationError(msg)
            cache_fractions(step, frozen, self.flow[level, slot], self.psi[level, slot])
            self.kloc[level, slot] = taylor_terms(norm * h)
            self.krem[level, slot] = taylor_terms(norm * h / (2 * GRID))
            if self.krem[level, slot] > MAX_REMAINDER:
                msg = (f'mode {describe_mode(self.data, code)} needs '
                       f'{self.krem[level, slot]} Taylor terms between cached fractions of '
                       f'its step (at most {MAX_REMAINDER}); raise the sample rate')
                raise SimulationError(msg)
        guard_taylor_rows(m.a, m.fx, self.gpw[slot])
        self.gok[slot] = 1 if self.kloc[0, slot] < SERIES_TERMS else 0
        self.codes.append(int(code))
        self._slots[int(code)] = slot
        self._load(code, slot, excitation, drag_accel)
        self.build_s += time.perf_counter() - start
        return slot

    def _load(self, code: int, slot: int, excitation: np.ndarray,
              drag_accel: np.ndarray) -> None:
        """Compute a slot's load-dependent parts and link its code to it.

        :raises SimulationError: if the mode resonates with an engine harmonic
        """
        excitation = np.ascontiguousarray(excitation, dtype=float)
        tone = (float(excitation[1]), float(excitation[2]))  # Omega_p, n_h
        harmonics = self._tones.get(slot) != tone
        refresh_load(slot, slot + 1, excitation, np.ascontiguousarray(drag_accel, dtype=float),
                     self.steps, self.data.arrays(), self.arrays(), harmonics)
        if harmonics:
            if not (np.isfinite(self.xr[slot]).all() and np.isfinite(self.xi[slot]).all()):
                msg = (f'mode {describe_mode(self.data, code)} resonates with an engine '
                       'harmonic (an undamped mode at a harmonic frequency)')
                raise SimulationError(msg)
            self._tones[slot] = tone
        self.lookup[code] = slot

    def _relink(self, code: int, excitation: np.ndarray, drag_accel: np.ndarray) -> int:
        """Bring a mode built under an earlier load up to the current one; return its slot."""
        start = time.perf_counter()
        slot = self._slots[code]
        self._load(code, slot, excitation, drag_accel)
        self.refreshes += 1
        self.build_s += time.perf_counter() - start
        return slot

    def refresh(self, excitation: np.ndarray, drag_accel: np.ndarray) -> None:
        """Take a new load: every built mode's load-dependent parts are recomputed on its next use.

        The modes keep their slots and their matrices; :meth:`add` (which the kernel asks
        for as for a mode not built yet) recomputes a mode's parts for the load of that
        time.  A live run changes its load every few milliseconds and uses few of its
        modes in between, so this costs per mode used, not per mode built.
        """
        self.lookup[self.codes] = -1

    def matrices(self, code: int) -> ModeMatrices:
        """Return the linear system of mode ``code`` (built or not; each computed once)."""
        system = self._systems.get(int(code))
        if system is None:
            system = mode_matrices(self.data, *decode(self.data, code))
            self._systems[int(code)] = system
        return system

    def exponential(self, code: int, tau: float) -> tuple:
        """Return ``(Phi(tau), Psi(tau))`` of mode ``code`` for any ``tau`` [s] (for Python)."""
        m = self.matrices(code)
        d = m.a.shape[0]
        block = np.zeros((2 * d, 2 * d))
        block[:d, :d] = m.a
        block[:d, d:] = np.eye(d)
        e = balanced_expm(block * float(tau))
        return e[:d, :d], e[:d, d:]

    def names(self) -> list:
        """Return the readable names of the modes built, in order of first visit."""
        return [describe_mode(self.data, c) for c in self.codes]


@njit
def refresh_load(first, last, excitation, drag_accel, steps, couplings, table, harmonics):
    """Recompute the load-dependent parts of mode slots ``first .. last - 1``.

    The constant response (:func:`_constant_response`), the harmonic responses
    (:func:`_harmonic_responses`, only if ``harmonics``: they depend on the firing
    frequency and the number of harmonics, not on the amplitudes), the whole-step matrix
    of each level (:func:`_step_matrix`) and the series matrix (:func:`_series_matrix`).

    :param excitation: packed excitation ``[T_M, Omega_p, n_h, C_1..C_nh, S_1..S_nh]``
    :param drag_accel: g_D, shape (n,)
    :param steps: the step length of each level [s]
    :param couplings: the couplings' arrays (:class:`Couplings`)
    :param table: the table's arrays (:class:`ModeArrays`), written in place
    :param harmonics: recompute the harmonic responses too (False: they hold for this
        firing frequency and number of harmonics already)
    """
    t_mean, omega, nh, _, _ = unpack_excitation(excitation, 0)
    for m in range(first, last):
        _constant_response(m, t_mean, drag_accel, table)
        if harmonics:
            _harmonic_responses(m, omega, nh, table)
        for level in range(table.psi.shape[0]):
            _step_matrix(level, m, steps[level], excitation, drag_accel, couplings, table)
        _series_matrix(m, steps[0], excitation, drag_accel, couplings, table)


@njit
def _constant_response(m, t_mean, drag_accel, table):
    """Set a mode's constant forcing and its flow over the cached step fractions.

    ``c = b0 + bd g_D + be T_M`` (also the last column of ``ac``), ``f0 = fb0 + fbd g_D
    + fe T_M`` and ``Psi c`` on every cached step fraction (the last column of ``flow``).
    """
    b0, bd, be, fe, fb0, fbd = table.b0, table.bd, table.be, table.fe, table.fb0, table.fbd
    c, f0, flow, psi, ac = table.c, table.f0, table.flow, table.psi, table.ac
    n = fe.shape[1]
    d = 2 * n
    for i in range(d):
        acc = b0[m, i] + be[m, i] * t_mean
        for j in range(n):
            acc += bd[m, i, j] * drag_accel[j]
        c[m, i] = acc
        ac[m, d, i] = acc
    for i in range(n):
        acc = fb0[m, i] + fe[m, i] * t_mean
        for j in range(n):
            acc += fbd[m, i, j] * drag_accel[j]
        f0[m, i] = acc
    for level in range(psi.shape[0]):
        for g in range(psi.shape[2]):
            for i in range(d):
                acc = 0.0
                for j in range(d):
                    acc += psi[level, m, g, i, j] * c[m, j]
                flow[level, m, g, d, i] = acc


@njit
def _harmonic_responses(m, omega, nh, table):
    """Set a mode's responses to unit harmonics of the firing frequency ``omega`` [rad/s].

    ``X_k = (i k Omega - A)^-1 be`` (and their columns in ``resp``) with their forces
    ``fx X_k + fe``; NaN where a harmonic meets an undamped mode.
    """
    a, be, fe, fx, stuck = table.a, table.be, table.fe, table.fx, table.stuck
    xr, xi, fxr, fxi, resp = table.xr, table.xi, table.fxr, table.fxi, table.resp
    n = fx.shape[1]
    d = 2 * n
    system = np.empty((d, d), dtype=np.complex128)
    rhs = np.empty(d, dtype=np.complex128)
    for k in range(nh):
        w = (k + 1) * omega
        for i in range(d):
            for j in range(d):
                system[i, j] = -a[m, i, j]
            system[i, i] += 1j * w
            rhs[i] = be[m, i]
        if np.all(be[m] == 0.0):
            for i in range(d):
                xr[m, k, i] = 0.0
                xi[m, k, i] = 0.0
        else:
            x = np.linalg.solve(system, rhs)
            for i in range(d):
                xr[m, k, i] = x[i].real
                xi[m, k, i] = x[i].imag
        for j in range(n):
            if stuck[m, j]:
                xr[m, k, j] = 0.0
                xi[m, k, j] = 0.0
                xr[m, k, n + j] = 0.0
                xi[m, k, n + j] = 0.0
        for i in range(d):
            resp[m, k, i] = xr[m, k, i]
            resp[m, nh + k, i] = -xi[m, k, i]
        for i in range(n):
            accr = fe[m, i]
            acci = 0.0
            for j in range(d):
                accr += fx[m, i, j] * xr[m, k, j]
                acci += fx[m, i, j] * xi[m, k, j]
            fxr[m, k, i] = accr
            fxi[m, k, i] = acci


@njit
def _step_matrix(level, m, step, excitation, drag_accel, couplings, table):
    """Set the transposed whole-step matrix ``ft[level, m]`` of a mode.

    It maps ``z = [x (2n), Re q (nh), Im q (nh), 1]`` at the start of a step (q the
    harmonic phasors) to the end of the step: ``x1 = Phi (x - p(q)) + Psi c + p(R q)``
    with R the phasors' rotation over the step, then the forces ``f = fx x1 + f0 + fe H``
    (a stuck coupling's constraint force), the accelerations ``g_E T_E + g_D - A f``
    (zero for the stuck) and the rate of a stuck coupling's constraint force, all
    linear in z.  Rows (see :func:`step_rows`): ``x1`` (2n); per coupling with a
    stick/slip state its acceleration, force and force rate (what the guards read); then
    every acceleration (n) and every force (n) (what the output reads).
    """
    t_mean, omega, nh, _, _ = unpack_excitation(excitation, 0)
    fx, flow, xr, xi, ft = table.fx, table.flow, table.xr, table.xi, table.ft
    n = fx.shape[1]
    d = 2 * n
    cols = d + 2 * nh + 1
    x1 = np.zeros((d, cols))
    for i in range(d):
        for j in range(d):
            x1[i, j] = flow[level, m, GRID, j, i]
        x1[i, cols - 1] = flow[level, m, GRID, d, i]
    hrow = np.zeros(cols)
    dhrow = np.zeros(cols)
    hrow[cols - 1] = 0.0
    for k in range(nh):
        rr = math.cos((k + 1) * omega * step)
        ri = math.sin((k + 1) * omega * step)
        w = (k + 1) * omega
        # Re(q R X) = qr Yr - qi Yi with Y = R X; Re(q X) = qr Xr - qi Xi
        for i in range(d):
            yr = rr * xr[m, k, i] - ri * xi[m, k, i]
            yi = rr * xi[m, k, i] + ri * xr[m, k, i]
            pr = 0.0
            pi = 0.0
            for j in range(d):
                pr += flow[level, m, GRID, j, i] * xr[m, k, j]
                pi += flow[level, m, GRID, j, i] * xi[m, k, j]
            x1[i, d + k] = yr - pr
            x1[i, d + nh + k] = -yi + pi
        hrow[d + k] = rr          # H at the step's end: sum Re(q_k R_k)
        hrow[d + nh + k] = -ri
        dhrow[d + k] = -w * ri    # its rate: -sum k Omega Im(q_k R_k)
        dhrow[d + nh + k] = -w * rr
    ones = np.zeros(cols)
    ones[cols - 1] = 1.0
    _step_rows(m, x1, hrow, dhrow, ones, t_mean, drag_accel, couplings, table, ft[level, m])


@njit
def _step_rows(m, x1, hrow, dhrow, ones, t_mean, drag_accel, couplings, table, out):
    """Set the rows of a transposed step matrix from its columns' state, H, H' and load.

    Column ``col`` of the step maps to the state ``x1[:, col]`` at the step's end, the
    harmonic torque ``hrow[col]`` and its rate ``dhrow[col]`` there, and ``ones[col]``
    times the constant load (T_M, the drags, the forces' offsets); its rows (see
    :func:`_step_matrix`) go to ``out[col]``.
    """
    mobility, engine_gain, state_index = (couplings.mobility, couplings.engine_gain,
                                          couplings.state_index)
    fx, f0, fe, stuck = table.fx, table.f0, table.fe, table.stuck
    n = fx.shape[1]
    d = 2 * n
    cols = x1.shape[1]
    force = np.zeros((n, cols))
    accel = np.zeros((n, cols))
    for col in range(cols):
        one = ones[col]
        for i in range(n):
            acc = f0[m, i] * one + fe[m, i] * hrow[col]
            for j in range(d):
                acc += fx[m, i, j] * x1[j, col]
            force[i, col] = acc
        for i in range(n):
            if stuck[m, i]:
                continue
            accel[i, col] = acceleration(mobility[i], engine_gain[i], t_mean * one + hrow[col],
                                         drag_accel[i] * one, force[:, col])
    guards = 3 * count_states(state_index)
    for col in range(cols):
        for i in range(d):
            out[col, i] = x1[i, col]
        for i in range(n):
            out[col, d + guards + i] = accel[i, col]
            out[col, d + guards + n + i] = force[i, col]
            if state_index[i] < 0:
                continue
            rate = 0.0
            if stuck[m, i]:
                rate = fe[m, i] * dhrow[col]
                for j in range(n):
                    if not stuck[m, j]:
                        rate += fx[m, i, j] * x1[n + j, col]
                    rate += fx[m, i, n + j] * accel[j, col]
            g = d + 3 * state_index[i]
            out[col, g] = accel[i, col]
            out[col, g + 1] = force[i, col]
            out[col, g + 2] = rate


@njit
def _series_matrix(m, step, excitation, drag_accel, couplings, table):
    """Set the transposed series matrix ``gt[m]`` of a mode's fine step.

    Over a step of length h from t, the state's forced part is ``int_0^h exp(A (h - s)) be
    H(t + s) ds = sum_p (A h)^p be mu_p`` with the moments ``mu_p = int_0^h ((h - s) /
    h)^p / p! H(t + s) ds`` of the harmonic torque H (exact once the series' terms fall
    below rounding: :data:`SERIES_TERMS`).  The matrix maps ``[x, mu_0 .. mu_(P-1), H(t +
    h), H'(t + h), 1]`` to the rows of the whole-step matrix ``ft[0, m]`` (whose state and
    constant columns it shares): the moments do not depend on the mode, so a run of whole
    steps takes them from a table computed once for many steps
    (:class:`rattle_sim.solve.series.ForcingSeries`).
    """
    t_mean, _, nh, _, _ = unpack_excitation(excitation, 0)
    a, be, stuck, ft, gt = table.a, table.be, table.stuck, table.ft, table.gt
    n = stuck.shape[1]
    d = 2 * n
    cols = d + SERIES_COLUMNS
    x1 = np.zeros((d, cols))
    hrow = np.zeros(cols)
    dhrow = np.zeros(cols)
    ones = np.zeros(cols)
    term = be[m].copy()
    nxt = np.zeros(d)
    for p in range(SERIES_TERMS):
        for i in range(d):
            x1[i, d + p] = term[i]
        for i in range(d):
            acc = 0.0
            for j in range(d):
                acc += a[m, i, j] * term[j]
            nxt[i] = acc * step
        term, nxt = nxt, term
    for j in range(n):
        if stuck[m, j]:
            for p in range(SERIES_TERMS):
                x1[j, d + p] = 0.0
                x1[n + j, d + p] = 0.0
    hrow[d + SERIES_TERMS] = 1.0
    dhrow[d + SERIES_TERMS + 1] = 1.0
    _step_rows(m, x1, hrow, dhrow, ones, t_mean, drag_accel, couplings, table, gt[m])
    rows = gt.shape[2]
    for col in range(d):
        for r in range(rows):
            gt[m, col, r] = ft[0, m, col, r]
    for r in range(rows):
        gt[m, cols - 1, r] = ft[0, m, d + 2 * nh, r]


def spectral_step_bound(data: PiecewiseData) -> float:
    """Return an estimate of the largest |eigenvalue| over all modes [1/s].

    Every coupling on its stiffest piece with its damping on: stiffer couplings raise the
    natural frequencies, and a stuck coupling only lowers them (interlacing).
    """
    n = data.n
    k = np.array([np.max(data.stiffness[j, :data.n_breakpoints[j] + 1]) for j in range(n)])
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -data.mobility * k[None, :]
    a[n:, n:] = -data.mobility * data.damping[None, :]
    radius = float(np.max(np.abs(np.linalg.eigvals(a)))) if n else 0.0
    return max(radius, 1e-12) if math.isfinite(radius) else radius
