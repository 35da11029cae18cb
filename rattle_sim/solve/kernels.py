"""Coupling laws and the relative-coordinate right-hand side, as pure kernels.

Every function here is a pure function of scalar arguments and packed
arrays, written in the subset of Python that numba compiles (see
:mod:`rattle_sim.solve.jit`).  The same code runs as plain Python (the reference
path) and inlined in the compiled integrator.  :mod:`rattle_sim.model.couplings`
vectorizes them for arrays.

The packed layouts are built by :mod:`rattle_sim.model.driveline`:

*clutch table* (1-D float array, one per multi-staged coupling)::

    [k1, H1, T_pr_pos, T_pr_neg, phi_pr, n_pos, n_neg, sigma,
     (phi, dk, dH) * n_pos, (phi, dk, dH) * n_neg]

with ``phi`` the magnitude of each transition angle [rad], ``dk`` the change
of stiffness there [N·m/rad] and ``dH`` the change of hysteresis [N·m].

*coupling parameters* (2-D float array, one row per coupling)::

    [kind, k, c, half_backlash, sigma]

*excitation* (1-D float array)::

    [T_M, Omega_p, n, C_1..C_n, S_1..S_n]

so that ``T_E(t) = T_M + sum_i C_i cos(i Omega t) - S_i sin(i Omega t)``, i.e.
``C_i = T_pi cos(phi_pi)`` and ``S_i = T_pi sin(phi_pi)`` (Eq. 29).

*packed model* (1-D float array, built by :func:`pack_model` for the compiled
integrator, read by :func:`packed_rhs`): everything above in one contiguous
array, so that a right-hand-side evaluation takes one array argument instead
of six and indexes no 2-D arrays::

    [n, i_mobility, i_gain, i_drag, i_excitation, i_couplings,
     A (n*n, row-major), g_E (n), g_D (n),
     Omega, n_h, P_0..P_nh, Q_0..Q_(nh-1),
     (kind, k, c, half_backlash, sigma, i_table) * n, clutch tables]

with ``i_*`` the start index of each section and ``i_table`` that of the
coupling's clutch table (0 for other kinds).  The engine torque is stored as
two polynomials in ``c = cos(Omega t)``, ``T_E = P(c) - sin(Omega t) Q(c)``
(Chebyshev: ``cos(i x) = T_i(cos x)``, ``sin(i x) = sin x U_(i-1)(cos x)``),
so that a right-hand side costs no harmonic recurrence, and the integrator
passes ``(cos, sin)`` of each stage's phase, rotated from the step's start by
a short Taylor series instead of two more libm calls.
"""

import functools
import math

import numpy as np

from rattle_sim.solve.jit import jitable

#: Coupling kinds in the packed coupling-parameter table.
KIND_LINEAR = 0
KIND_CLUTCH = 1
KIND_MESH = 2

#: Column indices of the packed coupling-parameter table.
COL_KIND = 0
COL_K = 1
COL_C = 2
COL_HALF_B = 3
COL_SIGMA = 4
N_COUPLING_COLS = 5

#: Fixed header length of a packed clutch table.
CLUTCH_HEADER = 8

#: Header slots of a packed model: n and the start index of each section.
PACK_N = 0
PACK_MOBILITY = 1
PACK_GAIN = 2
PACK_DRAG = 3
PACK_EXCITATION = 4
PACK_COUPLINGS = 5
PACK_HEADER = 6

#: Length of a coupling record of a packed model: kind, k, c, half_backlash, sigma, i_table.
PACK_RECORD = 6


#: Beyond this |argument| tanh is exactly +-1 in double precision, so it is skipped.
TANH_SATURATION = 20.0


@jitable
def saturating_tanh(z):
    """Return tanh(z), skipping the evaluation where it is exactly +-1 in floating point."""
    if z > TANH_SATURATION:
        return 1.0
    if z < -TANH_SATURATION:
        return -1.0
    return math.tanh(z)


@jitable
def smooth_step(z):
    """Return the smoothed unit step (1 + tanh z) / 2, exactly 0 or 1 when saturated.

    Evaluated as the equal logistic function 1 / (1 + exp(-2 z)), which is
    accurate to rounding on both sides and cheaper than tanh.
    """
    if z > TANH_SATURATION:
        return 1.0
    if z < -TANH_SATURATION:
        return 0.0
    return 1.0 / (1.0 + math.exp(-2.0 * z))


