"""The exact event-driven engine: the sigma -> infinity limit propagated mode by mode.

In the non-smooth limit of the paper's laws (sigma_c, sigma_g -> infinity; the
smoothing widths, about 1 mrad and 1e-10 m, are tiny next to clutch stages
degrees wide and a 0.1 mm backlash) the driveline is exactly linear between
events (see :mod:`rattle_sim.solve.modes`).  :class:`ExactStepper` propagates it
with the mode's cached exponentials, one matrix-vector product per step of the
output grid, lands every event exactly on the guard's crossing
(:mod:`rattle_sim.solve.events`), switches mode there and finishes the step in the
new mode, so the output stays on the uniform sample grid.  Accelerations and
forces come from the mode's rows, exactly, never by differencing.

Switching rules at an event:

* a deflection reaching a breakpoint moves to the next piece (a clutch stage, the
  stopper, a flank of the backlash: ``stage``, ``contact``, ``separation``); where the
  force steps up across it (a preload step pointing back from both sides) and the
  coordinate would come straight back, it is held there (``hold``, Filippov);
* a slipping coupling whose rate reaches zero sticks if the constraint force that
  keeps it stuck lies within ½H of its piece (``stick``, Karnopp), else it slips the
  other way (``reversal``);
* a stuck coupling whose constraint force leaves its band slips in the direction
  of the excess (``breakaway``); the other stuck couplings are then re-checked.

The engine starts at the exact piecewise-linear static point (each law's pieces
inverted at the static forces, at rest, friction couplings stuck), not at the
smoothed law's: the two differ by less than a smoothing width.

``set_load`` re-seeds the forcing (the mode's harmonic response) at the current
time and carries the mechanical state over; any number of harmonics is accepted.
Where no output is recorded (``advance(t_end, record=False)``) the engine steps
``coarse`` steps of several output intervals, as exact as the fine ones.
"""

import math
import time
from typing import Union

import numpy as np

from rattle_sim.errors import SimulationError
from rattle_sim.jit import borrowed, jitable, njit
from rattle_sim.solve import events as ev
from rattle_sim.solve.events import constraint_forces, first_crossing, graze_suspected
from rattle_sim.solve.events import guard_polynomial
from rattle_sim.solve.modes import count_states, describe_mode, GRID, ModeTable
from rattle_sim.solve.modes import PiecewiseData
from rattle_sim.solve.modes import SLIP_NEG, SLIP_POS, spectral_step_bound, state_stride, STICK
from rattle_sim.solve.modes import TAYLOR_ROWS, taylor_terms
from rattle_sim.solve.simd import aligned_zeros, copy, matvec_inline, matvec_split
from rattle_sim.solve.simd import outside, padded_rows, rotate, sign_flips
from rattle_sim.solve.trace import SampleLayout

__all__ = ['ExactStepper', 'static_point']

#: Largest |eigenvalue| times the fine step: at the default 100 kHz output the paper's
#: drivelines (4.5 kHz unloaded mesh) need one step per sample.
RHO_FINE = 0.5

#: The same bound for the coarse steps taken where no output is recorded.
RHO_COARSE = 1.5

#: numba fastmath flags of the kernel: fused multiply-adds only.
FASTMATH = {'contract'}

#: Status codes of the kernel.
STATUS_DONE = 0
STATUS_NEED_MODE = 1
STATUS_LOG_FULL = 2
STATUS_CHATTER = 3
STATUS_NONFINITE = 4

#: Status of a kernel given too little scratch (a bug, never a user error).
STATUS_SCRATCH = 5

#: Indices of the integer state.
I_STEP = 0
I_KNEXT = 1
I_CODE = 2
I_INFO = 3
I_INFO2 = 4
I_LOG = 5
I_SIZE = 6

#: Indices of the counters after the event kinds.
C_PRODUCTS = len(ev.EVENT_KINDS)
C_STEPS = C_PRODUCTS + 1
C_COARSE = C_PRODUCTS + 2
C_POLYNOMIALS = C_PRODUCTS + 3
C_FALSE_ALARMS = C_PRODUCTS + 4
C_SIZE = C_PRODUCTS + 5

#: Columns of an event-log row before the state: t, kind, coupling, code before, after.
LOG_FIXED = 5

#: A time within this fraction of a step of a grid time is on it (a caller's chunk ends
#: accumulate rounding: t + 1e-3 + 1e-3 ... drifts by 1e-14 s after a second).
GRID_SNAP = 1e-9

#: Float64 entries of a cache line: each scratch slice starts one (see :func:`_take`).
SCRATCH_ALIGN = 8

#: Room for the alignment padding of this many scratch slices (each rounded up to
#: :data:`SCRATCH_ALIGN`): more than the kernel takes.
SCRATCH_SLICES = 48

#: Grid steps between re-anchorings of the harmonic phasors on exact trigonometry.
ANCHOR_STEPS = 4096


def scratch_size(n: int, n_states: int, n_harmonics: int) -> int:
    """Return the float scratch the kernel slices (see :func:`advance_kernel`).

    Vectors that a SIMD product writes have room for its padded rows, and the state
    vectors one more entry (the 1 of an augmented product).
    """
    d = 2 * n
    aug = max(state_stride(n), d + 1)
    rows = padded_rows(step_rows_of(n, n_states))
    nq = max(n_harmonics, 1)
    return (7 * aug + 7 * rows + (d + 2 * nq + 1) + d + 15 * n + 10 * nq + 2 * TAYLOR_ROWS + 1
            + SCRATCH_SLICES * SCRATCH_ALIGN)


def step_rows_of(n: int, n_states: int) -> int:
    """Return the rows of a whole-step matrix of ``n`` couplings, ``n_states`` with a state."""
    return 4 * n + 3 * n_states


# --- small kernels -------------------------------------------------------------------------

@jitable
def _take(scratch, cut, size):
    """Return the slice of ``size`` entries at ``cut`` and the next cache line's offset."""
    lines = (size + SCRATCH_ALIGN - 1) // SCRATCH_ALIGN
    return scratch[cut:cut + size], cut + lines * SCRATCH_ALIGN


@jitable
def _phasors(excitation, t, qr, qi):
    """Set q_k = (C_k + i S_k) exp(i k Omega t) for every harmonic (exact trigonometry)."""
    omega = excitation[1]
    nh = int(excitation[2])
    for k in range(nh):
        phase = (k + 1) * omega * t
        c = math.cos(phase)
        s = math.sin(phase)
        ck = excitation[3 + k]
        sk = excitation[3 + nh + k]
        qr[k] = ck * c - sk * s
        qi[k] = ck * s + sk * c


@jitable(inline=True)
def _rotate(qr, qi, omega, tau, nh, outr, outi):
    """Set out_k = q_k exp(i k Omega tau)."""
    c = math.cos(omega * tau)
    s = math.sin(omega * tau)
    ck = 1.0
    sk = 0.0
    for k in range(nh):
        ck, sk = ck * c - sk * s, sk * c + ck * s
        outr[k] = qr[k] * ck - qi[k] * sk
        outi[k] = qr[k] * sk + qi[k] * ck


@jitable(inline=True)
def _rotate_by(qr, qi, rr, ri, level, nh, outr, outi):
    """Set out_k = q_k (rr_k + i ri_k), the cached rotation over a step of ``level``."""
    for k in range(nh):
        a = qr[k]
        b = qi[k]
        outr[k] = a * rr[level, k] - b * ri[level, k]
        outi[k] = a * ri[level, k] + b * rr[level, k]


