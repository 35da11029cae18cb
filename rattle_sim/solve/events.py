"""Events of the exact engine: guards, where they cross, and how the mode switches.

Within a mode every guard is linear in the state (and the engine phase):

* position: a coupling's deflection reaches the edge of its piece (a clutch stage
  edge, the stopper, a flank of the backlash): ``lo - delta`` or ``delta - hi``;
* rate: a slipping coupling's rate reaches zero: ``-s rate`` (s its slip direction);
* band: a stuck coupling's constraint force lambda leaves its friction band
  ``[lo, hi]``: ``lambda - hi`` or ``lo - lambda``.

A guard is *inside* while negative.  Over a step each guard is checked at the
step's end, and a cubic Hermite test on its values and rates at both ends
(:func:`hermite_peak`) catches a brief excursion inside the step (a grazing
contact).  Where either fires, the guard's exact value over the step is a
polynomial in tau (the Taylor series of the mode's flow, truncated below rounding:
:func:`guard_polynomial`), whose first crossing (:func:`first_crossing`) is found
by safeguarded Newton steps in a bracket (Newton from the secant point, bisection
where a step would leave the bracket or fails to halve it), to rounding: the last
Newton step is below :data:`ROOT_TOLERANCE` of the step, and Newton's quadratic
convergence leaves an error of its square.  The event lands there exactly; the
switching rules are in :mod:`rattle_sim.solve.exact`.

Stick and slip follow Karnopp: a stuck coupling's rate is held at zero and its
friction force is the constraint force that keeps it so (:func:`constraint_forces`),
while that stays within ½H of its piece.

Chattering policy (it never hangs):

* a slip rate reaching zero is settled by the stick test at once, so Coulomb
  friction cannot chatter;
* a deflection that crosses a force step pointing back from both sides (a preload
  step, where the exact limit slides along the breakpoint, Filippov) and would
  return within :data:`HOLD_FRACTION` of a step is *held* at the breakpoint: a stick
  whose band spans both sides of the step (event kind ``hold``);
* more than :data:`MAX_EVENTS_PER_STEP` events within one step stop the run with a
  :class:`~rattle_sim.errors.SimulationError` naming the mode and the guard.
"""

import math
from typing import NamedTuple

import numpy as np

from rattle_sim.jit import jitable
from rattle_sim.model.motion import acceleration
from rattle_sim.solve.simd import aligned_zeros, matvec_inline

__all__ = ['Constraint', 'constraint_forces', 'EVENT_KINDS', 'first_crossing', 'guard_polynomial',
           'harmonic_taylor_table', 'hermite_peak', 'HOLD_FRACTION', 'MAX_EVENTS_PER_STEP']

#: Guard types.
GUARD_LO = 0
GUARD_HI = 1
GUARD_RATE = 2
GUARD_BAND_LO = 3
GUARD_BAND_HI = 4

#: Event kinds, in the order of the counters.
EV_STAGE = 0
EV_CONTACT = 1
EV_SEPARATION = 2
EV_STICK = 3
EV_BREAKAWAY = 4
EV_REVERSAL = 5
EV_HOLD = 6
EV_GRAZE = 7
EV_LOAD = 8

#: Names of the event kinds, as ``counters()`` reports them.
EVENT_KINDS = ('stage', 'contact', 'separation', 'stick', 'breakaway', 'reversal', 'hold',
               'graze', 'load')

#: A crossing of a force step pointing back from both sides whose return would take less
#: than this fraction of a step is held at the breakpoint (see the module docstring): the
#: motion dropped is a bounce of amplitude a tau^2 / 8 (1e-13 rad at 100 kHz), and
#: bouncing can cost at most 1 / HOLD_FRACTION events per step, well within
#: :data:`MAX_EVENTS_PER_STEP`.
HOLD_FRACTION = 1e-2

#: The most events in one step before the run stops as chattering.
MAX_EVENTS_PER_STEP = 1000

#: The cubic grazing test fires when the cubic's peak comes within this fraction of the
#: guard's travel over the step; the exact polynomial then decides.
GRAZE_MARGIN = 0.05

#: Sub-intervals of a step over which the first crossing is searched: the step is
#: under a third of the fastest mode's period (rho <= 1.5), so each holds at most one
#: extremum of the guard.
SEARCH_SEGMENTS = 4

#: A located crossing time is final when a Newton step moves it by less than this fraction
#: of the step (the error left is of the order of its square, far below rounding).
ROOT_TOLERANCE = 1e-12

#: The most iterations of a crossing's refinement (bisection halves the bracket in each
#: that Newton does not serve, so 60 reach the rounding of the step).
MAX_ROOT_ITERATIONS = 200