@jitable
def clutch_stiffness_torque(delta, table):
    """Return the smoothed multi-staged stiffness torque T_S (Eq. 12) [N·m].

    :param delta: clutch twist after the preload shift, delta_1pr [rad]
    :param table: packed clutch table (see module docstring)
    """
    sigma = table[7]
    n_pos = int(table[5])
    n_neg = int(table[6])
    torque = table[0] * delta
    base = CLUTCH_HEADER
    for i in range(n_pos):
        x = delta - table[base + 3 * i]
        torque += table[base + 3 * i + 1] * x * smooth_step(sigma * x)
    base = CLUTCH_HEADER + 3 * n_pos
    for i in range(n_neg):
        x = delta + table[base + 3 * i]
        torque += table[base + 3 * i + 1] * x * smooth_step(-sigma * x)
    return torque


@jitable
def clutch_hysteresis_width(delta, table):
    """Return the local hysteresis loop width H(delta) [N·m] (MODEL_NOTES §3).

    :param delta: clutch twist after the preload shift [rad]
    :param table: packed clutch table
    """
    sigma = table[7]
    n_pos = int(table[5])
    n_neg = int(table[6])
    width = table[1]
    base = CLUTCH_HEADER
    for i in range(n_pos):
        width += table[base + 3 * i + 2] * smooth_step(sigma * (delta - table[base + 3 * i]))
    base = CLUTCH_HEADER + 3 * n_pos
    for i in range(n_neg):
        width += table[base + 3 * i + 2] * smooth_step(-sigma * (delta + table[base + 3 * i]))
    return width


@jitable
def clutch_preload_torque(delta, table):
    """Return the preload torque T_SPr (Eq. 20) [N·m].

    :param delta: clutch twist after the preload shift [rad]
    :param table: packed clutch table
    """
    up = smooth_step(table[7] * delta)
    return table[2] * up + table[3] * (1.0 - up)


@jitable(inline=True)
def clutch_torque_at(delta, rate, table, base):
    """Return the total clutch damper torque T_C (Eq. 21) [N·m] of a table at ``table[base:]``.

    T_C = T_S(d) + 1/2 H(d) tanh(sigma rate) + T_SPr(d), with d = delta - phi_pr.
    The stiffness and hysteresis sums share their smoothed steps.

    :param delta: clutch twist delta_1 [rad]
    :param rate: twist rate [rad/s]
    :param table: array holding a packed clutch table (see module docstring)
    :param base: index of the table's first entry in ``table``
    """
    sigma = table[base + 7]
    n_pos = int(table[base + 5])
    n_neg = int(table[base + 6])
    d = delta - table[base + 4]
    stiff = table[base] * d
    width = table[base + 1]
    i = base + CLUTCH_HEADER
    for _ in range(n_pos):
        x = d - table[i]
        up = smooth_step(sigma * x)
        stiff += table[i + 1] * x * up
        width += table[i + 2] * up
        i += 3
    for _ in range(n_neg):
        x = d + table[i]
        down = smooth_step(-sigma * x)
        stiff += table[i + 1] * x * down
        width += table[i + 2] * down
        i += 3
    torque = stiff + 0.5 * width * saturating_tanh(sigma * rate)
    pos = table[base + 2]
    neg = table[base + 3]
    if pos != 0.0 or neg != 0.0:
        up = smooth_step(sigma * d)
        torque += pos * up + neg * (1.0 - up)
    return torque


@jitable(inline=True)
def clutch_torque(delta, rate, table):
    """Return the total clutch damper torque T_C (Eq. 21) [N·m].

    T_C = T_S(d) + 1/2 H(d) tanh(sigma rate) + T_SPr(d), with d = delta - phi_pr.
    The stiffness and hysteresis sums share their smoothed steps.

    :param delta: clutch twist delta_1 [rad]
    :param rate: twist rate [rad/s]
    :param table: packed clutch table
    """
    return clutch_torque_at(delta, rate, table, 0)