@jitable(inline=True)
def _harmonic(qr, qi, omega, nh):
    """Return (H, H') of the harmonic engine torque H = sum Re q_k [N·m, N·m/s]."""
    h = 0.0
    dh = 0.0
    for k in range(nh):
        h += qr[k]
        dh -= (k + 1) * omega * qi[k]
    return h, dh


@jitable(inline=True)
def _outputs(m, x, h, dh, t_mean, mobility, engine_gain, drag_accel, fx, f0, fe, stuck, xdot,
             accel, forces, dlam):
    """Evaluate a state's forces, accelerations and stuck force rates in mode ``m``.

    A free coupling's force is its piece's elastic line, gated damping and friction
    (two entries of its row ``fx`` plus ``f0``); a stuck coupling's is its constraint
    force (its whole row).  The accelerations are then ``g_E T_E + g_D - A f`` (zero for
    the stuck): the same rows the mode's system is built from.
    """
    n = forces.shape[0]
    d = 2 * n
    any_stuck = False
    for i in range(n):
        if stuck[m, i]:
            any_stuck = True
            acc = f0[m, i] + fe[m, i] * h
            for j in range(d):
                acc += fx[m, i, j] * x[j]
            forces[i] = acc
        else:
            forces[i] = fx[m, i, i] * x[i] + fx[m, i, n + i] * x[n + i] + f0[m, i]
    torque = t_mean + h
    for i in range(n):
        if stuck[m, i]:
            accel[i] = 0.0
            continue
        acc = engine_gain[i] * torque + drag_accel[i]
        for j in range(n):
            acc -= mobility[i, j] * forces[j]
        accel[i] = acc
    if any_stuck:
        for i in range(n):
            xdot[i] = 0.0 if stuck[m, i] else x[n + i]
            xdot[n + i] = accel[i]
        for i in range(n):
            if stuck[m, i]:
                acc = fe[m, i] * dh
                for j in range(d):
                    acc += fx[m, i, j] * xdot[j]
                dlam[i] = acc
            else:
                dlam[i] = 0.0


@jitable(inline=True)
def _add_guard(rows, signs, edges, lo, hi, mask, count, value, rate, sign, edge):
    """Append the cruise guard ``sign (y[value] - edge)``, rate row ``rate``; return the count.

    The guard also bounds its row (``hi`` above for sign +1, ``lo`` below for -1) and marks
    its rate row in ``mask``.
    """
    rows[2 * count] = value
    rows[2 * count + 1] = rate
    signs[count] = sign
    edges[count] = edge
    if sign > 0.0:
        hi[value] = edge
    else:
        lo[value] = edge
    mask[rate] = 1.0
    return count + 1


@jitable(inline=True)
def _encode(pieces, states, has_state, stride):
    code = 0
    for j in range(pieces.shape[0]):
        if has_state[j]:
            piece = 0 if states[j] == STICK else pieces[j]
            code += (piece * 3 + states[j]) * stride[j]
        else:
            code += pieces[j] * stride[j]
    return code


@jitable
def _band(j, delta, piece, at_bp, bp, stiffness, offset, friction, band):
    """Set the friction band [lo, hi] of stuck coupling ``j`` (the hull across a held step)."""
    if at_bp >= 0:
        b = bp[j, at_bp]
        below = stiffness[j, at_bp] * b + offset[j, at_bp]
        above = stiffness[j, at_bp + 1] * b + offset[j, at_bp + 1]
        band[j, 0] = min(below - friction[j, at_bp], above - friction[j, at_bp + 1])
        band[j, 1] = max(below + friction[j, at_bp], above + friction[j, at_bp + 1])
    else:
        e = stiffness[j, piece] * delta + offset[j, piece]
        band[j, 0] = e - friction[j, piece]
        band[j, 1] = e + friction[j, piece]


@jitable
def _settle(x, torque, model, pieces, states, at_bp, band, stuckv, forces, accel, work_a,
            work_b, index, counters):
    """Release stuck couplings whose constraint force lies outside their band (worst first)."""
    (mobility, engine_gain, damping, nbp, bp, stiffness, offset, friction, gated, has_state,
     stride, drag_accel, state_index) = model
    n = pieces.shape[0]
    for _ in range(n + 1):
        for j in range(n):
            stuckv[j] = 1 if (has_state[j] and states[j] == STICK) else 0
        constraint_forces(x, torque, drag_accel, pieces, states, stuckv, mobility, engine_gain,
                          damping, stiffness, offset, friction, gated, has_state, forces, accel,
                          work_a, work_b, index)
        worst = -1
        excess = 0.0
        for j in range(n):
            if stuckv[j]:
                lo = band[j, 0]
                hi = band[j, 1]
                tol = 1e-12 * (abs(lo) + abs(hi) + 1e-300)
                over = max(forces[j] - hi, lo - forces[j]) - tol
                if over > excess:
                    excess = over
                    worst = j
        if worst < 0:
            return
        j = worst
        up = forces[j] > band[j, 1]
        states[j] = SLIP_POS if up else SLIP_NEG
        if at_bp[j] >= 0:
            pieces[j] = at_bp[j] + 1 if up else at_bp[j]
            at_bp[j] = -1
        x[n + j] = 0.0
        counters[ev.EV_BREAKAWAY] += 1


@njit
def initialize(x, torque, model, pieces, states, at_bp, band, counters):
    """Set the configuration of a state: pieces from deflections, Karnopp stick at rest.

    :param x: state [delta, rate], shape (2n,)
    :param torque: engine torque T_E at this time [N·m]
    :param model: the model tuple (see :meth:`ExactStepper._model`)
    :return: the mode code
    """
    (mobility, engine_gain, damping, nbp, bp, stiffness, offset, friction, gated, has_state,
     stride, drag_accel, state_index) = model
    n = pieces.shape[0]
    for j in range(n):
        p = 0
        at_bp[j] = -1
        for b in range(nbp[j]):
            if x[j] >= bp[j, b]:
                p = b + 1
            if x[j] == bp[j, b]:
                at_bp[j] = b
        pieces[j] = p
        if has_state[j]:
            if x[n + j] > 0.0:
                states[j] = SLIP_POS
            elif x[n + j] < 0.0:
                states[j] = SLIP_NEG
            else:
                states[j] = STICK
                if at_bp[j] >= 0 and at_bp[j] + 1 == p:
                    # exactly on a breakpoint: held there if its force step points back
                    b = at_bp[j]
                    below = stiffness[j, b] * bp[j, b] + offset[j, b]
                    above = stiffness[j, b + 1] * bp[j, b] + offset[j, b + 1]
                    if not above > below:
                        at_bp[j] = -1
                else:
                    at_bp[j] = -1
                _band(j, x[j], pieces[j], at_bp[j], bp, stiffness, offset, friction, band)
        else:
            states[j] = 0
            at_bp[j] = -1
    return settle_config(x, torque, model, pieces, states, at_bp, band, counters)


@njit
def settle_config(x, torque, model, pieces, states, at_bp, band, counters):
    """Re-check every stuck coupling against its band (after a change of load); return the code."""
    n = pieces.shape[0]
    stuckv = np.zeros(n, dtype=np.int64)
    forces = np.zeros(n)
    accel = np.zeros(n)
    work_a = np.zeros((n, n))
    work_b = np.zeros(n)
    index = np.zeros(n, dtype=np.int64)
    _settle(x, torque, model, pieces, states, at_bp, band, stuckv, forces, accel, work_a,
            work_b, index, counters)
    return _encode(pieces, states, model[9], model[10])