@jitable(inline=True)
def hermite_peak(g0, d0, g1, d1, span):
    """Return the peak of the cubic Hermite interpolant of a guard inside a step.

    The guard has values ``g0``, ``g1`` and rates ``d0``, ``d1`` at the ends of a
    step of length ``span``; a peak inside the step exists only where the guard
    rises at the start and falls at the end.  Returns ``-inf`` when it has none.
    """
    if not (d0 > 0.0 and d1 < 0.0):
        return -math.inf
    b = span * d0
    c = 3.0 * (g1 - g0) - span * (2.0 * d0 + d1)
    d = 2.0 * (g0 - g1) + span * (d0 + d1)
    # p'(s) = b + 2 c s + 3 d s^2 on s in (0, 1); b > 0 and p'(1) < 0: one root there
    if abs(d) < 1e-300:
        s = -b / (2.0 * c) if c != 0.0 else 0.5
    else:
        disc = c * c - 3.0 * d * b
        if disc < 0.0:
            disc = 0.0
        root = math.sqrt(disc)
        q = -(c + math.copysign(root, c))
        s1 = q / (3.0 * d)
        s2 = b / q if q != 0.0 else s1
        s = s1 if 0.0 < s1 < 1.0 else s2
    s = min(max(s, 0.0), 1.0)
    return g0 + s * (b + s * (c + s * d))


@jitable(inline=True)
def graze_suspected(g0, d0, g1, d1, span):
    """Return True if the cubic test suspects a crossing inside a step (both ends inside)."""
    peak = hermite_peak(g0, d0, g1, d1, span)
    if peak == -math.inf:
        return False
    return peak > -GRAZE_MARGIN * span * (abs(d0) + abs(d1))


@jitable
def polynomial_value(coef, degree, tau):
    """Return ``(g, g', g'')`` of the polynomial ``g = sum coef[k] tau^k`` at ``tau``."""
    value = coef[degree]
    slope = 0.0
    curve = 0.0
    for k in range(degree - 1, -1, -1):
        curve = curve * tau + 2.0 * slope
        slope = slope * tau + value
        value = value * tau + coef[k]
    return value, slope, curve


@jitable
def polynomial_slope(coef, degree, tau):
    """Return ``(g, g')`` of the polynomial ``g = sum coef[k] tau^k`` at ``tau``."""
    value = coef[degree]
    slope = 0.0
    for k in range(degree - 1, -1, -1):
        slope = slope * tau + value
        value = value * tau + coef[k]
    return value, slope


@jitable
def _refine(coef, degree, lo, hi, f_lo, f_hi, span, derivative):
    """Return the root in [lo, hi] of the polynomial g (or of g') by safeguarded Newton.

    The function is <= 0 at ``lo`` (value ``f_lo``) and > 0 at ``hi`` (``f_hi``); for
    ``derivative`` the function is g', > 0 at ``lo`` and < 0 at ``hi``.  Newton starts
    from the secant point; a step that would leave the bracket, or that the last two
    steps show is not halving it, is replaced by bisection (rtsafe).  It stops when a
    step moves the root by less than :data:`ROOT_TOLERANCE` of ``span``.
    """
    if derivative:  # orient g' like g: <= 0 at lo
        f_lo, f_hi = -f_lo, -f_hi
    tau = 0.5 * (lo + hi)
    if f_hi - f_lo > 0.0:
        secant = lo - f_lo * (hi - lo) / (f_hi - f_lo)
        if lo < secant < hi:
            tau = secant
    tolerance = ROOT_TOLERANCE * span
    step_old = hi - lo
    step = step_old
    for _ in range(MAX_ROOT_ITERATIONS):
        if derivative:
            _, f, df = polynomial_value(coef, degree, tau)
            f, df = -f, -df
        else:
            f, df = polynomial_slope(coef, degree, tau)
        if f > 0.0:
            hi = tau
        else:
            lo = tau
        if df != 0.0 and abs(2.0 * f) <= abs(step_old * df):
            # Newton, kept where it stays in the bracket (its ends included: near the root
            # a step below rounding lands on the end that tau just became)
            candidate = tau - f / df
            if lo <= candidate <= hi:
                step_old = step
                step = abs(candidate - tau)
                tau = candidate
                if step <= tolerance:
                    break
                continue
        new = 0.5 * (lo + hi)
        step_old = step
        step = abs(new - tau)
        tau = new
        if step <= tolerance or hi - lo <= tolerance:
            break
    return tau