@jitable
def mesh_force(delta, rate, stiffness, damping, half_backlash, sigma):
    """Return the gear mesh force with backlash [N].

    Smoothed form of the piecewise law ``k (delta - b/2)`` for delta > b/2,
    0 inside the gap and ``k (delta + b/2)`` for delta < -b/2.  The viscous
    mesh damping acts only while the teeth are in contact.

    :param delta: relative mesh displacement along the line of action [m]
    :param rate: its rate [m/s]
    :param stiffness: mesh stiffness k_g [N/m]
    :param damping: mesh damping c_g [N·s/m]
    :param half_backlash: b/2 [m]
    :param sigma: smoothing factor sigma_g [1/m]
    """
    drive = smooth_step(sigma * (delta - half_backlash))
    coast = smooth_step(-sigma * (delta + half_backlash))
    elastic = stiffness * ((delta - half_backlash) * drive + (delta + half_backlash) * coast)
    return elastic + damping * rate * (drive + coast)


@jitable
def shaft_torque(delta, rate, stiffness, damping):
    """Return the torque of a linear shaft k delta + c rate [N·m].

    :param delta: twist [rad]
    :param rate: twist rate [rad/s]
    :param stiffness: torsional stiffness [N·m/rad]
    :param damping: viscous damping [N·m·s/rad]
    """
    return stiffness * delta + damping * rate


@jitable(inline=True)
def coupling_force(j, delta, rate, couplings, clutch_tables):
    """Return the force or torque of coupling ``j`` [N or N·m].

    :param j: coupling index
    :param delta: its relative displacement [rad or m]
    :param rate: its rate [rad/s or m/s]
    :param couplings: packed coupling parameters, shape (n_c, N_COUPLING_COLS)
    :param clutch_tables: packed clutch tables, shape (n_c, L)
    """
    kind = int(couplings[j, COL_KIND])
    if kind == KIND_CLUTCH:
        return clutch_torque(delta, rate, clutch_tables[j]) + couplings[j, COL_C] * rate
    if kind == KIND_MESH:
        return mesh_force(delta, rate, couplings[j, COL_K], couplings[j, COL_C],
                          couplings[j, COL_HALF_B], couplings[j, COL_SIGMA])
    return shaft_torque(delta, rate, couplings[j, COL_K], couplings[j, COL_C])


@jitable(inline=True)
def engine_torque(t, excitation):
    """Return the engine torque T_E(t) of Eq. 29 [N·m].

    Harmonics are generated by the angle-addition recurrence, so one cos and
    one sin are evaluated per call.

    :param t: time [s]
    :param excitation: packed excitation (see module docstring)
    """
    omega = excitation[1]
    n = int(excitation[2])
    c1 = math.cos(omega * t)
    s1 = math.sin(omega * t)
    ci = c1
    si = s1
    torque = excitation[0]
    for i in range(n):
        torque = torque + excitation[3 + i] * ci - excitation[3 + n + i] * si
        ci, si = ci * c1 - si * s1, si * c1 + ci * s1
    return torque


@jitable
def relative_rhs(t, y, out, forces, mobility, engine_gain, drag_accel, couplings,
                 clutch_tables, excitation):
    """Evaluate the equations of motion in relative coordinates (Eqs. 25-28).

    ``ddelta = -A f(delta, ddelta) + g_E T_E(t) + g_D`` with ``A = P M^-1 P^T``,
    ``g_E = P M^-1 e_E`` and ``g_D = P M^-1 T_D``.  This is exact: the coupling
    forces depend on relative motion only, so the rigid-body mode drops out.

    This is the plain form, on the unpacked arrays, with the harmonics of Eq. 29
    summed directly: the reference path (scipy, tests).  The compiled integrator
    evaluates the same equations through :func:`packed_rhs`; tests pin the two
    together.

    :param t: time [s]
    :param y: state [delta (n_c), rate (n_c)]
    :param out: output derivative, same shape as y (written in place)
    :param forces: work array of the n_c coupling forces (written in place)
    :param mobility: A, shape (n_c, n_c) [1/kg or 1/(kg·m²) mixed]
    :param engine_gain: g_E, shape (n_c,)
    :param drag_accel: g_D, shape (n_c,)
    :param couplings: packed coupling parameters
    :param clutch_tables: packed clutch tables
    :param excitation: packed engine excitation
    """
    n = forces.shape[0]
    for j in range(n):
        forces[j] = coupling_force(j, y[j], y[n + j], couplings, clutch_tables)
    torque = engine_torque(t, excitation)
    for i in range(n):
        acc = engine_gain[i] * torque + drag_accel[i]
        for j in range(n):
            acc -= mobility[i, j] * forces[j]
        out[i] = y[n + i]
        out[n + i] = acc