@jitable(inline=True)
def _switch(gtype, j, x, torque, span, model, pieces, states, at_bp, band, stuckv, forces,
            accel, work_a, work_b, index):
    """Apply the event of guard ``gtype`` on coupling ``j`` at state ``x``; return its kind."""
    (mobility, engine_gain, damping, nbp, bp, stiffness, offset, friction, gated, has_state,
     stride, drag_accel, state_index) = model
    n = pieces.shape[0]
    if gtype == ev.GUARD_HI or gtype == ev.GUARD_LO:
        p = pieces[j]
        up = gtype == ev.GUARD_HI
        b = p if up else p - 1
        new = p + 1 if up else p - 1
        x[j] = bp[j, b]
        if has_state[j]:
            below = stiffness[j, b] * bp[j, b] + offset[j, b]
            above = stiffness[j, b + 1] * bp[j, b] + offset[j, b + 1]
            if above > below:
                # A force step pointing back from both sides: hold if it would come straight back.
                rate = x[n + j]
                pieces[j] = new
                for i in range(n):
                    stuckv[i] = 1 if (has_state[i] and states[i] == STICK) else 0
                constraint_forces(x, torque, drag_accel, pieces, states, stuckv, mobility,
                                  engine_gain, damping, stiffness, offset, friction, gated,
                                  has_state, forces, accel, work_a, work_b, index)
                back = accel[j]
                if back * rate < 0.0 and 2.0 * abs(rate) < ev.HOLD_FRACTION * span * abs(back):
                    x[n + j] = 0.0
                    stuckv[j] = 1
                    constraint_forces(x, torque, drag_accel, pieces, states, stuckv, mobility,
                                      engine_gain, damping, stiffness, offset, friction, gated,
                                      has_state, forces, accel, work_a, work_b, index)
                    _band(j, x[j], new, b, bp, stiffness, offset, friction, band)
                    if band[j, 0] <= forces[j] <= band[j, 1]:
                        states[j] = STICK
                        at_bp[j] = b
                        return ev.EV_HOLD
                    x[n + j] = rate
                return ev.EV_STAGE
        pieces[j] = new
        if gated[j, p] == 0.0 and gated[j, new] != 0.0:
            return ev.EV_CONTACT
        if gated[j, p] != 0.0 and gated[j, new] == 0.0:
            return ev.EV_SEPARATION
        return ev.EV_STAGE
    if gtype == ev.GUARD_RATE:
        x[n + j] = 0.0
        old = states[j]
        for i in range(n):
            stuckv[i] = 1 if (has_state[i] and states[i] == STICK) else 0
        stuckv[j] = 1
        constraint_forces(x, torque, drag_accel, pieces, states, stuckv, mobility, engine_gain,
                          damping, stiffness, offset, friction, gated, has_state, forces, accel,
                          work_a, work_b, index)
        _band(j, x[j], pieces[j], -1, bp, stiffness, offset, friction, band)
        if band[j, 0] <= forces[j] <= band[j, 1]:
            states[j] = STICK
            at_bp[j] = -1
            return ev.EV_STICK
        states[j] = SLIP_POS if forces[j] > band[j, 1] else SLIP_NEG
        return ev.EV_REVERSAL if states[j] != old else ev.EV_GRAZE
    # band guards: break away
    up = gtype == ev.GUARD_BAND_HI
    states[j] = SLIP_POS if up else SLIP_NEG
    if at_bp[j] >= 0:
        pieces[j] = at_bp[j] + 1 if up else at_bp[j]
        at_bp[j] = -1
    x[n + j] = 0.0
    return ev.EV_BREAKAWAY


@jitable(inline=True)
def _flow(flowv, acv, fbase, abase, stride, d, w, tau, span, nrem, v, u, s):
    """Set ``v = Phi(tau) w + Psi(tau) c_m`` of a mode for 0 <= tau <= span; return the products.

    From the nearest cached fraction ``g span / GRID`` (one product with its
    ``[Phi | Psi c]``, ``w[d]`` being 1), the rest ``r`` by the Taylor series of the
    mode's flow, ``v += sum_k r^k / k! A^(k-1) (A v + c)`` with ``nrem`` terms
    (truncated below rounding), one product with ``A`` per term.

    :param fbase: offset of fraction 0 of this level and mode in ``flowv``
    :param abase: offset of the mode's ``[A | c]`` in ``acv``
    :param stride: padded rows of a state column
    :param w: ``[w, 1]``, the state without its harmonic response
    :param v: out, room for ``max(stride, d + 1)`` entries; ``u``, ``s``: scratch as large
    """
    spacing = span / GRID
    g = int(tau / spacing + 0.5)
    if g > GRID:
        g = GRID
    rest = tau - g * spacing
    matvec_inline(flowv, fbase + g * (d + 1) * stride, stride, w, 0, d + 1, v, 0, d)
    if rest == 0.0:
        return 1
    v[d] = 1.0
    matvec_inline(acv, abase, stride, v, 0, d + 1, u, 0, d)      # u = A v + c
    for i in range(d):
        u[i] *= rest
    for k in range(2, nrem + 1):
        matvec_inline(acv, abase, stride, u, 0, d, s, 0, d)      # s = A u
        coefficient = rest / k
        for i in range(d):
            v[i] += u[i]
            u[i] = coefficient * s[i]
    for i in range(d):
        v[i] += u[i]
    return nrem + 1