@jitable
def first_crossing(coef, degree, span):
    """Return the first time in (0, span] where the guard polynomial turns positive, or -1.

    The guard is taken as inside at tau = 0 unless it is positive there and not
    falling, in which case the crossing is immediate (0); a guard exactly zero at
    tau = 0 never starts outward at first order.  The step is searched in
    :data:`SEARCH_SEGMENTS` pieces for a sign change or, where the guard rises then
    falls, for a positive peak.
    """
    if coef[0] > 0.0 and coef[1] >= 0.0:
        return 0.0
    if coef[0] == 0.0 and coef[1] > 0.0:
        # A guard exactly on its boundary starts there after a switch whose rules chose the
        # side it moves into (at a break-away its rate is zero and only rounding leaves
        # its slope): the next order decides.
        coef[1] = 0.0
    prev_t = 0.0
    prev_g = coef[0]
    prev_d = coef[1]
    for i in range(1, SEARCH_SEGMENTS + 1):
        ti = span * i / SEARCH_SEGMENTS
        gi, di = polynomial_slope(coef, degree, ti)
        if gi > 0.0:
            return _refine(coef, degree, prev_t, ti, prev_g, gi, span, False)
        if prev_d > 0.0 and di < 0.0:
            tm = _refine(coef, degree, prev_t, ti, prev_d, di, span, True)
            gm, _ = polynomial_slope(coef, degree, tm)
            if gm > 0.0:
                return _refine(coef, degree, prev_t, tm, prev_g, gm, span, False)
        prev_t = ti
        prev_g = gi
        prev_d = di
    return -1.0


def harmonic_taylor_table(omega: float, n_harmonics: int, rows: int) -> np.ndarray:
    """Return the Taylor coefficients of the harmonics, one column per real part.

    Column ``j`` holds ``Re((i (j + 1) Omega)^k / k!)`` and column ``nh + j`` its
    imaginary part, for k = 1 .. ``rows`` (row ``k - 1``): ``Re(W e^(i w tau))`` has the
    coefficients ``Re W`` times the first and ``-Im W`` times the second.

    :param omega: the firing frequency Omega [rad/s]
    :param n_harmonics: nh (a table of one zero column pair for none)
    :param rows: rows of each column (the table of :func:`guard_polynomial`)
    :return: shape (2 max(nh, 1), rows), C-contiguous, on a cache line (a SIMD product's
        matrix)
    """
    nh = max(int(n_harmonics), 1)
    k = np.arange(1, rows + 1)
    # i^k = 1, i, -1, -i for k = 0, 1, 2, 3 (mod 4): its real and imaginary parts, exactly
    real = np.array([1.0, 0.0, -1.0, 0.0])[k % 4]
    imag = np.array([0.0, 1.0, 0.0, -1.0])[k % 4]
    table = aligned_zeros((2 * nh, rows))
    for j in range(int(n_harmonics)):
        power = np.cumprod((j + 1) * omega / k)   # w^k / k!, term by term (no overflow)
        table[j] = real * power
        table[nh + j] = imag * power
    return table


@jitable(inline=True)
def guard_polynomial(coef, degree, rows, base, stride, d1, d, g0, sign, qr, qi, harmonics_r,
                     harmonics_i, nh, harmonic_rows, zh, scratch):
    """Fill ``coef[0..degree]`` with the Taylor coefficients of a guard over a step.

    The guard is ``g(tau) = sign * row . x(t0 + tau) + const + sign * ge H(t0 + tau)``
    with ``x(t0 + tau) = v(tau) + p(t0 + tau)``: ``v`` the mode's flow from ``w0``
    without the harmonics (Taylor coefficients ``A^(k-1) d1 / k!``, ``d1 = A w0 + c``)
    and ``p`` its harmonic response, ``H`` the harmonic engine torque.  Two SIMD
    products: the row's table (:func:`rattle_sim.solve.modes.guard_taylor_rows`) times
    ``d1``, the harmonics' (:func:`harmonic_taylor_table`) times ``h_j q_j``.

    :param rows: the modes' guard tables, flat; this row's from ``base``, one column of
        ``stride`` entries per entry of ``d1``
    :param d1: A w0 + c, its first ``d`` = 2n entries
    :param d: the state's entries 2n
    :param g0: the guard's exact value at tau = 0
    :param sign: +1 or -1
    :param qr: real parts of the phasors q_j = P_j exp(i j Omega t0), shape (nh,)
    :param qi: their imaginary parts
    :param harmonics_r: real part of ``row . X_j + ge`` per harmonic j, shape (nh,)
    :param harmonics_i: its imaginary part
    :param nh: number of harmonics
    :param harmonic_rows: the harmonics' table, flat, columns of ``stride`` entries
    :param zh: scratch, 2 nh entries; ``scratch``: ``stride`` entries
    """
    matvec_inline(rows, base, stride, d1, 0, d, coef, 1, degree)
    if nh > 0:
        for j in range(nh):
            zh[j] = harmonics_r[j] * qr[j] - harmonics_i[j] * qi[j]
            zh[nh + j] = -(harmonics_r[j] * qi[j] + harmonics_i[j] * qr[j])
        matvec_inline(harmonic_rows, 0, stride, zh, 0, 2 * nh, scratch, 0, degree)
        for k in range(1, degree + 1):
            coef[k] = sign * (coef[k] + scratch[k - 1])
    else:
        for k in range(1, degree + 1):
            coef[k] *= sign
    coef[0] = g0