#: Largest rotation angle [rad] for which :func:`rotate_phase` uses its Taylor series.
SMALL_ANGLE = 0.1


@jitable
def rotate_phase(cos_a, sin_a, angle):
    """Return ``(cos(a + angle), sin(a + angle))`` from ``cos a``, ``sin a``.

    For ``|angle| <= SMALL_ANGLE`` the cosine and sine of ``angle`` come from
    their Taylor series to x^8 and x^9 (truncation below 3e-17), else from libm.

    :param cos_a: cos a
    :param sin_a: sin a
    :param angle: rotation [rad]
    """
    if abs(angle) <= SMALL_ANGLE:
        x2 = angle * angle
        c = 1.0 - 0.5 * x2 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0)))
        s = angle * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0))))
    else:
        c = math.cos(angle)
        s = math.sin(angle)
    return cos_a * c - sin_a * s, sin_a * c + cos_a * s


@jitable
def packed_rhs_at_phase(cos_phase, sin_phase, y, out, forces, model):
    """Evaluate the equations of motion of a packed model at engine phase Omega t.

    As :func:`packed_rhs`, with the time given as ``cos(Omega t)`` and ``sin(Omega t)``.

    :param cos_phase: cos(Omega t)
    :param sin_phase: sin(Omega t)
    :param y: state [delta (n), rate (n)]
    :param out: output derivative, same shape as y (written in place)
    :param forces: work array of the n coupling forces [N·m or N] (written in place)
    :param model: packed model (see :func:`pack_model`)
    """
    n = int(model[PACK_N])
    rec = int(model[PACK_COUPLINGS])
    for j in range(n):
        kind = model[rec]
        delta = y[j]
        rate = y[n + j]
        if kind == KIND_CLUTCH:
            force = clutch_torque_at(delta, rate, model, int(model[rec + 5])) + \
                model[rec + COL_C] * rate
        elif kind == KIND_MESH:
            force = mesh_force(delta, rate, model[rec + COL_K], model[rec + COL_C],
                               model[rec + COL_HALF_B], model[rec + COL_SIGMA])
        else:
            force = model[rec + COL_K] * delta + model[rec + COL_C] * rate
        forces[j] = force
        rec += PACK_RECORD
    # Engine torque P(c) - s Q(c), both by Horner's rule.
    i = int(model[PACK_EXCITATION])
    n_h = int(model[i + 1])
    p = model[i + 2 + n_h]
    for k in range(n_h - 1, -1, -1):
        p = p * cos_phase + model[i + 2 + k]
    q = 0.0
    for k in range(n_h - 1, -1, -1):
        q = q * cos_phase + model[i + 3 + n_h + k]
    torque = p - sin_phase * q
    row = int(model[PACK_MOBILITY])
    gain = int(model[PACK_GAIN])
    drag = int(model[PACK_DRAG])
    for i in range(n):
        acc = model[gain + i] * torque + model[drag + i]
        for j in range(n):
            acc -= model[row + j] * forces[j]
        row += n
        out[i] = y[n + i]
        out[n + i] = acc


@jitable
def packed_omega(model):
    """Return the firing angular frequency Omega_p of a packed model [rad/s]."""
    return model[int(model[PACK_EXCITATION])]


@jitable
def packed_rhs(t, y, out, forces, model):
    """Evaluate the equations of motion of a packed model; as :func:`relative_rhs`.

    The same equations, with all parameters in one array (see
    :func:`pack_model`): this is the form the compiled integrator calls.

    :param t: time [s]
    :param y: state [delta (n), rate (n)]
    :param out: output derivative, same shape as y (written in place)
    :param forces: work array of the n coupling forces [N·m or N] (written in place)
    :param model: packed model
    """
    phase = packed_omega(model) * t
    packed_rhs_at_phase(math.cos(phase), math.sin(phase), y, out, forces, model)


