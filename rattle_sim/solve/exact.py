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
``coarse`` steps of several output intervals, as exact as the fine ones.  With many
harmonics the cruise's fine steps take the forcing series
(:mod:`rattle_sim.solve.series`) instead of the whole-step matrix's harmonic columns.

The compiled kernel, :func:`advance_kernel`, drives named pieces, each inlined into it
before typing (:class:`rattle_sim.jit.Inlined`): the cruise over whole steps
(:func:`_cruise`), a single step's end (:func:`_step_end`), the events (:func:`_fired_guards`,
:func:`_first_event`, :func:`_land`, :func:`_switch_at`) and the record
(:func:`_record_due`, writing rows with :func:`rattle_sim.solve.trace.fill_row`).  Its
arrays come in NamedTuple bundles read by field name
(:class:`~rattle_sim.solve.modes.Couplings`, :class:`~rattle_sim.solve.modes.ModeArrays`,
:class:`Flat`, :class:`Forcing`, :class:`Grid`, :class:`EngineState`, :class:`Output`,
:class:`Scratch`); its vectors are slices of the scratch (:class:`Work`).
"""

import functools
import math
import time
from typing import NamedTuple

import numpy as np

from rattle_sim.errors import InputError, SimulationError
from rattle_sim.jit import borrowed, jitable, njit
from rattle_sim.model.engine import EXCITATION_COUNT, EXCITATION_OMEGA, unpack_excitation
from rattle_sim.model.motion import acceleration
from rattle_sim.solve import events as ev
from rattle_sim.solve.events import constraint_forces, first_crossing, graze_suspected
from rattle_sim.solve.events import guard_polynomial
from rattle_sim.solve.modes import count_states, Couplings, describe_mode, GRID, ModeArrays
from rattle_sim.solve.modes import ModeTable, PiecewiseData
from rattle_sim.solve.modes import SERIES_COLUMNS, SLIP_NEG, SLIP_POS, spectral_step_bound
from rattle_sim.solve.modes import STICK
from rattle_sim.solve.modes import TAYLOR_ROWS, taylor_terms
from rattle_sim.solve.series import ForcingSeries
from rattle_sim.solve.simd import aligned_zeros, copy, matvec_inline, matvec_split
from rattle_sim.solve.simd import outside, rotate, sign_flips
from rattle_sim.solve.stepper import Stepper
from rattle_sim.solve.trace import fill_row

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

#: The counters: the events by kind, then the kernel's work.
COUNTER_NAMES = ev.EVENT_KINDS + ('matrix_vector_products', 'steps', 'coarse_steps',
                                  'guard_polynomials', 'graze_false_alarms')

#: Indices of the counters after the event kinds.
C_PRODUCTS = COUNTER_NAMES.index('matrix_vector_products')
C_STEPS = COUNTER_NAMES.index('steps')
C_COARSE = COUNTER_NAMES.index('coarse_steps')
C_POLYNOMIALS = COUNTER_NAMES.index('guard_polynomials')
C_FALSE_ALARMS = COUNTER_NAMES.index('graze_false_alarms')
C_SIZE = len(COUNTER_NAMES)

#: Columns of an event-log row before the state: t, kind, coupling, code before, after.
LOG_FIXED = 5

#: A time within this fraction of a step of a grid time is on it (a caller's chunk ends
#: accumulate rounding: t + 1e-3 + 1e-3 ... drifts by 1e-14 s after a second).
GRID_SNAP = 1e-9

#: Float64 entries of a cache line: each scratch slice starts one (see :func:`_take`).
SCRATCH_ALIGN = 8

#: Grid steps between re-anchorings of the harmonic phasors on exact trigonometry.
ANCHOR_STEPS = 4096

#: The most guards of one coupling in a step: a free coupling's two piece edges and its
#: slip rate (a stuck one has the two edges of its friction band).
GUARDS_PER_COUPLING = 3


# --- the kernel's bundles ------------------------------------------------------------------
#
# The kernel takes its arrays in bundles, NamedTuples read by field name.  Across the
# Python boundary each goes as the plain tuple of its fields (``tuple(bundle)``), which
# the kernel wraps again: numba types a plain tuple of arrays per call in C, a NamedTuple
# in Python (2.3 times as long, some 25 us per call for the kernel's 50 arrays).

class Forcing(NamedTuple):
    """The load as the kernel reads it (see :meth:`ExactStepper.set_load`)."""

    #: packed excitation [T_M, Omega_p, n, C.., S..] (:mod:`rattle_sim.model.engine`)
    excitation: np.ndarray
    #: g_D, the drags' accelerations, shape (n,) [rad/s² or m/s²]
    drag_accel: np.ndarray
    #: exp(i k Omega h_l) of harmonic k over a step of level l, real and imaginary parts,
    #: shape (levels, max(nh, 1))
    rotation_r: np.ndarray
    rotation_i: np.ndarray
    #: Taylor terms of the harmonics over a step of each level, shape (levels,), int
    harmonic_terms: np.ndarray
    #: the harmonics' Taylor table, flat (:func:`rattle_sim.solve.events.harmonic_taylor_table`)
    harmonic_rows: np.ndarray
    #: the forcing series' table, flat, and its [first grid step, steps] (no steps: none)
    #: (:class:`rattle_sim.solve.series.ForcingSeries`)
    series: np.ndarray
    series_span: np.ndarray


class Flat(NamedTuple):
    """Flat views of the matrices that the SIMD products take (the table's, the rotations)."""

    #: :class:`rattle_sim.solve.modes.ModeArrays`' ``ft``, ``flow``, ``ac``, ``resp``, ``gpw``
    ft: np.ndarray
    flow: np.ndarray
    ac: np.ndarray
    resp: np.ndarray
    gpw: np.ndarray
    #: :class:`Forcing`'s ``rotation_r`` and ``rotation_i``
    rotation_r: np.ndarray
    rotation_i: np.ndarray
    #: the series matrices (``gt``)
    gt: np.ndarray


class Grid(NamedTuple):
    """The steps: their lengths and how they nest."""

    #: [fine step h, coarse step, output sample interval] [s]
    steps: np.ndarray
    #: fine steps per output sample
    nsub: int
    #: fine steps per coarse step (1: no coarse steps)
    ncoarse: int
    #: keep a log of every event
    log_events: bool
    #: the most events in one step before the run stops as chattering
    max_events: int


class EngineState(NamedTuple):
    """The engine's state, read and written in place by the kernel."""

    #: [delta, rate], shape (2n,) [rad or m, rad/s or m/s]
    x: np.ndarray
    #: [the state's time, the time reported (the t_end it rounds to)] [s]
    times: np.ndarray
    #: the integer state: I_STEP, I_KNEXT, I_CODE, I_INFO, I_INFO2, I_LOG
    ints: np.ndarray
    #: each coupling's piece, shape (n,), int
    pieces: np.ndarray
    #: each coupling's friction state (SLIP_POS, SLIP_NEG or STICK), shape (n,), int
    states: np.ndarray
    #: the breakpoint a held coupling sits on, or -1, shape (n,), int
    at_bp: np.ndarray
    #: each stuck coupling's friction band [lo, hi], shape (n, 2) [N·m or N]
    band: np.ndarray


class Output(NamedTuple):
    """What the kernel writes out."""

    #: the sample rows (:class:`rattle_sim.solve.trace.SampleLayout`)
    rows: np.ndarray
    #: the events by kind, then the C_* counters, int
    counters: np.ndarray
    #: the event log (LOG_FIXED columns, then the state), I_LOG rows in use
    log: np.ndarray


class Scratch(NamedTuple):
    """The kernel's scratch, allocated by the caller (see :func:`workspace_size`)."""

    #: float entries, starting a cache line
    floats: np.ndarray
    #: int entries
    ints: np.ndarray
    #: shape (n, n)
    work: np.ndarray


class Sizes(NamedTuple):
    """The kernel's sizes: the state, the harmonics and the padded matrices' blocks."""

    n: int
    d: int
    nh: int
    #: mode slots of the table
    capacity: int
    #: padded rows of a whole-step matrix's column (its stride)
    rp: int
    #: padded rows of a state column
    dp: int
    #: entries of one mode's whole-step matrix, cached fractions, [A | c] and responses
    ft_block: int
    flow_block: int
    ac_block: int
    resp_block: int
    #: columns of a whole-step matrix: z = [x, Re q, Im q, 1]
    n_cols: int
    #: rows of the state and the guard rows (where the outputs' rows start)
    guards: int
    #: rows of a whole-step matrix: the guards' rows, then every acceleration and force
    n_rows_ft: int
    #: entries of a level's harmonic rotations
    rot_stride: int
    #: entries of a guard row's Taylor table
    g_block: int
    #: entries of one mode's series matrix
    gt_block: int


class Work(NamedTuple):
    """The kernel's vectors, slices of its scratch (see :func:`_workspace`)."""

    #: a whole-step product's rows: the step that stopped a cruise
    y: np.ndarray
    #: the rows of the cruise's last step
    yp: np.ndarray
    #: the cruise's last step and its next, in turn
    slots: np.ndarray
    #: z = [x, Re q, Im q, 1], what the whole-step matrices multiply; views of it:
    #: the state x, the phasors q = [qr, qi]
    zv: np.ndarray
    x: np.ndarray
    qr: np.ndarray
    qi: np.ndarray
    q: np.ndarray
    #: [w, 1], the state without its harmonic response
    w: np.ndarray
    #: the flow's state, and its scratch
    v: np.ndarray
    u: np.ndarray
    s2: np.ndarray
    #: a harmonic response p(q)
    p: np.ndarray
    #: A w + c at a step's start
    d1: np.ndarray
    #: the state at the step's end
    x1: np.ndarray
    #: the cruise's bounds of each guard row, and 1 on the rate rows of its guards
    g_lo: np.ndarray
    g_hi: np.ndarray
    g_mask: np.ndarray
    #: the cruise's guards: sign and edge, and (int) their value and rate rows
    g_signs: np.ndarray
    g_edges: np.ndarray
    g_rows: np.ndarray
    #: the state's rate of change
    xdot: np.ndarray
    #: [accelerations, forces] at the step's start (out0) and end (out1), their views,
    #: and the stuck couplings' force rates
    out0: np.ndarray
    acc0: np.ndarray
    f_0: np.ndarray
    dl0: np.ndarray
    out1: np.ndarray
    acc1: np.ndarray
    f_1: np.ndarray
    dl1: np.ndarray
    #: the phasors at the grid step below the start
    qir: np.ndarray
    qii: np.ndarray
    #: the phasors at the step's target time (q1) and at an event (qe), and their views
    q1: np.ndarray
    q1r: np.ndarray
    q1i: np.ndarray
    qe: np.ndarray
    qer: np.ndarray
    qei: np.ndarray
    #: a guard row's harmonic responses
    hr: np.ndarray
    hi_: np.ndarray
    #: a guard's polynomial, and scratch for it
    coef: np.ndarray
    hcoef: np.ndarray
    zh: np.ndarray
    #: the guards that fired in a step (int): type, coupling, found by the grazing test
    gtypes: np.ndarray
    gcoup: np.ndarray
    graze: np.ndarray
    #: the scratch of constraint_forces
    constraint: ev.Constraint


@functools.lru_cache(maxsize=64)
def workspace_size(n: int, n_harmonics: int, dp: int, rp: int) -> tuple:
    """Return the float and int scratch entries the kernel's vectors take (:func:`_workspace`).

    :param n: couplings
    :param n_harmonics: harmonics
    :param dp: padded rows of a state column
    :param rp: padded rows of a whole-step matrix's column
    """
    empty = Scratch(np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((n, n)))
    _, floats, ints = _workspace(empty, n, n_harmonics, dp, rp)
    return floats, ints


# --- small kernels -------------------------------------------------------------------------

@jitable
def _take(scratch, cut, size):
    """Return the slice of ``size`` entries at ``cut`` and the next cache line's offset."""
    lines = (size + SCRATCH_ALIGN - 1) // SCRATCH_ALIGN
    return scratch[cut:cut + size], cut + lines * SCRATCH_ALIGN


@jitable(inline=True)
def _workspace(scratch, n, nh, dp, rp):
    """Return the kernel's vectors (:class:`Work`) and the float and int entries they take.

    Each float slice starts a cache line, as the scratch does: a vector load or store
    split across two lines costs two, and a split store is not forwarded to the loads
    after it.  Vectors that a SIMD product writes have room for its padded rows, and
    the state vectors one more entry (the 1 of an augmented product).  Slices past the
    end of a short scratch come out short (:func:`workspace_size` measures with none).
    """
    fs = scratch.floats
    d = 2 * n
    nq = max(nh, 1)
    aug = max(dp, d + 1)
    most = GUARDS_PER_COUPLING * n
    c = 0
    y, c = _take(fs, c, rp)
    yp, c = _take(fs, c, rp)
    slots, c = _take(fs, c, 2 * rp)
    zv, c = _take(fs, c, d + 2 * nq + 1)
    w, c = _take(fs, c, aug)
    v, c = _take(fs, c, aug)
    u, c = _take(fs, c, aug)
    s2, c = _take(fs, c, aug)
    p, c = _take(fs, c, aug)
    d1, c = _take(fs, c, aug)
    x1, c = _take(fs, c, aug)
    g_lo, c = _take(fs, c, rp)
    g_hi, c = _take(fs, c, rp)
    g_mask, c = _take(fs, c, rp)
    g_signs, c = _take(fs, c, most)
    g_edges, c = _take(fs, c, most)
    xdot, c = _take(fs, c, d)
    out1, c = _take(fs, c, 2 * n)
    dl1, c = _take(fs, c, n)
    out0, c = _take(fs, c, 2 * n)
    dl0, c = _take(fs, c, n)
    forces, c = _take(fs, c, n)
    accel, c = _take(fs, c, n)
    work_b, c = _take(fs, c, n)
    qir, c = _take(fs, c, nq)
    qii, c = _take(fs, c, nq)
    q1, c = _take(fs, c, 2 * nq)
    qe, c = _take(fs, c, 2 * nq)
    hr, c = _take(fs, c, nq)
    hi_, c = _take(fs, c, nq)
    coef, c = _take(fs, c, TAYLOR_ROWS + 1)
    hcoef, c = _take(fs, c, TAYLOR_ROWS)
    zh, c = _take(fs, c, 2 * nq)
    ints = scratch.ints
    k = 0
    gtypes = ints[k:k + most + 1]
    k += most + 1
    gcoup = ints[k:k + most + 1]
    k += most + 1
    graze = ints[k:k + most + 1]
    k += most + 1
    stuckv = ints[k:k + n]
    k += n
    index = ints[k:k + n]
    k += n
    g_rows = ints[k:k + 2 * most]
    k += 2 * most
    constraint = ev.Constraint(stuck=stuckv, forces=forces, accel=accel, work_a=scratch.work,
                               work_b=work_b, index=index)
    work = Work(y=y, yp=yp, slots=slots, zv=zv, x=zv[0:d], qr=zv[d:d + nh],
                qi=zv[d + nh:d + 2 * nh], q=zv[d:d + 2 * nh], w=w, v=v, u=u, s2=s2, p=p, d1=d1,
                x1=x1, g_lo=g_lo, g_hi=g_hi, g_mask=g_mask, g_signs=g_signs, g_edges=g_edges,
                g_rows=g_rows, xdot=xdot, out0=out0, acc0=out0[0:n], f_0=out0[n:2 * n],
                dl0=dl0, out1=out1, acc1=out1[0:n], f_1=out1[n:2 * n], dl1=dl1, qir=qir,
                qii=qii, q1=q1, q1r=q1[0:nh], q1i=q1[nh:2 * nh], qe=qe, qer=qe[0:nh],
                qei=qe[nh:2 * nh], hr=hr, hi_=hi_, coef=coef, hcoef=hcoef, zh=zh,
                gtypes=gtypes, gcoup=gcoup, graze=graze, constraint=constraint)
    return work, c, k


@jitable(inline=True)
def _sizes(couplings, table, n, nh, rot_stride):
    """Return the kernel's :class:`Sizes` for the couplings' and the table's arrays."""
    d = 2 * n
    rp = table.ft.shape[3]
    dp = table.flow.shape[4]
    guards = d + 3 * count_states(couplings.state_index)
    return Sizes(n=n, d=d, nh=nh, capacity=table.ft.shape[1], rp=rp, dp=dp,
                 ft_block=table.ft.shape[2] * rp, flow_block=(GRID + 1) * (d + 1) * dp,
                 ac_block=(d + 1) * dp, resp_block=table.resp.shape[1] * dp,
                 n_cols=d + 2 * nh + 1, guards=guards, n_rows_ft=guards + 2 * n,
                 rot_stride=rot_stride, g_block=d * TAYLOR_ROWS,
                 gt_block=table.gt.shape[1] * rp)


@jitable
def _phasors(excitation, t, qr, qi):
    """Set q_k = (C_k + i S_k) exp(i k Omega t) for every harmonic (exact trigonometry)."""
    _, omega, nh, cosines, sines = unpack_excitation(excitation, 0)
    for k in range(nh):
        phase = (k + 1) * omega * t
        c = math.cos(phase)
        s = math.sin(phase)
        ck = cosines[k]
        sk = sines[k]
        qr[k] = ck * c - sk * s
        qi[k] = ck * s + sk * c


@jitable(inline=True)
def _reanchor(excitation, i, h, qr, qi):
    """Set the phasors at grid step ``i`` on exact trigonometry; return the next anchor."""
    _phasors(excitation, i * h, qr, qi)
    return (i // ANCHOR_STEPS + 1) * ANCHOR_STEPS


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
def _rotate_by(qr, qi, rr, ri, base, nh, outr, outi):
    """Set out_k = q_k (rr_k + i ri_k), the cached rotation over a step (from ``base``)."""
    for k in range(nh):
        a = qr[k]
        b = qi[k]
        outr[k] = a * rr[base + k] - b * ri[base + k]
        outi[k] = a * ri[base + k] + b * rr[base + k]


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
def _outputs(m, x, h, dh, t_mean, couplings, table, drag_accel, xdot, accel, forces, dlam):
    """Evaluate a state's forces, accelerations and stuck force rates in mode ``m``.

    A free coupling's force is its piece's elastic line, gated damping and friction
    (two entries of its row ``fx`` plus ``f0``); a stuck coupling's is its constraint
    force (its whole row).  The accelerations are then ``g_E T_E + g_D - A f`` (zero for
    the stuck, :func:`rattle_sim.model.motion.acceleration`): the same rows the mode's
    system is built from.
    """
    fx, f0, fe, stuck = table.fx, table.f0, table.fe, table.stuck
    mobility, engine_gain = couplings.mobility, couplings.engine_gain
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
        accel[i] = 0.0 if stuck[m, i] else acceleration(mobility[i], engine_gain[i], torque,
                                                        drag_accel[i], forces)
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
def _finite(x, d):
    """Return True if the first ``d`` entries of ``x`` are finite."""
    finite = True
    for k in range(d):
        if not math.isfinite(x[k]):
            finite = False
    return finite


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
def _band(j, delta, piece, at_bp, couplings, band):
    """Set the friction band [lo, hi] of stuck coupling ``j`` (the hull across a held step)."""
    bp, stiffness = couplings.breakpoints, couplings.stiffness
    offset, friction = couplings.offset, couplings.friction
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


@jitable(inline=True)
def _mark_stuck(state, has_state, stuckv):
    """Set ``stuckv`` to 1 on the couplings that stick, 0 elsewhere."""
    states = state.states
    for i in range(stuckv.shape[0]):
        stuckv[i] = 1 if (has_state[i] and states[i] == STICK) else 0


@jitable
def _settle(x, torque, couplings, drag_accel, state, scratch, counters):
    """Release stuck couplings whose constraint force lies outside their band (worst first).

    :param state: the configuration (:class:`EngineState`'s pieces, states, at_bp, band)
    :param scratch: :func:`rattle_sim.solve.events.constraint_forces`'s
    """
    pieces, states, at_bp, band = state.pieces, state.states, state.at_bp, state.band
    stuckv, forces = scratch.stuck, scratch.forces
    n = pieces.shape[0]
    for _ in range(n + 1):
        _mark_stuck(state, couplings.has_state, stuckv)
        constraint_forces(x, torque, drag_accel, pieces, states, couplings, scratch)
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
def initialize(x, torque, couplings, drag_accel, state, counters):
    """Set the configuration of a state: pieces from deflections, Karnopp stick at rest.

    :param x: state [delta, rate], shape (2n,)
    :param torque: engine torque T_E at this time [N·m]
    :param couplings: the couplings' arrays (:class:`rattle_sim.solve.modes.Couplings`)
    :param drag_accel: g_D, shape (n,)
    :param state: the configuration, set in place (:class:`EngineState`)
    :return: the mode code
    """
    nbp, bp, has_state = couplings.n_breakpoints, couplings.breakpoints, couplings.has_state
    stiffness, offset = couplings.stiffness, couplings.offset
    pieces, states, at_bp = state.pieces, state.states, state.at_bp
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
                _band(j, x[j], pieces[j], at_bp[j], couplings, state.band)
        else:
            states[j] = 0
            at_bp[j] = -1
    return settle_config(x, torque, couplings, drag_accel, state, counters)


@njit
def settle_config(x, torque, couplings, drag_accel, state, counters):
    """Re-check every stuck coupling against its band (after a change of load); return the code."""
    n = state.pieces.shape[0]
    scratch = ev.Constraint(stuck=np.zeros(n, dtype=np.int64), forces=np.zeros(n),
                            accel=np.zeros(n), work_a=np.zeros((n, n)), work_b=np.zeros(n),
                            index=np.zeros(n, dtype=np.int64))
    _settle(x, torque, couplings, drag_accel, state, scratch, counters)
    return _encode(state.pieces, state.states, couplings.has_state, couplings.stride)


@jitable(inline=True)
def _switch(gtype, j, x, torque, span, couplings, drag_accel, state, scratch):
    """Apply the event of guard ``gtype`` on coupling ``j`` at state ``x``; return its kind."""
    bp, stiffness, offset = couplings.breakpoints, couplings.stiffness, couplings.offset
    gated, has_state = couplings.gated, couplings.has_state
    pieces, states, at_bp, band = state.pieces, state.states, state.at_bp, state.band
    stuckv, forces, accel = scratch.stuck, scratch.forces, scratch.accel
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
                _mark_stuck(state, has_state, stuckv)
                constraint_forces(x, torque, drag_accel, pieces, states, couplings, scratch)
                back = accel[j]
                if back * rate < 0.0 and 2.0 * abs(rate) < ev.HOLD_FRACTION * span * abs(back):
                    x[n + j] = 0.0
                    stuckv[j] = 1
                    constraint_forces(x, torque, drag_accel, pieces, states, couplings, scratch)
                    _band(j, x[j], new, b, couplings, band)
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
        _mark_stuck(state, has_state, stuckv)
        stuckv[j] = 1
        constraint_forces(x, torque, drag_accel, pieces, states, couplings, scratch)
        _band(j, x[j], pieces[j], -1, couplings, band)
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
def _flow(table, flat, sz, m, level, w, tau, span, v, u, s):
    """Set ``v = Phi(tau) w + Psi(tau) c_m`` of a mode for 0 <= tau <= span; return the products.

    From the nearest cached fraction ``g span / GRID`` (one product with its
    ``[Phi | Psi c]``, ``w[d]`` being 1), the rest ``r`` by the Taylor series of the
    mode's flow, ``v += sum_k r^k / k! A^(k-1) (A v + c)`` with the mode's ``krem`` terms
    (truncated below rounding), one product with ``A`` per term.

    :param flat: the table's matrices as flat views (:class:`Flat`)
    :param w: ``[w, 1]``, the state without its harmonic response
    :param v: out, room for ``max(dp, d + 1)`` entries; ``u``, ``s``: scratch as large
    """
    d = sz.d
    stride = sz.dp
    flow, ac = flat.flow, flat.ac
    nrem = table.krem[level, m]
    fbase = (level * sz.capacity + m) * sz.flow_block
    abase = m * sz.ac_block
    spacing = span / GRID
    g = int(tau / spacing + 0.5)
    if g > GRID:
        g = GRID
    rest = tau - g * spacing
    matvec_inline(flow, fbase + g * (d + 1) * stride, stride, w, 0, d + 1, v, 0, d)
    if rest == 0.0:
        return 1
    v[d] = 1.0
    matvec_inline(ac, abase, stride, v, 0, d + 1, u, 0, d)      # u = A v + c
    for i in range(d):
        u[i] *= rest
    for k in range(2, nrem + 1):
        matvec_inline(ac, abase, stride, u, 0, d, s, 0, d)      # s = A u
        coefficient = rest / k
        for i in range(d):
            v[i] += u[i]
            u[i] = coefficient * s[i]
    for i in range(d):
        v[i] += u[i]
    return nrem + 1


# --- the record piece ----------------------------------------------------------------------

@jitable(inline=True)
def _sample_at(i, nsub):
    """Return the output sample at fine grid step ``i``, or -1 between samples."""
    # (no integer division where every step is a sample, the common case)
    return i if nsub == 1 else (i // nsub if i % nsub == 0 else -1)


@jitable(inline=True)
def _record(rows, n_rows, sample, dt, state, s0, outputs, o0, n):
    """Write the row of output sample ``sample`` (at ``sample * dt``); return the rows written.

    :param rows: the rows, flat (``1 + 4n`` entries each); ``n_rows`` of them written so far
    :param state: holds the state [delta, rate] from ``s0``
    :param outputs: holds its [accelerations, forces] from ``o0``
    """
    fill_row(rows, n_rows * (1 + 4 * n), sample * dt, state, s0, outputs, o0, n)
    return n_rows + 1


@jitable(inline=True)
def _record_due(i, k_next, n_rows, capacity, t_end, nsub, dt, rows, state, s0, outputs, o0, n):
    """Write the row of grid step ``i`` if a sample is due there; return ``(k_next, n_rows)``.

    Due: a sample not written yet, with room for it, and not past ``t_end`` (a sample
    whose time rounds past t_end comes first in the next call, as the dopri5 engine does).
    """
    sample = _sample_at(i, nsub)
    if sample >= k_next and n_rows < capacity and sample * dt <= t_end:
        return sample + 1, _record(rows, n_rows, sample, dt, state, s0, outputs, o0, n)
    return k_next, n_rows


# --- the cruise pieces ---------------------------------------------------------------------

@jitable(inline=True)
def _add_guard(ws, count, value, rate, sign, edge):
    """Append the cruise guard ``sign (y[value] - edge)``, rate row ``rate``; return the count.

    The guard also bounds its row (``hi`` above for sign +1, ``lo`` below for -1) and marks
    its rate row in ``mask``.
    """
    ws.g_rows[2 * count] = value
    ws.g_rows[2 * count + 1] = rate
    ws.g_signs[count] = sign
    ws.g_edges[count] = edge
    if sign > 0.0:
        ws.g_hi[value] = edge
    else:
        ws.g_lo[value] = edge
    ws.g_mask[rate] = 1.0
    return count + 1


@jitable(inline=True)
def _cruise_guards(m, couplings, table, state, ws, sz, cur):
    """Set the bounds of the guard rows that the cruise checks; return the guards' count.

    A stuck coupling's friction band bounds its force row; a free coupling's piece bounds
    its deflection row and its slip direction its rate row.  The slot ``cur`` gets the
    state and the guard rows' values now, as if from a step before.
    """
    n, d, slots = sz.n, sz.d, ws.slots
    nbp, bp, has_state = couplings.n_breakpoints, couplings.breakpoints, couplings.has_state
    state_index, stuck = couplings.state_index, table.stuck
    pieces, states, band = state.pieces, state.states, state.band
    acc0, f_0, dl0 = ws.acc0, ws.f_0, ws.dl0
    g_lo, g_hi, g_mask = ws.g_lo, ws.g_hi, ws.g_mask
    for k in range(sz.rp):
        g_lo[k] = -math.inf
        g_hi[k] = math.inf
        g_mask[k] = 0.0
    n_guards = 0
    for jj in range(n):
        g = d + 3 * state_index[jj]
        if stuck[m, jj]:
            slots[cur + g] = acc0[jj]
            slots[cur + g + 1] = f_0[jj]
            slots[cur + g + 2] = dl0[jj]
            n_guards = _add_guard(ws, n_guards, g + 1, g + 2, 1.0, band[jj, 1])
            n_guards = _add_guard(ws, n_guards, g + 1, g + 2, -1.0, band[jj, 0])
            continue
        if nbp[jj] > 0:
            pc = pieces[jj]
            if pc < nbp[jj]:
                n_guards = _add_guard(ws, n_guards, jj, n + jj, 1.0, bp[jj, pc])
            if pc > 0:
                n_guards = _add_guard(ws, n_guards, jj, n + jj, -1.0, bp[jj, pc - 1])
        if has_state[jj]:
            slots[cur + g] = acc0[jj]
            n_guards = _add_guard(ws, n_guards, n + jj, g,
                                  -1.0 if states[jj] == SLIP_POS else 1.0, 0.0)
    copy(ws.x, 0, slots, cur, d)
    return n_guards


@jitable(inline=True)
def _grazes(ws, cur, nxt, n_guards, span):
    """Return True if the cubic test suspects a crossing of a guard that rose, then fell."""
    slots, signs, edges, rows = ws.slots, ws.g_signs, ws.g_edges, ws.g_rows
    for k in range(n_guards):
        sign = signs[k]
        edge = edges[k]
        value = rows[2 * k]
        rate = rows[2 * k + 1]
        r0 = sign * slots[cur + rate]
        r1 = sign * slots[nxt + rate]
        if r0 > 0.0 and r1 < 0.0 and graze_suspected(
                sign * (slots[cur + value] - edge), r0, sign * (slots[nxt + value] - edge), r1,
                span):
            return True
    return False


@jitable(inline=True)
def _cruise(record, t_end, i, i_stop, i_anchor, s, level, span, m, k_next, n_rows, couplings,
            table, flat, forcing, grid, state, rows, capacity, counters, ws, sz):
    """Take whole steps in mode ``m`` while no guard fires; return where it stopped.

    One SIMD product with the mode's whole-step matrix per step (the state, the guard
    rows, and where recorded the accelerations and forces), the forcing columns first
    and the last step's state last.  The two steps' rows take turns in ``slots`` (no
    copies).  Every active guard bounds a row of the product: one vector test of the
    rows against their bounds (and finiteness); where a guard's rate row changes sign,
    the cubic grazing test on that guard.  It stops at a step where a guard fires or the
    cubic test suspects a crossing, and hands that step's product (``y``) and the last
    one's rows (``yp``) to the event handling; the state ``x`` is the last step's.

    :return: ``(i, blocked, k_next, n_rows, i_anchor)``: the grid step reached, whether a
        guard stopped it, the output's next sample and rows written, the next anchor
    """
    i_was = i
    n, d, rp, guards, nh = sz.n, sz.d, sz.rp, sz.guards, sz.nh
    n_forcing, rot_base = sz.n_cols - d, level * sz.rot_stride
    nsub, dt = grid.nsub, grid.steps[2]
    # (the arrays as locals: each access to a bundle's array costs a reference count)
    slots, zv, g_lo, g_hi, g_mask = ws.slots, ws.zv, ws.g_lo, ws.g_hi, ws.g_mask
    ft, rotation_r, rotation_i = flat.ft, flat.rotation_r, flat.rotation_i
    ft_base = (level * sz.capacity + m) * sz.ft_block
    n_rows_cruise = sz.n_rows_ft if record else guards
    # the forcing series where its table holds the steps (the harmonics' columns else)
    # (one loop for both: the product's matrix, vector and columns chosen before it)
    at = forcing.series_span
    by_series = level == 0 and table.gok[m] == 1 and at[0] <= i < at[0] + at[1]
    matrix, base, vector = ft, ft_base, zv
    first, columns, advance, n_rotate = d, n_forcing, 0, nh
    if by_series:
        i_stop = min(i_stop, at[0] + at[1])
        matrix, base, vector = flat.gt, m * sz.gt_block, forcing.series
        first, columns = (i - at[0]) * SERIES_COLUMNS, SERIES_COLUMNS
        advance, n_rotate = SERIES_COLUMNS, 0
    cur = 0
    nxt = rp
    n_guards = _cruise_guards(m, couplings, table, state, ws, sz, cur)
    blocked = False
    while i + s <= i_stop:
        matvec_split(matrix, base, rp, slots, cur, d, vector, first, columns, slots, nxt,
                     n_rows_cruise)
        # (a non-finite state is outside too: the general step stops the run)
        if outside(slots, nxt, g_lo, g_hi, guards):
            blocked = True
            break
        if sign_flips(slots, nxt, slots, cur, g_mask, guards):
            if _grazes(ws, cur, nxt, n_guards, span):
                blocked = True
                break
        # accept: the phasors one step on (by series: once, at the end), the slots change roles
        rotate(zv, d, n_rotate, rotation_r, rotation_i, rot_base)
        first += advance
        cur, nxt = nxt, cur
        i += s
        if record:
            k_next, n_rows = _record_due(i, k_next, n_rows, capacity, t_end, nsub, dt, rows,
                                         slots, cur, slots, cur + guards, n)
    copy(slots, cur, ws.yp, 0, rp)
    copy(ws.yp, 0, ws.x, 0, d)
    if blocked:
        copy(slots, nxt, ws.y, 0, rp)
    taken = (i - i_was) // s
    counters[C_PRODUCTS] += taken + (1 if blocked else 0)
    counters[C_STEPS if level == 0 else C_COARSE] += taken
    if i > i_was:
        _cruise_outputs(record, couplings, ws, sz)
        if by_series:
            _, omega, _, _, _ = unpack_excitation(forcing.excitation, 0)
            _rotate(ws.qr, ws.qi, omega, (i - i_was) * grid.steps[0], nh, ws.q1r, ws.q1i)
            copy(ws.q1, 0, ws.q, 0, 2 * nh)
        if i >= i_anchor:
            i_anchor = _reanchor(forcing.excitation, i, grid.steps[0], ws.qr, ws.qi)
    return i, blocked, k_next, n_rows, i_anchor


@jitable(inline=True)
def _cruise_outputs(record, couplings, ws, sz):
    """Take the start's outputs from the cruise's last step: its guard rows (and all)."""
    yp, acc0, f_0, dl0, state_index = ws.yp, ws.acc0, ws.f_0, ws.dl0, couplings.state_index
    for jj in range(sz.n):
        if state_index[jj] >= 0:
            g = sz.d + 3 * state_index[jj]
            acc0[jj] = yp[g]
            f_0[jj] = yp[g + 1]
            dl0[jj] = yp[g + 2]
    if record:
        copy(yp, sz.guards, ws.out0, 0, 2 * sz.n)


# --- the step pieces -----------------------------------------------------------------------

@jitable(inline=True)
def _unforced(table, flat, sz, m, q, ws):
    """Set ``w = x - p_m(q)``, the state without mode ``m``'s harmonic response; return 1.

    (One product, with the mode's responses.)
    """
    w, x, p = ws.w, ws.x, ws.p
    matvec_inline(flat.resp, m * sz.resp_block, sz.dp, q, 0, 2 * sz.nh, p, 0, sz.d)
    for k in range(sz.d):
        w[k] = x[k] - p[k]
    return 1


@jitable(inline=True)
def _whole_step_end(have_y, level, m, couplings, flat, ws, sz):
    """Set the end of a whole step (x1 and its outputs, q1) from its product; return products.

    The product is in ``y`` already where the cruise stopped at this step (``have_y``).
    """
    products = 0
    if not have_y:
        matvec_inline(flat.ft, (level * sz.capacity + m) * sz.ft_block, sz.rp, ws.zv, 0,
                      sz.n_cols, ws.y, 0, sz.n_rows_ft)
        products = 1
    y, x1, acc1, f_1, dl1 = ws.y, ws.x1, ws.acc1, ws.f_1, ws.dl1
    state_index = couplings.state_index
    for k in range(sz.d):
        x1[k] = y[k]
    for k in range(sz.n):
        acc1[k] = y[sz.guards + k]
        f_1[k] = y[sz.guards + sz.n + k]
        si = state_index[k]
        dl1[k] = y[sz.d + 3 * si + 2] if si >= 0 else 0.0
    _rotate_by(ws.qr, ws.qi, flat.rotation_r, flat.rotation_i, level * sz.rot_stride, sz.nh,
               ws.q1r, ws.q1i)
    return products


@jitable(inline=True)
def _step_end(fast, have_y, w_valid, target_ready, tau, span, level, m, t_mean, omega,
              couplings, table, flat, drag_accel, ws, sz):
    """Set the end of the step (x1, its outputs, q1); return the products.

    A whole step from the grid (``fast``) takes the mode's whole-step matrix, any other
    the flow from ``w`` (made valid first) and the phasors rotated to its end (unless
    ``target_ready``).
    """
    if fast:
        return _whole_step_end(have_y, level, m, couplings, flat, ws, sz)
    products = 0
    if not w_valid:
        products += _unforced(table, flat, sz, m, ws.q, ws)
    products += _flow(table, flat, sz, m, level, ws.w, tau, span, ws.v, ws.u, ws.s2)
    if not target_ready:
        _rotate(ws.qr, ws.qi, omega, tau, sz.nh, ws.q1r, ws.q1i)
    return products + _partial_step_end(m, t_mean, omega, couplings, table, flat, drag_accel,
                                        ws, sz)


@jitable(inline=True)
def _partial_step_end(m, t_mean, omega, couplings, table, flat, drag_accel, ws, sz):
    """Set the end of a step from the flow ``v`` and the phasors ``q1``; return the products.

    ``x1 = v + p_m(q1)``, and its outputs.
    """
    x1, v, p = ws.x1, ws.v, ws.p
    h1, dh1 = _harmonic(ws.q1r, ws.q1i, omega, sz.nh)
    matvec_inline(flat.resp, m * sz.resp_block, sz.dp, ws.q1, 0, 2 * sz.nh, p, 0, sz.d)
    for k in range(sz.d):
        x1[k] = v[k] + p[k]
    _outputs(m, x1, h1, dh1, t_mean, couplings, table, drag_accel, ws.xdot, ws.acc1, ws.f_1,
             ws.dl1)
    return 1


# --- the event pieces ----------------------------------------------------------------------

@jitable(inline=True)
def _fired_guards(m, tau, couplings, table, state, ws):
    """Find the guards that fire by the step's end or that the grazing test suspects inside.

    Each is noted in ``gtypes``, ``gcoup`` and ``graze`` (1 where only the grazing test
    fired); returns their count.
    """
    nbp, bp, has_state = couplings.n_breakpoints, couplings.breakpoints, couplings.has_state
    pieces, states, band = state.pieces, state.states, state.band
    x, x1, acc0, acc1, f_0, f_1 = ws.x, ws.x1, ws.acc0, ws.acc1, ws.f_0, ws.f_1
    dl0, dl1, gtypes, gcoup, graze = ws.dl0, ws.dl1, ws.gtypes, ws.gcoup, ws.graze
    stuck = table.stuck
    n = pieces.shape[0]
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
                if fired or graze_suspected(x[j] - hi, x[n + j], x1[j] - hi, x1[n + j], tau):
                    gtypes[ng] = ev.GUARD_HI
                    gcoup[ng] = j
                    graze[ng] = 0 if fired else 1
                    ng += 1
            if pc > 0:
                lo = bp[j, pc - 1]
                fired = x1[j] < lo
                if fired or graze_suspected(lo - x[j], -x[n + j], lo - x1[j], -x1[n + j], tau):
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
    return ng


@jitable(inline=True)
def _guard_row(gtype, j, m, couplings, table, state, ws, n):
    """Return ``(sign, g0, row)`` of a guard: its sign, its value now and its Taylor row.

    Its harmonic responses go to ``hr``, ``hi_``: a deflection's or a rate's are the
    state's (``xr``, ``xi``), a friction band's the force's (``fxr``, ``fxi``).
    """
    hr, hi_ = ws.hr, ws.hi_
    nh = hr.shape[0]
    if gtype == ev.GUARD_HI or gtype == ev.GUARD_LO:
        up = gtype == ev.GUARD_HI
        sign = 1.0 if up else -1.0
        edge = couplings.breakpoints[j, state.pieces[j] if up else state.pieces[j] - 1]
        g0 = sign * (ws.x[j] - edge)
        row = j
        xr, xi = table.xr, table.xi
        for k in range(nh):
            hr[k] = xr[m, k, j]
            hi_[k] = xi[m, k, j]
    elif gtype == ev.GUARD_RATE:
        sign = -1.0 if state.states[j] == SLIP_POS else 1.0
        g0 = sign * ws.x[n + j]
        row = n + j
        xr, xi = table.xr, table.xi
        for k in range(nh):
            hr[k] = xr[m, k, n + j]
            hi_[k] = xi[m, k, n + j]
    else:
        sign = 1.0 if gtype == ev.GUARD_BAND_HI else -1.0
        g0 = ws.f_0[j] - state.band[j, 1] if gtype == ev.GUARD_BAND_HI else \
            state.band[j, 0] - ws.f_0[j]
        row = 2 * n + j
        fxr, fxi = table.fxr, table.fxi
        for k in range(nh):
            hr[k] = fxr[m, k, j]
            hi_[k] = fxi[m, k, j]
    return sign, g0, row


@jitable(inline=True)
def _first_event(ng, w_valid, m, level, tau, couplings, table, flat, forcing, state, ws, sz,
                 counters):
    """Return ``(tau_event, which)``: the first crossing in the step of a fired guard, or -1.

    Each guard's exact value over the step is a polynomial in tau
    (:func:`rattle_sim.solve.events.guard_polynomial`, from ``d1 = A w + c`` at the step's
    start, ``w`` made valid first); its first crossing is searched in (0, tau].
    """
    d = sz.d
    if not w_valid:
        counters[C_PRODUCTS] += _unforced(table, flat, sz, m, ws.q, ws)
    # d1 = A w + c at the step's start
    matvec_inline(flat.ac, m * sz.ac_block, sz.dp, ws.w, 0, d + 1, ws.d1, 0, d)
    counters[C_PRODUCTS] += 1
    degree = max(table.kloc[level, m], forcing.harmonic_terms[level])
    tau_event = -1.0
    which = -1
    gtypes, gcoup, coef, gpw, d1 = ws.gtypes, ws.gcoup, ws.coef, flat.gpw, ws.d1
    qr, qi, hr, hi_, zh, hcoef = ws.qr, ws.qi, ws.hr, ws.hi_, ws.zh, ws.hcoef
    harmonic_rows = forcing.harmonic_rows
    for gidx in range(ng):
        sign, g0, row = _guard_row(gtypes[gidx], gcoup[gidx], m, couplings, table, state, ws,
                                   sz.n)
        guard_polynomial(coef, degree, gpw, (m * (d + sz.n) + row) * sz.g_block, TAYLOR_ROWS,
                         d1, d, g0, sign, qr, qi, hr, hi_, sz.nh, harmonic_rows, zh, hcoef)
        counters[C_POLYNOMIALS] += 1
        root = first_crossing(coef, degree, tau)
        if root >= 0.0 and (which < 0 or root < tau_event):
            tau_event = root
            which = gidx
    if which < 0:
        counters[C_FALSE_ALARMS] += 1
    return tau_event, which


@jitable(inline=True)
def _accept(fast, ws, sz):
    """Move the state to the step's end (x1, q1 and their outputs; the flow's w if not fast)."""
    x, x1, w, v, q, q1 = ws.x, ws.x1, ws.w, ws.v, ws.q, ws.q1
    acc0, acc1, f_0, f_1, dl0, dl1 = ws.acc0, ws.acc1, ws.f_0, ws.f_1, ws.dl0, ws.dl1
    for k in range(sz.d):
        x[k] = x1[k]
    if not fast:
        for k in range(sz.d):
            w[k] = v[k]
    for k in range(2 * sz.nh):
        q[k] = q1[k]
    for k in range(sz.n):
        acc0[k] = acc1[k]
        f_0[k] = f_1[k]
        dl0[k] = dl1[k]


@jitable(inline=True)
def _land(tau_event, tau, m, level, span, omega, table, flat, ws, sz):
    """Move the state to the event at ``tau_event`` into the step; return the products.

    At the step's end the state is its end's (x1, q1), else the mode's flow there.
    """
    x, q, v, p, qe = ws.x, ws.q, ws.v, ws.p, ws.qe
    if tau_event >= tau:
        x1, q1 = ws.x1, ws.q1
        for k in range(sz.d):
            x[k] = x1[k]
        for k in range(2 * sz.nh):
            q[k] = q1[k]
        return 0
    products = _flow(table, flat, sz, m, level, ws.w, tau_event, span, v, ws.u, ws.s2)
    _rotate(ws.qr, ws.qi, omega, tau_event, sz.nh, ws.qer, ws.qei)
    matvec_inline(flat.resp, m * sz.resp_block, sz.dp, qe, 0, 2 * sz.nh, p, 0, sz.d)
    for k in range(sz.d):
        x[k] = v[k] + p[k]
    for k in range(2 * sz.nh):
        q[k] = qe[k]
    return products + 1


@jitable(inline=True)
def _switch_at(which, t, torque, h, couplings, forcing, grid, state, out, ws):
    """Switch the mode at the event of fired guard ``which``; return the new mode code.

    The switching rules of the module docstring, then every stuck coupling re-checked
    (a switch may move every constraint force), the event counted and logged.
    """
    x = ws.x
    gtype = ws.gtypes[which]
    j = ws.gcoup[which]
    counters = out.counters
    code_before = state.ints[I_CODE]
    kind = _switch(gtype, j, x, torque, h, couplings, forcing.drag_accel, state, ws.constraint)
    any_stuck = False
    has_state, states = couplings.has_state, state.states
    for k in range(x.shape[0] // 2):
        if has_state[k] and states[k] == STICK:
            any_stuck = True
    if any_stuck:
        _settle(x, torque, couplings, forcing.drag_accel, state, ws.constraint, counters)
    counters[kind] += 1
    if ws.graze[which]:
        counters[ev.EV_GRAZE] += 1
    code = _encode(state.pieces, state.states, couplings.has_state, couplings.stride)
    state.ints[I_CODE] = code
    if grid.log_events:
        _log_event(out.log, state.ints, t, kind, j, code_before, code, x)
    return code


@jitable(inline=True)
def _log_event(log, ints, t, kind, j, code_before, code, x):
    """Append an event to the log, if it has room (the caller drains a full one)."""
    r = ints[I_LOG]
    if r < log.shape[0]:
        log[r, 0] = t
        log[r, 1] = kind
        log[r, 2] = j
        log[r, 3] = code_before
        log[r, 4] = code
        for k in range(x.shape[0]):
            log[r, LOG_FIXED + k] = x[k]
        ints[I_LOG] = r + 1


@jitable(inline=True)
def _enter(m, hh, dhh, t_mean, couplings, table, flat, drag_accel, ws, sz):
    """Enter mode ``m`` at the state: count the visit, set ``w`` and the outputs; return 1.

    (One product, the harmonic response.)
    """
    table.visits[m] += 1
    _unforced(table, flat, sz, m, ws.q, ws)
    _outputs(m, ws.x, hh, dhh, t_mean, couplings, table, drag_accel, ws.xdot, ws.acc0, ws.f_0,
             ws.dl0)
    return 1


# --- the kernel ----------------------------------------------------------------------------

@jitable(inline=True)
def _flat(a):
    """Return a flat view of a C-contiguous array."""
    return a.reshape(a.size)


@jitable(inline=True)
def _bundles(couplings, table, flat, forcing, grid, state, out, scratch):
    """Return the kernel's arguments as bundles, their arrays borrowed (see advance_kernel)."""
    return (Couplings(*borrowed(couplings)), ModeArrays(*borrowed(table)), Flat(*borrowed(flat)),
            Forcing(*borrowed(forcing)), Grid(*borrowed(grid)), EngineState(*borrowed(state)),
            Output(*borrowed(out)), Scratch(*borrowed(scratch)))


@jitable(inline=True)
def _next_stop(record, t_end, i, i_end, grid):
    """Return the next stop from grid step ``i``: one fine or one coarse step on, or t_end.

    :return: ``(level, s, span, partial, t_target)``: the step's level, its fine steps
        and length [s], whether t_end comes first, and the time of the stop [s]
    """
    level = 0
    s = 1
    if not record and grid.ncoarse > 1 and i + grid.ncoarse <= i_end:
        level = 1
        s = grid.ncoarse
    partial = i + s > i_end
    return level, s, grid.steps[level], partial, t_end if partial else (i + s) * grid.steps[0]


@jitable(inline=True)
def _arrive(record, t_end, i, level, i_anchor, k_next, n_rows, rows, capacity, counters,
            forcing, grid, ws, sz):
    """Count the step to grid step ``i``, re-anchor the phasors, write the sample due there.

    :return: ``(i, i_anchor, anchored, finite, k_next, n_rows)``: whether the phasors were
        re-anchored and the state is finite (no sample is written from a state that is not)
    """
    counters[C_STEPS if level == 0 else C_COARSE] += 1
    anchored = i >= i_anchor
    if anchored:
        i_anchor = _reanchor(forcing.excitation, i, grid.steps[0], ws.qr, ws.qi)
    finite = _finite(ws.x, sz.d)
    if record and finite:
        k_next, n_rows = _record_due(i, k_next, n_rows, capacity, t_end, grid.nsub,
                                     grid.steps[2], rows, ws.x, 0, ws.out0, 0, sz.n)
    return i, i_anchor, anchored, finite, k_next, n_rows


@jitable(inline=True)
def _begin(record, m, t_mean, omega, couplings, table, flat, forcing, grid, state, rows,
           capacity, ws, sz):
    """Set up the vectors at the state's time in mode ``m``; return ``(t, i, k_next, n_rows)``.

    The state moves into ``z``; ``i`` is the grid step at or below the state's time ``t``
    (``t`` is snapped onto it within :data:`GRID_SNAP`); the sample there is written if it
    is the next one.
    """
    h, dt = grid.steps[0], grid.steps[2]
    x, x_in, dl0, dl1 = ws.x, state.x, ws.dl0, ws.dl1
    for k in range(sz.d):
        x[k] = x_in[k]
    ws.zv[sz.d + 2 * sz.nh] = 1.0
    ws.w[sz.d] = 1.0
    for k in range(sz.n):
        dl0[k] = 0.0
        dl1[k] = 0.0
    t = state.times[0]
    i = int(math.floor(t / h + GRID_SNAP))
    if abs(t - i * h) <= GRID_SNAP * h:
        t = i * h
    _phasors(forcing.excitation, i * h, ws.qir, ws.qii)
    _rotate(ws.qir, ws.qii, omega, t - i * h, sz.nh, ws.qr, ws.qi)
    hh, dhh = _harmonic(ws.qr, ws.qi, omega, sz.nh)
    _unforced(table, flat, sz, m, ws.q, ws)
    _outputs(m, ws.x, hh, dhh, t_mean, couplings, table, forcing.drag_accel, ws.xdot, ws.acc0,
             ws.f_0, ws.dl0)
    k_next = state.ints[I_KNEXT]
    n_rows = 0
    if record and t == i * h and _sample_at(i, grid.nsub) == k_next and n_rows < capacity:
        n_rows = _record(rows, n_rows, k_next, dt, ws.x, 0, ws.out0, 0, sz.n)
        k_next += 1
    return t, i, k_next, n_rows


@jitable(inline=True)
def _finish(t, nominal, i, k_next, state, ws, sz):
    """Copy the state out: x, its time and the time reported, its grid step, the next sample."""
    x_out, x = state.x, ws.x
    for k in range(sz.d):
        x_out[k] = x[k]
    state.times[0] = t
    state.times[1] = nominal if nominal >= 0.0 else t
    state.ints[I_STEP] = i
    state.ints[I_KNEXT] = k_next


@njit(fastmath=FASTMATH)
def advance_kernel(t_end, record, couplings, table, flat, forcing, grid, state, out, scratch):
    """Propagate the state to ``t_end`` [s]; return ``(status, rows written)``.

    The bundles come each as the plain tuple of its fields: ``couplings``
    (:class:`rattle_sim.solve.modes.Couplings`), ``table``
    (:class:`rattle_sim.solve.modes.ModeArrays`), :class:`Flat`, :class:`Forcing`,
    :class:`Grid`, :class:`EngineState`, :class:`Output` and :class:`Scratch`.  The kernel returns
    early (status :data:`STATUS_NEED_MODE` or :data:`STATUS_LOG_FULL`) with a consistent
    state whenever it needs a mode that is not built yet or a fresh event log; the
    caller provides it and calls again.

    The working vector ``z = [x, Re q, Im q, 1]`` (the state, the harmonic phasors and
    the constant) is what the whole-step matrices multiply; the state ``x`` lives in
    it while the kernel runs and is copied out whenever it returns.  Each turn of the
    loop arrives on the grid, or cruises (:func:`_cruise`), or takes one step: its end
    (:func:`_whole_step_end`, :func:`_partial_step_end`), the guards that fired in it
    (:func:`_fired_guards`) and their first crossing (:func:`_first_event`); then the
    step is accepted, or the state lands on the event (:func:`_land`), switches mode
    (:func:`_switch_at`) and finishes the step in the new mode.

    Its arrays are borrowed (:func:`rattle_sim.jit.borrowed`): every helper call and
    array variable would otherwise cost atomic reference counts, a sixth of an
    event-heavy run.
    """
    cp, tb, fl, ld, gd, st, ot, sc = _bundles(couplings, table, flat, forcing, grid, state,
                                              out, scratch)
    n = st.pieces.shape[0]
    t_mean, omega, nh, _, _ = unpack_excitation(ld.excitation, 0)
    sz = _sizes(cp, tb, n, nh, ld.rotation_r.shape[1])
    ws, floats, ints = _workspace(sc, n, nh, sz.dp, sz.rp)
    if floats > sc.floats.shape[0] or ints > sc.ints.shape[0] or sz.rp < sz.n_rows_ft \
            or sz.dp < sz.d or tb.ft.shape[2] < sz.n_cols:
        return STATUS_SCRATCH, 0
    m = tb.lookup[st.ints[I_CODE]]
    if m < 0:
        return STATUS_NEED_MODE, 0
    rows, capacity, counters, h = _flat(ot.rows), ot.rows.shape[0], ot.counters, gd.steps[0]
    t, i, k_next, n_rows = _begin(record, m, t_mean, omega, cp, tb, fl, ld, gd, st, rows,
                                  capacity, ws, sz)
    i_end = int(math.floor(t_end / h + GRID_SNAP))
    i_anchor = (i // ANCHOR_STEPS + 1) * ANCHOR_STEPS
    nominal, status, events_in_step = -1.0, STATUS_DONE, 0
    w_valid, target_ready, have_y = True, False, False
    while True:
        level, s, span, partial, t_target = _next_stop(record, t_end, i, i_end, gd)
        if partial and t_end - t <= GRID_SNAP * h:
            # t_end is this grid time but for rounding: the state stays at the grid time
            # (the next call resumes on the grid), the stepper reports t_end
            nominal = t_end
            break
        if not partial and t >= t_target:
            # arrived on the grid
            t, events_in_step, target_ready = t_target, 0, False
            i, i_anchor, anchored, finite, k_next, n_rows = _arrive(
                record, t_end, i + s, level, i_anchor, k_next, n_rows, rows, capacity,
                counters, ld, gd, ws, sz)
            w_valid = w_valid and not anchored
            if not finite:
                st.ints[I_INFO] = m
                status = STATUS_NONFINITE
                break
            continue
        if t == i * h and not partial:
            # cruise: whole steps while no guard fires, the common case
            i_was = i
            i_stop = min(i_end, i_anchor)
            i, blocked, k_next, n_rows, i_anchor = _cruise(
                record, t_end, i, i + ((i_stop - i) // s) * s, i_anchor, s, level, span, m,
                k_next, n_rows, cp, tb, fl, ld, gd, st, rows, capacity, counters, ws, sz)
            if i > i_was:
                t, w_valid, target_ready, events_in_step = i * h, False, False, 0
            if not blocked:
                if i > i_was:
                    continue
                # no whole step fits before the anchor or t_end: the general step below
            else:
                # the step from i to i + s: its product is in y (all rows where recorded)
                have_y = record
                t_target = (i + s) * h
        # one step to t_target: its end, then the guards that fired in it
        tau = t_target - t
        fast = t == i * h and not partial
        counters[C_PRODUCTS] += _step_end(fast, have_y, w_valid, target_ready, tau, span, level,
                                          m, t_mean, omega, cp, tb, fl, ld.drag_accel, ws, sz)
        have_y = False
        w_valid = w_valid or not fast
        target_ready = True
        ng = _fired_guards(m, tau, cp, tb, st, ws)
        tau_event, which = -1.0, -1
        if ng > 0:
            tau_event, which = _first_event(ng, w_valid, m, level, tau, cp, tb, fl, ld, st, ws,
                                            sz, counters)
            w_valid = True
        if which < 0:
            # no event: accept the step (the grid bookkeeping follows at the loop's top)
            t = t_target
            _accept(fast, ws, sz)
            w_valid = not fast
            target_ready = False
            if partial:
                break
            continue
        # an event at t + tau_event: land there, switch, finish the step in the new mode
        counters[C_PRODUCTS] += _land(tau_event, tau, m, level, span, omega, tb, fl, ws, sz)
        t = t_target if tau_event >= tau else min(t + tau_event, t_target)
        hh, dhh = _harmonic(ws.qr, ws.qi, omega, nh)
        code = _switch_at(which, t, t_mean + hh, h, cp, ld, gd, st, ot, ws)
        events_in_step += 1
        if events_in_step > gd.max_events:
            st.ints[I_INFO] = code
            st.ints[I_INFO2] = ws.gtypes[which] * 1000 + ws.gcoup[which]
            status = STATUS_CHATTER
            break
        m = tb.lookup[code]
        if m < 0 or (gd.log_events and st.ints[I_LOG] >= ot.log.shape[0]):
            status = STATUS_NEED_MODE if m < 0 else STATUS_LOG_FULL
            break
        counters[C_PRODUCTS] += _enter(m, hh, dhh, t_mean, cp, tb, fl, ld.drag_accel, ws, sz)
        w_valid = True
        target_ready = target_ready and t < t_target
        if partial and t >= t_end:
            break
    _finish(t, nominal, i, k_next, st, ws, sz)
    return status, n_rows


def static_point(scenario) -> np.ndarray:
    """Return the exact piecewise-linear static state [delta_s, 0] of a scenario.

    Each law's pieces are inverted at the scenario's static forces (the smoothed
    law's static deflections differ from these by less than a smoothing width).
    """
    deflections = [c.law.pieces().deflection(f, field=f'couplings.{c.name}')
                   for c, f in zip(scenario.driveline.couplings, scenario.static_forces)]
    return np.concatenate((np.array(deflections, dtype=float), np.zeros(scenario.model.n)))


class ExactStepper(Stepper):
    """The exact event-driven engine's stepper (``--engine exact``).

    It holds the relative state, the current mode and its configuration (pieces,
    friction states, friction bands), and the table of modes visited.  Rows follow
    :class:`rattle_sim.solve.trace.SampleLayout` at the uniform output rate.  The
    state may sit at the grid time that ``t`` rounds to (within 1e-9 of a step), so
    that the next advance resumes exactly on the output grid; ``advance(t_end,
    record=False)`` steps coarsely.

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

    #: The events by kind, then the kernel's work (``counts``, the kernel's C_* indices).
    COUNTERS = COUNTER_NAMES

    #: Rows the event log holds between drains.
    LOG_CAPACITY = 4096

    def __init__(self, scenario, options, *, record_events: bool = False) -> None:
        super().__init__(scenario, options)
        self.data = PiecewiseData.from_model(scenario.model)
        self.couplings = self.data.arrays()
        # the fastest motion: the stiffest mode or the highest engine harmonic
        excitation = np.asarray(scenario.excitation, dtype=float)
        radius = max(spectral_step_bound(self.data),
                     excitation[EXCITATION_COUNT] * abs(excitation[EXCITATION_OMEGA]))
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
    def y(self) -> np.ndarray:
        """Return the state [delta, rate] (a copy; change it with :meth:`set_state`)."""
        return self.x.copy()

    def set_state(self, y: np.ndarray) -> None:
        """Replace the mechanical state [delta, rate] at the current time.

        The configuration follows from it: pieces from the deflections, a friction
        coupling at rest sticks if its constraint force allows.
        """
        y = np.asarray(y, dtype=float)
        if y.shape != self.x.shape or not np.all(np.isfinite(y)):
            msg = f'the state needs {self.x.shape[0]} finite entries'
            raise InputError(msg)
        self.x[:] = y
        self.ist[I_CODE] = initialize(self.x, self._torque(), self.couplings, self.drag_accel,
                                      self._state(), self.counts)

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
            raise InputError(msg)
        if not (np.all(np.isfinite(excitation)) and np.all(np.isfinite(drag_accel))):
            raise SimulationError('the engine load is not finite')
        if (not _initial and np.array_equal(excitation, self.excitation)
                and np.array_equal(drag_accel, self.drag_accel)):
            return
        _, omega, nh, _, _ = unpack_excitation(excitation, 0)
        grown = self.table.ensure_harmonics(nh)
        same_tone = (not _initial and not grown and
                     np.array_equal(excitation[1:3], self.excitation[1:3]))
        self.excitation = excitation
        self.drag_accel = drag_accel
        if not same_tone:
            self._set_tone(omega, nh)
        self.series = ForcingSeries(excitation, self.h)
        self.table.refresh(excitation, drag_accel)
        if _initial:
            self.ist[I_CODE] = initialize(self.x, self._torque(), self.couplings,
                                          self.drag_accel, self._state(), self.counts)
        else:
            self.counts[ev.EV_LOAD] += 1
            self.ist[I_CODE] = settle_config(self.x, self._torque(), self.couplings,
                                             self.drag_accel, self._state(), self.counts)

    def _set_tone(self, omega: float, nh: int) -> None:
        """Set what the firing frequency and the number of harmonics fix: rotations, Taylor terms.

        :param omega: the firing angular frequency [rad/s]
        :param nh: the number of harmonics
        """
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

    def _step_impl(self, t_end: float, record: bool, rows: np.ndarray) -> int:
        """Propagate to ``t_end``, building modes on first visit; return the rows written.

        :raises SimulationError: on chattering, a non-finite state or a failed exponential
        """
        self.ist[I_KNEXT] = self.k_next
        if self.series.enabled:
            self._cover(t_end)
        written = 0
        while True:
            couplings, table, flat, forcing, grid, state, scratch = self._arguments()
            out = Output(rows=rows[written:], counters=self.counts, log=self.log)
            status, count = self._kernel(t_end, record, couplings, table, flat, forcing, grid,
                                         state, tuple(out), scratch)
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
        self.k_next = int(self.ist[I_KNEXT])
        return written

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
        """Return the kernel's bundles as plain tuples, rebuilt only when an array changed."""
        key = (self.table.size, self.table.capacity, self.table.n_harmonics_capacity,
               id(self.excitation), id(self.drag_accel), id(self.series.values),
               self.coarse_enabled, ev.MAX_EVENTS_PER_STEP, self.record_events)
        if self.__dict__.get('_argument_key') != key:
            forcing = Forcing(excitation=self.excitation, drag_accel=self.drag_accel,
                              rotation_r=self.rotr, rotation_i=self.roti, harmonic_terms=self.kh,
                              harmonic_rows=self.harmonic_rows.reshape(-1),
                              series=self.series.values.reshape(-1),
                              series_span=self.series.span)
            grid = Grid(steps=self.steps, nsub=int(self.nsub),
                        ncoarse=int(self.ncoarse) if self.coarse_enabled else 1,
                        log_events=self.record_events, max_events=int(ev.MAX_EVENTS_PER_STEP))
            table = self.table
            flat = Flat(ft=table.ft.reshape(-1), flow=table.flow.reshape(-1),
                        ac=table.ac.reshape(-1), resp=table.resp.reshape(-1),
                        gpw=table.gpw.reshape(-1), rotation_r=self.rotr.reshape(-1),
                        rotation_i=self.roti.reshape(-1), gt=table.gt.reshape(-1))
            bundles = (self.couplings, table.arrays(), flat, forcing, grid, self._state(),
                       self._scratch())
            self._argument_cache = tuple(tuple(bundle) for bundle in bundles)
            self._argument_key = key
        return self._argument_cache

    def _cover(self, t_end: float) -> None:
        """Have the forcing series' table hold the fine steps from the state to ``t_end``."""
        first = int(math.floor(self.fs[0] / self.h + GRID_SNAP))
        last = int(math.floor(t_end / self.h + GRID_SNAP))
        if last > first:
            self.series.prepare(first, last)

    def _scratch(self) -> Scratch:
        """Return the kernel's scratch, sized for the current number of harmonics."""
        n = self.data.n
        floats, ints = workspace_size(n, int(self.excitation[EXCITATION_COUNT]),
                                      self.table.flow.shape[4], self.table.ft.shape[3])
        scratch = self.__dict__.get('_scratch_arrays')
        if scratch is None or scratch.floats.shape[0] < floats or scratch.ints.shape[0] < ints:
            scratch = Scratch(floats=aligned_zeros(floats), ints=np.zeros(ints, dtype=np.int64),
                              work=np.zeros((n, n)))
            self._scratch_arrays = scratch
        return scratch

    def _state(self) -> EngineState:
        return EngineState(x=self.x, times=self.fs, ints=self.ist, pieces=self.pieces,
                           states=self.states, at_bp=self.at_bp, band=self.band)

    def _torque(self) -> float:
        from rattle_sim.model.engine import engine_torque
        return float(engine_torque(self.fs[0], self.excitation))

    def _drain_log(self) -> None:
        count = int(self.ist[I_LOG])
        if count:
            self._events.append(self.log[:count].copy())
            self.ist[I_LOG] = 0

    def _fail(self, status: int) -> None:
        self.t = float(self.fs[1])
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