@jitable
def solve_in_place(a, b, m):
    """Solve the m x m system a x = b in place (b becomes x) by Gaussian elimination."""
    for col in range(m):
        pivot = col
        best = abs(a[col, col])
        for r in range(col + 1, m):
            if abs(a[r, col]) > best:
                best = abs(a[r, col])
                pivot = r
        if pivot != col:
            for k in range(m):
                a[col, k], a[pivot, k] = a[pivot, k], a[col, k]
            b[col], b[pivot] = b[pivot], b[col]
        for r in range(col + 1, m):
            factor = a[r, col] / a[col, col]
            for k in range(col, m):
                a[r, k] -= factor * a[col, k]
            b[r] -= factor * b[col]
    for col in range(m - 1, -1, -1):
        acc = b[col]
        for k in range(col + 1, m):
            acc -= a[col, k] * b[k]
        b[col] = acc / a[col, col]


class Constraint(NamedTuple):
    """The scratch of :func:`constraint_forces`: which couplings stick, and what it finds."""

    #: 1 for a stuck coupling, shape (n,), int
    stuck: np.ndarray
    #: out: coupling forces (lambda for the stuck), shape (n,) [N·m or N]
    forces: np.ndarray
    #: out: accelerations (0 for the stuck), shape (n,) [rad/s² or m/s²]
    accel: np.ndarray
    #: scratch, shape (n, n)
    work_a: np.ndarray
    #: scratch, shape (n,)
    work_b: np.ndarray
    #: scratch, shape (n,), int
    index: np.ndarray


@jitable
def constraint_forces(x, torque, drag_accel, pieces, states, couplings, scratch):
    """Compute every coupling's force and every acceleration of a configuration at ``x``.

    Free couplings follow their piece (elastic line, gated damping, Coulomb friction
    +-½H of their slip direction); a stuck coupling's force is the constraint force
    lambda that keeps its acceleration zero (Karnopp), solved for all stuck together.

    :param x: state [delta, rate], shape (2n,)
    :param torque: engine torque T_E [N·m]
    :param drag_accel: g_D, shape (n,)
    :param pieces: each coupling's piece, shape (n,), int
    :param states: each coupling's friction state, shape (n,), int
    :param couplings: the couplings' arrays (:class:`rattle_sim.solve.modes.Couplings`)
    :param scratch: which couplings stick, and room for the result (:class:`Constraint`)
    """
    stuck, forces, accel = scratch.stuck, scratch.forces, scratch.accel
    work_a, work_b, index = scratch.work_a, scratch.work_b, scratch.index
    mobility, engine_gain, damping = couplings.mobility, couplings.engine_gain, couplings.damping
    stiffness, offset, friction = couplings.stiffness, couplings.offset, couplings.friction
    gated, has_state = couplings.gated, couplings.has_state
    n = forces.shape[0]
    m = 0
    for j in range(n):
        if stuck[j]:
            index[m] = j
            m += 1
            forces[j] = 0.0
            continue
        p = pieces[j]
        f = stiffness[j, p] * x[j] + offset[j, p] + damping[j] * gated[j, p] * x[n + j]
        if has_state[j]:
            f += friction[j, p] if states[j] == 0 else -friction[j, p]
        forces[j] = f
    if m > 0:
        # A_SS lambda = the stuck couplings' accelerations with their forces still zero
        for a in range(m):
            ja = index[a]
            work_b[a] = acceleration(mobility[ja], engine_gain[ja], torque, drag_accel[ja],
                                     forces)
            for b in range(m):
                work_a[a, b] = mobility[ja, index[b]]
        solve_in_place(work_a, work_b, m)
        for a in range(m):
            forces[index[a]] = work_b[a]
    for i in range(n):
        accel[i] = 0.0 if stuck[i] else acceleration(mobility[i], engine_gain[i], torque,
                                                     drag_accel[i], forces)


@jitable
def elastic_at(j, p, delta, stiffness, offset):
    """Return the elastic force of coupling ``j`` on piece ``p`` at ``delta`` [N·m or N]."""
    return stiffness[j, p] * delta + offset[j, p]