@njit(fastmath=FASTMATH)
def advance_kernel(t_end, record, model, table, load, state, out, scratch):
    """Propagate the state to ``t_end`` [s]; return ``(status, rows written)``.

    See :class:`ExactStepper` for the tuples.  The kernel returns early (status
    :data:`STATUS_NEED_MODE` or :data:`STATUS_LOG_FULL`) with a consistent state
    whenever it needs a mode that is not built yet or a fresh event log; the
    caller provides it and calls again.  Its scratch arrays come from the caller.

    The working vector ``z = [x, Re q, Im q, 1]`` (the state, the harmonic phasors and
    the constant) is what the whole-step matrices multiply; the state ``x`` lives in
    it while the kernel runs and is copied out whenever it returns.

    Its arrays are borrowed (:func:`rattle_sim.jit.borrowed`): every helper call and
    array variable would otherwise cost atomic reference counts, a sixth of an
    event-heavy run.
    """
    model = borrowed(model)
    table = borrowed(table)
    load = borrowed(load)
    state = borrowed(state)
    out = borrowed(out)
    scratch = borrowed(scratch)
    (mobility, engine_gain, damping, nbp, bp, stiffness, offset, friction, gated, has_state,
     stride, drag_accel, state_index) = model
    (lookup, a, b0, bd, be, fx, fb0, fbd, fe, c, f0, xr, xi, fxr, fxi, kloc, krem, stuck,
     visits, ft, flow, ac, resp, ftv, flowv, acv, respv, gpwv) = table
    (excitation, rotr, roti, kh, steps, icfg, hpwv) = load
    (x_io, fs, ist, pieces, states, at_bp, band) = state
    (rows, counters, log) = out
    width = rows.shape[1]
    flat_rows = rows.reshape(rows.shape[0] * width)
    rot_stride = rotr.shape[1]
    rotr_flat = rotr.reshape(rotr.shape[0] * rot_stride)
    roti_flat = roti.reshape(roti.shape[0] * rot_stride)
    n = pieces.shape[0]
    d = 2 * n
    t_mean = excitation[0]
    omega = excitation[1]
    nh = int(excitation[2])
    h = steps[0]
    dt = steps[2]
    nsub = icfg[0]
    ncoarse = icfg[1]
    log_on = icfg[2]
    max_events = icfg[3]
    # the padded column-major matrices (see rattle_sim.solve.modes): offsets in the flat views
    capacity = ft.shape[1]
    rp = ft.shape[3]
    ft_block = ft.shape[2] * rp
    dp = flow.shape[4]
    flow_block = (GRID + 1) * (d + 1) * dp
    ac_block = (d + 1) * dp
    resp_block = resp.shape[1] * dp
    n_cols = d + 2 * nh + 1
    # scratch, allocated by the caller
    (fscratch, iscratch, work_a) = scratch
    guards = d + 3 * count_states(state_index)
    n_rows_ft = guards + 2 * n
    nq = max(nh, 1)
    aug = max(dp, d + 1)
    # (each slice starts a cache line, as the scratch does: a vector load or store split
    # across two lines costs two, and a split store is not forwarded to the loads after it)
    cut = 0
    y, cut = _take(fscratch, cut, rp)
    yp, cut = _take(fscratch, cut, rp)           # the cruise's last step (its rows)
    slots, cut = _take(fscratch, cut, 2 * rp)    # the cruise's last step and its next, in turn
    zv, cut = _take(fscratch, cut, d + 2 * nq + 1)
    w, cut = _take(fscratch, cut, aug)
    v, cut = _take(fscratch, cut, aug)
    u, cut = _take(fscratch, cut, aug)
    s2, cut = _take(fscratch, cut, aug)
    p, cut = _take(fscratch, cut, aug)
    d1, cut = _take(fscratch, cut, aug)
    x1, cut = _take(fscratch, cut, aug)
    g_lo, cut = _take(fscratch, cut, rp)         # the cruise's bounds of each guard row
    g_hi, cut = _take(fscratch, cut, rp)
    g_mask, cut = _take(fscratch, cut, rp)       # 1 on the rate rows of the cruise's guards
    g_signs, cut = _take(fscratch, cut, 3 * n)
    g_edges, cut = _take(fscratch, cut, 3 * n)
    xdot, cut = _take(fscratch, cut, d)
    acc1, cut = _take(fscratch, cut, n)
    f_1, cut = _take(fscratch, cut, n)
    dl1, cut = _take(fscratch, cut, n)
    acc0, cut = _take(fscratch, cut, n)
    f_0, cut = _take(fscratch, cut, n)
    dl0, cut = _take(fscratch, cut, n)
    forces, cut = _take(fscratch, cut, n)
    accel, cut = _take(fscratch, cut, n)
    work_b, cut = _take(fscratch, cut, n)
    qir, cut = _take(fscratch, cut, nq)
    qii, cut = _take(fscratch, cut, nq)
    q1, cut = _take(fscratch, cut, 2 * nq)       # the phasors at the step's target time
    qe, cut = _take(fscratch, cut, 2 * nq)       # the phasors at an event
    hr, cut = _take(fscratch, cut, nq)
    hi_, cut = _take(fscratch, cut, nq)
    kp = TAYLOR_ROWS
    coef, cut = _take(fscratch, cut, kp + 1)     # a guard's polynomial, and scratch for it
    hcoef, cut = _take(fscratch, cut, kp)
    zh, cut = _take(fscratch, cut, 2 * nq)
    g_block = d * kp                      # a guard row's Taylor table in gpwv
    if cut > fscratch.shape[0] or iscratch.shape[0] < 17 * n + 3 or ft.shape[3] < n_rows_ft \
            or dp < d or ft.shape[2] < n_cols:
        return STATUS_SCRATCH, 0
    x = zv[0:d]
    qr = zv[d:d + nh]
    qi = zv[d + nh:d + 2 * nh]
    q = zv[d:d + 2 * nh]
    q1r = q1[0:nh]
    q1i = q1[nh:2 * nh]
    qer = qe[0:nh]
    qei = qe[nh:2 * nh]
    zv[d + 2 * nh] = 1.0
    w[d] = 1.0
    for k in range(d):
        x[k] = x_io[k]
    for k in range(n):
        dl0[k] = 0.0
        dl1[k] = 0.0
    gtypes = iscratch[0:3 * n + 1]
    gcoup = iscratch[3 * n + 1:6 * n + 2]
    graze = iscratch[6 * n + 2:9 * n + 3]
    stuckv = iscratch[9 * n + 3:10 * n + 3]
    index = iscratch[10 * n + 3:11 * n + 3]
    g_rows = iscratch[11 * n + 3:17 * n + 3]   # the cruise guards' value and rate rows
    n_rows = 0
    t = fs[0]
    code = ist[I_CODE]
    m = lookup[code]
    if m < 0:
        return STATUS_NEED_MODE, 0
    # grid position
    i = int(math.floor(t / h + GRID_SNAP))
    if abs(t - i * h) <= GRID_SNAP * h:
        t = i * h
    _phasors(excitation, i * h, qir, qii)
    _rotate(qir, qii, omega, t - i * h, nh, qr, qi)
    hh, dhh = _harmonic(qr, qi, omega, nh)
    matvec_inline(respv, m * resp_block, dp, q, 0, 2 * nh, p, 0, d)
    for k in range(d):
        w[k] = x[k] - p[k]
    w_valid = True
    target_ready = False
    have_y = False
    _outputs(m, x, hh, dhh, t_mean, mobility, engine_gain, drag_accel, fx, f0, fe, stuck,
             xdot, acc0, f_0, dl0)
    k_next = ist[I_KNEXT]
    if record and t == i * h and i % nsub == 0 and i // nsub == k_next and n_rows < \
            rows.shape[0]:
        rows[n_rows, 0] = k_next * dt
        for k in range(n):
            rows[n_rows, 1 + k] = x[k]
            rows[n_rows, 1 + n + k] = x[n + k]
            rows[n_rows, 1 + 2 * n + k] = acc0[k]
            rows[n_rows, 1 + 3 * n + k] = f_0[k]
        n_rows += 1
        k_next += 1
    i_end = int(math.floor(t_end / h + GRID_SNAP))
    i_anchor = (i // ANCHOR_STEPS + 1) * ANCHOR_STEPS
    nominal = -1.0
    status = STATUS_DONE
    events_in_step = 0
    while True:
        # the next stop: a grid time (one fine or one coarse step on), or t_end
        level = 0
        s = 1
        if not record and ncoarse > 1 and i + ncoarse <= i_end:
            level = 1
            s = ncoarse
        span = steps[level]
        partial = i + s > i_end
        t_target = t_end if partial else (i + s) * h
        if partial and t_end - t <= GRID_SNAP * h:
            # t_end is this grid time but for rounding: the state stays at the grid time
            # (the next call resumes on the grid), the stepper reports t_end
            nominal = t_end
            break
        if not partial and t >= t_target:
            # arrived on the grid
            t = t_target
            i += s
            counters[C_STEPS if level == 0 else C_COARSE] += 1
            events_in_step = 0
            target_ready = False
            if i >= i_anchor:
                # re-anchor the phasors on exact trigonometry
                _phasors(excitation, i * h, qr, qi)
                w_valid = False
                i_anchor = (i // ANCHOR_STEPS + 1) * ANCHOR_STEPS
            finite = True
            for k in range(d):
                if not math.isfinite(x[k]):
                    finite = False
            if not finite:
                ist[I_INFO] = m
                status = STATUS_NONFINITE
                break
            if record and i % nsub == 0 and i // nsub >= k_next and n_rows < rows.shape[0] \
                    and (i // nsub) * dt <= t_end:
                # (a sample whose time rounds past t_end comes first in the next call, as
                # the dopri5 engine does)
                k_next = i // nsub
                rows[n_rows, 0] = k_next * dt
                for k in range(n):
                    rows[n_rows, 1 + k] = x[k]
                    rows[n_rows, 1 + n + k] = x[n + k]
                    rows[n_rows, 1 + 2 * n + k] = acc0[k]
                    rows[n_rows, 1 + 3 * n + k] = f_0[k]
                n_rows += 1
                k_next += 1
            continue
        if t == i * h and not partial:
            # Cruise: whole steps while no guard fires, the common case, written out here.
            # One SIMD product with the mode's whole-step matrix per step (the state, the
            # guard rows, and where recorded the accelerations and forces), the forcing
            # columns first and the last step's state last.  The two steps' rows take
            # turns in ``slots`` (no copies).  Every active guard bounds a row of the
            # product: one vector test of the rows against their bounds (and finiteness);
            # where a guard's rate row changes sign, the cubic grazing test on that guard.
            # It stops at a step where a guard fires or the cubic test suspects a crossing,
            # and hands that step's product (y) and the last one's rows (yp) to the event
            # handling.
            i_stop = min(i_end, i_anchor)
            i_stop = i + ((i_stop - i) // s) * s
            i_was = i
            ft_base = (level * capacity + m) * ft_block
            blocked = False
            n_rows_cruise = n_rows_ft if record else guards
            n_guards = 0
            cur = 0
            nxt = rp
            for k in range(rp):
                g_lo[k] = -math.inf
                g_hi[k] = math.inf
                g_mask[k] = 0.0
            for jj in range(n):
                g = d + 3 * state_index[jj]
                if stuck[m, jj]:
                    slots[cur + g] = acc0[jj]
                    slots[cur + g + 1] = f_0[jj]
                    slots[cur + g + 2] = dl0[jj]
                    n_guards = _add_guard(g_rows, g_signs, g_edges, g_lo, g_hi, g_mask, n_guards,
                                          g + 1, g + 2, 1.0, band[jj, 1])
                    n_guards = _add_guard(g_rows, g_signs, g_edges, g_lo, g_hi, g_mask, n_guards,
                                          g + 1, g + 2, -1.0, band[jj, 0])
                    continue
                if nbp[jj] > 0:
                    pc = pieces[jj]
                    if pc < nbp[jj]:
                        n_guards = _add_guard(g_rows, g_signs, g_edges, g_lo, g_hi, g_mask,
                                              n_guards, jj, n + jj, 1.0, bp[jj, pc])
                    if pc > 0:
                        n_guards = _add_guard(g_rows, g_signs, g_edges, g_lo, g_hi, g_mask,
                                              n_guards, jj, n + jj, -1.0, bp[jj, pc - 1])
                if has_state[jj]:
                    slots[cur + g] = acc0[jj]
                    n_guards = _add_guard(g_rows, g_signs, g_edges, g_lo, g_hi, g_mask, n_guards,
                                          n + jj, g, -1.0 if states[jj] == SLIP_POS else 1.0,
                                          0.0)
            copy(x, 0, slots, cur, d)
            while i + s <= i_stop:
                matvec_split(ftv, ft_base, rp, slots, cur, d, zv, d, n_cols - d, slots, nxt,
                             n_rows_cruise)
                # (a non-finite state is outside too: the general step below stops the run)
                if outside(slots, nxt, g_lo, g_hi, guards):
                    blocked = True
                    break
                if sign_flips(slots, nxt, slots, cur, g_mask, guards):
                    # a rate row changed sign: the cubic test on the guards that rose, then fell
                    for k in range(n_guards):
                        sign = g_signs[k]
                        edge = g_edges[k]
                        value = g_rows[2 * k]
                        rate = g_rows[2 * k + 1]
                        r0 = sign * slots[cur + rate]
                        r1 = sign * slots[nxt + rate]
                        if r0 > 0.0 and r1 < 0.0 and graze_suspected(
                                sign * (slots[cur + value] - edge), r0,
                                sign * (slots[nxt + value] - edge), r1, span):
                            blocked = True
                            break
                    if blocked:
                        break
                # accept: the phasors one step on, then the slots change roles
                rotate(zv, d, nh, rotr_flat, roti_flat, level * rot_stride)
                cur, nxt = nxt, cur
                i += s
                if record:
                    # (no integer division where every step is a sample, the common case)
                    sample = i if nsub == 1 else (i // nsub if i % nsub == 0 else -1)
                    if sample >= k_next and n_rows < rows.shape[0] and sample * dt <= t_end:
                        k_next = sample
                        base = n_rows * width
                        flat_rows[base] = k_next * dt
                        copy(slots, cur, flat_rows, base + 1, d)
                        copy(slots, cur + guards, flat_rows, base + 1 + d, 2 * n)
                        n_rows += 1
                        k_next += 1
            copy(slots, cur, yp, 0, rp)
            copy(yp, 0, x, 0, d)
            if blocked:
                copy(slots, nxt, y, 0, rp)
            if i > i_was:
                # the rows of the last step taken: the state's accelerations and forces
                for jj in range(n):
                    if state_index[jj] >= 0:
                        g = d + 3 * state_index[jj]
                        acc0[jj] = yp[g]
                        f_0[jj] = yp[g + 1]
                        dl0[jj] = yp[g + 2]
                if record:
                    copy(yp, guards, acc0, 0, n)
                    copy(yp, guards + n, f_0, 0, n)
            taken = (i - i_was) // s
            counters[C_PRODUCTS] += taken + (1 if blocked else 0)
            counters[C_STEPS if level == 0 else C_COARSE] += taken
            if i > i_was:
                t = i * h
                w_valid = False
                target_ready = False
                events_in_step = 0
                if i >= i_anchor:
                    _phasors(excitation, i * h, qr, qi)
                    i_anchor = (i // ANCHOR_STEPS + 1) * ANCHOR_STEPS
            if not blocked:
                if i > i_was:
                    continue
                # no whole step fits before the anchor or t_end: the general step below
            else:
                # the step from i to i + s: its product is in y (all rows where recorded)
                have_y = record
                t_target = (i + s) * h
        tau = t_target - t
        fast = t == i * h and not partial
        if fast:
            # one product with the whole-step matrix: end state, accelerations, forces
            if not have_y:
                matvec_inline(ftv, (level * capacity + m) * ft_block, rp, zv, 0, n_cols, y, 0,
                              n_rows_ft)
                counters[C_PRODUCTS] += 1
            have_y = False
            for k in range(d):
                x1[k] = y[k]
            for k in range(n):
                acc1[k] = y[guards + k]
                f_1[k] = y[guards + n + k]
                dl1[k] = y[d + 3 * state_index[k] + 2] if state_index[k] >= 0 else 0.0
            _rotate_by(qr, qi, rotr, roti, level, nh, q1r, q1i)
            target_ready = True
        else:
            if not w_valid:
                matvec_inline(respv, m * resp_block, dp, q, 0, 2 * nh, p, 0, d)
                counters[C_PRODUCTS] += 1
                for k in range(d):
                    w[k] = x[k] - p[k]
                w_valid = True
            counters[C_PRODUCTS] += _flow(flowv, acv, (level * capacity + m) * flow_block,
                                          m * ac_block, dp, d, w, tau, span, krem[level, m],
                                          v, u, s2)
            if not target_ready:
                _rotate(qr, qi, omega, tau, nh, q1r, q1i)
                target_ready = True
            h1, dh1 = _harmonic(q1r, q1i, omega, nh)
            matvec_inline(respv, m * resp_block, dp, q1, 0, 2 * nh, p, 0, d)
            counters[C_PRODUCTS] += 1
            for k in range(d):
                x1[k] = v[k] + p[k]
            _outputs(m, x1, h1, dh1, t_mean, mobility, engine_gain, drag_accel, fx, f0, fe,
                     stuck, xdot, acc1, f_1, dl1)
        # guards at the end of the step, and the grazing test inside it
        ng = 0
        for j in range(n):
            if stuck[m, j]:
                lo = band[j, 0]
                hi = band[j, 1]
                if f_1[j] > hi:
                    gtypes[ng] = ev.GUARD_BAND_HI
                    graze[ng] = 0
                elif f_1[j] < lo:
                    gtypes[ng] = ev.GUARD_BAND_LO
                    graze[ng] = 0
                elif graze_suspected(f_0[j] - hi, dl0[j], f_1[j] - hi, dl1[j], tau):
                    gtypes[ng] = ev.GUARD_BAND_HI
                    graze[ng] = 1
                elif graze_suspected(lo - f_0[j], -dl0[j], lo - f_1[j], -dl1[j], tau):
                    gtypes[ng] = ev.GUARD_BAND_LO
                    graze[ng] = 1
                else:
                    continue
                gcoup[ng] = j
                ng += 1
                continue
            if nbp[j] > 0:
                pc = pieces[j]
                if pc < nbp[j]:
                    hi = bp[j, pc]
                    fired = x1[j] > hi
                    if fired or graze_suspected(x[j] - hi, x[n + j], x1[j] - hi, x1[n + j],
                                                tau):
                        gtypes[ng] = ev.GUARD_HI
                        gcoup[ng] = j
                        graze[ng] = 0 if fired else 1
                        ng += 1
                if pc > 0:
                    lo = bp[j, pc - 1]
                    fired = x1[j] < lo
                    if fired or graze_suspected(lo - x[j], -x[n + j], lo - x1[j], -x1[n + j],
                                                tau):
                        gtypes[ng] = ev.GUARD_LO
                        gcoup[ng] = j
                        graze[ng] = 0 if fired else 1
                        ng += 1
            if has_state[j]:
                sg = -1.0 if states[j] == SLIP_POS else 1.0
                fired = sg * x1[n + j] > 0.0
                if fired or graze_suspected(sg * x[n + j], sg * acc0[j], sg * x1[n + j],
                                            sg * acc1[j], tau):
                    gtypes[ng] = ev.GUARD_RATE
                    gcoup[ng] = j
                    graze[ng] = 0 if fired else 1
                    ng += 1
        tau_event = -1.0
        which = -1
        if ng > 0:
            if not w_valid:
                matvec_inline(respv, m * resp_block, dp, q, 0, 2 * nh, p, 0, d)
                counters[C_PRODUCTS] += 1
                for k in range(d):
                    w[k] = x[k] - p[k]
                w_valid = True
            # d1 = A w + c at the step's start
            matvec_inline(acv, m * ac_block, dp, w, 0, d + 1, d1, 0, d)
            counters[C_PRODUCTS] += 1
            degree = max(kloc[level, m], kh[level])
            for gidx in range(ng):
                gtype = gtypes[gidx]
                j = gcoup[gidx]
                if gtype == ev.GUARD_HI or gtype == ev.GUARD_LO:
                    sign = 1.0 if gtype == ev.GUARD_HI else -1.0
                    edge = bp[j, pieces[j]] if gtype == ev.GUARD_HI else bp[j, pieces[j] - 1]
                    g0 = sign * (x[j] - edge)
                    row = j
                    for k in range(nh):
                        hr[k] = xr[m, k, j]
                        hi_[k] = xi[m, k, j]
                elif gtype == ev.GUARD_RATE:
                    sign = -1.0 if states[j] == SLIP_POS else 1.0
                    g0 = sign * x[n + j]
                    row = n + j
                    for k in range(nh):
                        hr[k] = xr[m, k, n + j]
                        hi_[k] = xi[m, k, n + j]
                else:
                    sign = 1.0 if gtype == ev.GUARD_BAND_HI else -1.0
                    g0 = f_0[j] - band[j, 1] if gtype == ev.GUARD_BAND_HI else \
                        band[j, 0] - f_0[j]
                    row = d + j
                    for k in range(nh):
                        hr[k] = fxr[m, k, j]
                        hi_[k] = fxi[m, k, j]
                guard_polynomial(coef, degree, gpwv, (m * (d + n) + row) * g_block, kp, d1, d, g0,
                                 sign, qr, qi, hr, hi_, nh, hpwv, zh, hcoef)
                counters[C_POLYNOMIALS] += 1
                root = first_crossing(coef, degree, tau)
                if root >= 0.0 and (which < 0 or root < tau_event):
                    tau_event = root
                    which = gidx
            if which < 0:
                counters[C_FALSE_ALARMS] += 1
        if which < 0:
            # no event: accept the step (the grid bookkeeping follows at the loop's top)
            t = t_target
            for k in range(d):
                x[k] = x1[k]
            if not fast:
                for k in range(d):
                    w[k] = v[k]
            w_valid = not fast
            for k in range(2 * nh):
                q[k] = q1[k]
            target_ready = False
            for k in range(n):
                acc0[k] = acc1[k]
                f_0[k] = f_1[k]
                dl0[k] = dl1[k]
            if partial:
                break
            continue
        # an event at t + tau_event: land there, switch, finish the step in the new mode
        gtype = gtypes[which]
        j = gcoup[which]
        if tau_event >= tau:
            tau_event = tau
            for k in range(d):
                x[k] = x1[k]
            for k in range(2 * nh):
                q[k] = q1[k]
        else:
            counters[C_PRODUCTS] += _flow(flowv, acv, (level * capacity + m) * flow_block,
                                          m * ac_block, dp, d, w, tau_event, span,
                                          krem[level, m], v, u, s2)
            _rotate(qr, qi, omega, tau_event, nh, qer, qei)
            matvec_inline(respv, m * resp_block, dp, qe, 0, 2 * nh, p, 0, d)
            counters[C_PRODUCTS] += 1
            for k in range(d):
                x[k] = v[k] + p[k]
            for k in range(2 * nh):
                q[k] = qe[k]
        t = t_target if tau_event >= tau else min(t + tau_event, t_target)
        hh, dhh = _harmonic(qr, qi, omega, nh)
        code_before = code
        kind = _switch(gtype, j, x, t_mean + hh, h, model, pieces, states, at_bp, band, stuckv,
                       forces, accel, work_a, work_b, index)
        any_stuck = False
        for k in range(n):
            if has_state[k] and states[k] == STICK:
                any_stuck = True
        if any_stuck:  # a switch may move every constraint force: re-check the bands
            _settle(x, t_mean + hh, model, pieces, states, at_bp, band, stuckv, forces, accel,
                    work_a, work_b, index, counters)
        counters[kind] += 1
        if graze[which]:
            counters[ev.EV_GRAZE] += 1
        code = _encode(pieces, states, has_state, stride)
        ist[I_CODE] = code
        events_in_step += 1
        if log_on:
            r = ist[I_LOG]
            if r < log.shape[0]:
                log[r, 0] = t
                log[r, 1] = kind
                log[r, 2] = j
                log[r, 3] = code_before
                log[r, 4] = code
                for k in range(d):
                    log[r, LOG_FIXED + k] = x[k]
                ist[I_LOG] = r + 1
        if events_in_step > max_events:
            ist[I_INFO] = code
            ist[I_INFO2] = gtype * 1000 + j
            status = STATUS_CHATTER
            break
        m = lookup[code]
        if m < 0 or (log_on and ist[I_LOG] >= log.shape[0]):
            status = STATUS_NEED_MODE if m < 0 else STATUS_LOG_FULL
            break
        visits[m] += 1
        matvec_inline(respv, m * resp_block, dp, q, 0, 2 * nh, p, 0, d)
        counters[C_PRODUCTS] += 1
        for k in range(d):
            w[k] = x[k] - p[k]
        w_valid = True
        if t >= t_target:
            target_ready = False
        _outputs(m, x, hh, dhh, t_mean, mobility, engine_gain, drag_accel, fx, f0, fe, stuck,
                 xdot, acc0, f_0, dl0)
        if partial and t >= t_end:
            break
    for k in range(d):
        x_io[k] = x[k]
    fs[0] = t
    fs[1] = nominal if nominal >= 0.0 else t
    ist[I_STEP] = i
    ist[I_KNEXT] = k_next
    return status, n_rows


def static_point(scenario) -> np.ndarray:
    """Return the exact piecewise-linear static state [delta_s, 0] of a scenario.

    Each law's pieces are inverted at the scenario's static forces (the smoothed
    law's static deflections differ from these by less than a smoothing width).
    """
    deflections = [c.law.pieces().deflection(f, field=f'couplings.{c.name}')
                   for c, f in zip(scenario.driveline.couplings, scenario.static_forces)]
    return np.concatenate((np.array(deflections, dtype=float), np.zeros(scenario.model.n)))


class ExactStepper:
    """The exact event-driven engine's stepper (``--engine exact``).

    It holds the relative state, the current mode and its configuration (pieces,
    friction states, friction bands), and the table of modes visited.  Rows follow
    :class:`rattle_sim.solve.trace.SampleLayout` at the uniform output rate.

    :param scenario: the resolved scenario
    :param options: :class:`rattle_sim.solve.engines.EngineOptions` (``sample_rate_hz``;
        ``compiled`` False runs the kernels as Python, slowly)
    :param record_events: keep a log of every event (time, kind, coupling, modes,
        state), read with :meth:`event_log`
    :ivar static: the scenario's static point [delta_s, 0] the stepper started from,
        shape (2n,)
    """

    #: Engine name, as ``--engine`` spells it.
    name = 'exact'

    #: Rows the event log holds between drains.
    LOG_CAPACITY = 4096

    def __init__(self, scenario, options, *, record_events: bool = False) -> None:
        self.scenario = scenario
        self.model = scenario.model
        self.layout = SampleLayout.from_driveline(scenario.driveline)
        self.data = PiecewiseData.from_model(scenario.model)
        self.sample_dt = 1.0 / float(options.sample_rate_hz)
        # the fastest motion: the stiffest mode or the highest engine harmonic
        excitation = np.asarray(scenario.excitation, dtype=float)
        radius = max(spectral_step_bound(self.data), excitation[2] * abs(excitation[1]))
        self.nsub = max(1, int(math.ceil(radius * self.sample_dt / RHO_FINE)))
        self.h = self.sample_dt / self.nsub
        self.ncoarse = max(1, int(RHO_COARSE / max(radius * self.h, 1e-300)))
        self.ncoarse = min(self.ncoarse, 1 << 20)
        self.coarse_enabled = self.ncoarse > 1
        self.steps = np.array([self.h, self.h * self.ncoarse, self.sample_dt])
        self.table = ModeTable(self.data, self.steps[:2])
        self.compiled = bool(getattr(options, 'compiled', True))
        self._kernel = advance_kernel if self.compiled else getattr(
            advance_kernel, 'py_func', advance_kernel)
        self.counts = np.zeros(C_SIZE, dtype=np.int64)
        self.ist = np.zeros(I_SIZE, dtype=np.int64)
        self.fs = np.zeros(2)
        n = self.data.n
        self.pieces = np.zeros(n, dtype=np.int64)
        self.states = np.zeros(n, dtype=np.int64)
        self.at_bp = np.full(n, -1, dtype=np.int64)
        self.band = np.zeros((n, 2))
        self.record_events = bool(record_events)
        self.log = np.zeros((self.LOG_CAPACITY if record_events else 1, LOG_FIXED + 2 * n))
        self._events = []
        self.static = static_point(scenario)
        self.x = self.static.copy()
        self.wall_build_s = 0.0
        self.excitation = None
        self.drag_accel = None
        self.set_load(scenario.excitation, scenario.drag_accel, _initial=True)

    # the stepper interface ------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Return the simulated time [s]: the ``t_end`` of the last advance.

        The state itself may sit at the grid time that ``t_end`` rounds to (within 1e-9
        of a step), so that the next advance resumes exactly on the output grid.
        """
        return float(self.fs[1])

    @property
    def y(self) -> np.ndarray:
        """Return the state [delta, rate] (a copy; change it with :meth:`set_state`)."""
        return self.x.copy()

    @property
    def sample_rate_hz(self) -> float:
        """Return the output sample rate [Hz]."""
        return 1.0 / self.sample_dt

    def set_state(self, y: np.ndarray) -> None:
        """Replace the mechanical state [delta, rate] at the current time.

        The configuration follows from it: pieces from the deflections, a friction
        coupling at rest sticks if its constraint force allows.
        """
        y = np.asarray(y, dtype=float)
        if y.shape != self.x.shape or not np.all(np.isfinite(y)):
            msg = f'the state needs {self.x.shape[0]} finite entries'
            raise ValueError(msg)
        self.x[:] = y
        self.ist[I_CODE] = initialize(self.x, self._torque(), self._model(), self.pieces,
                                      self.states, self.at_bp, self.band, self.counts)

    def set_load(self, excitation: np.ndarray, drag_accel: np.ndarray, *,
                 _initial: bool = False) -> None:
        """Change the engine excitation and drags from the current time on.

        The mechanical state is carried over; the forcing part (each mode's harmonic
        response) is re-seeded at the current time; stuck couplings are re-checked.
        """
        excitation = np.ascontiguousarray(excitation, dtype=float).ravel()
        drag_accel = np.ascontiguousarray(drag_accel, dtype=float).ravel()
        if drag_accel.shape != (self.data.n,):
            msg = f'drag_accel needs {self.data.n} entries, got {drag_accel.shape}'
            raise ValueError(msg)
        if not (np.all(np.isfinite(excitation)) and np.all(np.isfinite(drag_accel))):
            raise SimulationError('the engine load is not finite')
        if (not _initial and np.array_equal(excitation, self.excitation)
                and np.array_equal(drag_accel, self.drag_accel)):
            return
        nh = int(excitation[2])
        self.table.ensure_harmonics(nh)
        self.excitation = excitation
        self.drag_accel = drag_accel
        omega = excitation[1]
        k = np.arange(1, max(nh, 1) + 1)
        angles = np.outer(self.steps[:2], k * omega)
        self.rotr = np.ascontiguousarray(np.cos(angles))
        self.roti = np.ascontiguousarray(np.sin(angles))
        try:
            fine = taylor_terms(max(nh, 1) * abs(omega) * self.steps[0])
        except SimulationError:
            msg = (f'{nh} harmonics of {abs(omega) / (2 * math.pi):.4g} Hz are too fast for '
                   f'the output rate of {self.sample_rate_hz:g} Hz; raise the sample rate')
            raise SimulationError(msg) from None
        try:
            coarse = taylor_terms(max(nh, 1) * abs(omega) * self.steps[1])
            self.coarse_enabled = self.ncoarse > 1
        except SimulationError:  # too many harmonics for the coarse step: fine steps only
            coarse, self.coarse_enabled = fine, False
        self.kh = np.array([fine, coarse], dtype=np.int64)
        self.harmonic_rows = ev.harmonic_taylor_table(omega, nh, TAYLOR_ROWS)
        self.table.refresh(excitation, drag_accel)
        if _initial:
            self.ist[I_CODE] = initialize(self.x, self._torque(), self._model(), self.pieces,
                                          self.states, self.at_bp, self.band, self.counts)
        else:
            self.counts[ev.EV_LOAD] += 1
            self.ist[I_CODE] = settle_config(self.x, self._torque(), self._model(),
                                             self.pieces, self.states, self.at_bp, self.band,
                                             self.counts)

    def row_capacity(self, t_end: float) -> int:
        """Return the most rows ``advance(t_end)`` can return (the size of an ``out``)."""
        k_next = int(self.ist[I_KNEXT])
        return max(int(math.floor(float(t_end) / self.sample_dt + 1e-9)) - k_next + 2, 1)

    def advance(self, t_end: float, *, record: bool = True,
                out: Union[np.ndarray, None] = None) -> np.ndarray:
        """Propagate to ``t_end`` [s] and return the new sample rows, shape (m, width).

        :param t_end: end time [s]
        :param record: False skips the output (and steps coarsely): the rows are empty
        :param out: a buffer for the rows, reused by a caller that reads them before the
            next advance (see :meth:`rattle_sim.solve.trace.SampleLayout.rows`); the rows
            returned are then a view of it
        :raises SimulationError: on chattering, a non-finite state or a failed exponential
        :raises ValueError: if ``out`` cannot hold :meth:`row_capacity` rows
        """
        t_end = float(t_end)
        if not t_end > self.t:
            return np.empty((0, self.layout.width))
        k_next = int(self.ist[I_KNEXT])
        rows = self.layout.rows(self.row_capacity(t_end) if record else 1, out)
        written = 0
        while True:
            model, table, load, state, scratch = self._arguments()
            status, count = self._kernel(t_end, record, model, table, load, state,
                                         (rows[written:], self.counts, self.log), scratch)
            written += count
            if status == STATUS_DONE:
                break
            if status == STATUS_NEED_MODE:
                start = time.perf_counter()
                self.table.add(int(self.ist[I_CODE]), self.excitation, self.drag_accel)
                self.wall_build_s += time.perf_counter() - start
                continue
            if status == STATUS_LOG_FULL:
                self._drain_log()
                continue
            self._fail(status)
        if self.record_events:
            self._drain_log()
        if not record:
            self.ist[I_KNEXT] = max(k_next, int(math.floor(t_end / self.sample_dt + 1e-9)) + 1)
        return rows[:written]

    def counters(self) -> dict:
        """Return the work done so far.

        Events by kind (in total and per simulated second), the modes visited, the
        matrix-vector products and the steps taken.
        """
        simulated = max(self.t, 1e-300)
        events = {kind: int(self.counts[i]) for i, kind in enumerate(ev.EVENT_KINDS)}
        return {
            'events': events,
            'events_per_s': {k: v / simulated for k, v in events.items()},
            'modes_visited': self.table.size,
            'modes': self.table.names(),
            'matrix_vector_products': int(self.counts[C_PRODUCTS]),
            'steps': int(self.counts[C_STEPS]), 'coarse_steps': int(self.counts[C_COARSE]),
            'guard_polynomials': int(self.counts[C_POLYNOMIALS]),
            'graze_false_alarms': int(self.counts[C_FALSE_ALARMS]),
            'mode_build_s': self.table.build_s,
        }

    def describe(self) -> dict:
        """Return the engine's settings (JSON-ready)."""
        return {'method': self.name, 'sample_rate_hz': self.sample_rate_hz,
                'step_s': self.h, 'coarse_step_s': float(self.steps[1]),
                'limit': 'sigma -> infinity (piecewise-linear laws)'}

    # introspection (issue: shooting and Floquet build on these) -----------------------------

    @property
    def mode_code(self) -> int:
        """Return the code of the current mode (see :mod:`rattle_sim.solve.modes`)."""
        return int(self.ist[I_CODE])

    def mode_name(self, code=None) -> str:
        """Return the readable name of a mode (the current one by default)."""
        return describe_mode(self.data, self.mode_code if code is None else int(code))

    def event_log(self) -> np.ndarray:
        """Return the events so far (with ``record_events``), one row per event.

        Columns: t [s], kind (index into :data:`rattle_sim.solve.events.EVENT_KINDS`),
        coupling, mode code before, mode code after, then the state [delta, rate] there.
        """
        self._drain_log()
        if not self._events:
            return np.empty((0, self.log.shape[1]))
        return np.vstack(self._events)

    # internals ------------------------------------------------------------------------------

    def _arguments(self) -> tuple:
        """Return the kernel's argument tuples, rebuilt only when an array changed."""
        key = (self.table.size, self.table.capacity, self.table.n_harmonics_capacity,
               id(self.excitation), id(self.drag_accel), self.coarse_enabled,
               ev.MAX_EVENTS_PER_STEP, self.record_events)
        if self.__dict__.get('_argument_key') != key:
            icfg = np.array([self.nsub, self.ncoarse if self.coarse_enabled else 1,
                             1 if self.record_events else 0, ev.MAX_EVENTS_PER_STEP],
                            dtype=np.int64)
            self._argument_cache = (
                self._model(), self.table.arrays(),
                (self.excitation, self.rotr, self.roti, self.kh, self.steps, icfg,
                 self.harmonic_rows.reshape(-1)),
                (self.x, self.fs, self.ist, self.pieces, self.states, self.at_bp, self.band),
                self._scratch())
            self._argument_key = key
        return self._argument_cache

    def _scratch(self) -> tuple:
        """Return the kernel's scratch arrays, sized for the current number of harmonics."""
        n = self.data.n
        nq = max(int(self.excitation[2]), 1)
        size = scratch_size(n, int(np.count_nonzero(self.data.has_state)), nq)
        if self.__dict__.get('_fscratch') is None or self._fscratch.shape[0] < size:
            self._fscratch = aligned_zeros(size)
            self._iscratch = np.zeros(17 * n + 3, dtype=np.int64)
            self._work = np.zeros((n, n))
        return (self._fscratch, self._iscratch, self._work)

    def _model(self) -> tuple:
        d = self.data
        return (d.mobility, d.engine_gain, d.damping, d.n_breakpoints, d.breakpoints,
                d.stiffness, d.offset, d.friction, d.gated, d.has_state, d.stride,
                self.drag_accel, d.state_index)

    def _torque(self) -> float:
        from rattle_sim.model.engine import engine_torque
        return float(engine_torque(self.fs[0], self.excitation))

    def _drain_log(self) -> None:
        count = int(self.ist[I_LOG])
        if count:
            self._events.append(self.log[:count].copy())
            self.ist[I_LOG] = 0

    def _fail(self, status: int) -> None:
        if status == STATUS_CHATTER:
            guard, coupling = divmod(int(self.ist[I_INFO2]), 1000)
            kind = ('lower edge', 'upper edge', 'slip rate', 'friction band (low)',
                    'friction band (high)')[guard]
            msg = (f'chattering at t = {self.t:.9f} s: more than {ev.MAX_EVENTS_PER_STEP} '
                   f'events in one step, the last at the {kind} guard of '
                   f'{self.data.names[coupling]} in mode {self.mode_name(self.ist[I_INFO])}')
        elif status == STATUS_NONFINITE:
            code = self.table.codes[int(self.ist[I_INFO])]
            msg = (f'the state became non-finite at t = {self.t:.9f} s in mode '
                   f'{self.mode_name(code)}')
        else:
            msg = f'the exact engine stopped with status {status} at t = {self.t:.9f} s'
        raise SimulationError(msg)