@functools.lru_cache(maxsize=None)
def _chebyshev_bases(n):
    """Return the power-basis coefficients of T_0..T_n and U_0..U_(n-1), rows (read-only)."""
    t = np.zeros((n + 1, n + 1))
    u = np.zeros((max(n, 1), max(n, 1)))
    t[0, 0] = 1.0
    if n >= 1:
        t[1, 1] = 1.0
        u[0, 0] = 1.0
    if n >= 2:
        u[1, 1] = 2.0
    for k in range(2, n + 1):  # T_k = 2c T_(k-1) - T_(k-2)
        t[k, 1:] = 2.0 * t[k - 1, :-1]
        t[k] -= t[k - 2]
    for k in range(2, n):  # U_k = 2c U_(k-1) - U_(k-2)
        u[k, 1:] = 2.0 * u[k - 1, :-1]
        u[k] -= u[k - 2]
    t.setflags(write=False)
    u.setflags(write=False)
    return t, u[:n, :n]


def engine_polynomials(excitation):
    """Return ``(P, Q)``, power-basis coefficients with ``T_E = P(c) - sin(Omega t) Q(c)``.

    ``c = cos(Omega t)``; see the module docstring.  P has n + 1 coefficients
    [N·m], Q has n [N·m].

    :param excitation: packed excitation [T_M, Omega, n, C_1..C_n, S_1..S_n]
    """
    n = int(excitation[2])
    t, u = _chebyshev_bases(n)
    cos_terms = np.concatenate(([excitation[0]], excitation[3:3 + n]))
    return cos_terms @ t, np.asarray(excitation[3 + n:3 + 2 * n]) @ u


def pack_load(model, drag_accel, excitation):
    """Overwrite the load (g_D and engine torque) of a packed model in place.

    Return False, leaving ``model`` unchanged, where the excitation has a
    different number of harmonics than the packed one (then repack).

    :param model: packed model (see :func:`pack_model`)
    :param drag_accel: g_D, shape (n,)
    :param excitation: packed engine excitation
    """
    i = int(model[PACK_EXCITATION])
    n_h = int(excitation[2])
    if n_h != int(model[i + 1]):
        return False
    p, q = engine_polynomials(excitation)
    drag = int(model[PACK_DRAG])
    model[drag:drag + len(drag_accel)] = drag_accel
    model[i] = excitation[1]
    model[i + 2:i + 3 + n_h] = p
    model[i + 3 + n_h:i + 3 + 2 * n_h] = q
    return True


def pack_model(mobility, engine_gain, drag_accel, couplings, clutch_tables, excitation):
    """Return the packed model read by :func:`packed_rhs` (see module docstring).

    :param mobility: A, shape (n, n)
    :param engine_gain: g_E, shape (n,)
    :param drag_accel: g_D, shape (n,)
    :param couplings: packed coupling parameters, shape (n, N_COUPLING_COLS)
    :param clutch_tables: packed clutch tables, shape (n, L)
    :param excitation: packed engine excitation
    """
    n = len(engine_gain)
    excitation = np.asarray(excitation, dtype=float).ravel()
    p, q = engine_polynomials(excitation)
    engine = np.concatenate(([excitation[1], len(q)], p, q))
    i_mobility = PACK_HEADER
    i_gain = i_mobility + n * n
    i_drag = i_gain + n
    i_excitation = i_drag + n
    i_couplings = i_excitation + len(engine)
    records = np.zeros((n, PACK_RECORD))
    records[:, :N_COUPLING_COLS] = couplings
    tables = []
    end = i_couplings + PACK_RECORD * n
    for j in range(n):
        if int(couplings[j, COL_KIND]) == KIND_CLUTCH:
            table = clutch_tables[j]
            length = CLUTCH_HEADER + 3 * int(table[5] + table[6])
            records[j, 5] = end
            tables.append(table[:length])
            end += length
    header = [n, i_mobility, i_gain, i_drag, i_excitation, i_couplings]
    return np.ascontiguousarray(np.concatenate(
        [np.array(header, dtype=float), np.ravel(mobility), engine_gain, drag_accel,
         engine, records.ravel()] + tables), dtype=float)
