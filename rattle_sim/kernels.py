"""Coupling laws and the relative-coordinate right-hand side, as pure kernels.

Every function here is a pure function of scalar arguments and packed
arrays, written in the subset of Python that numba compiles (see
:mod:`rattle_sim.jit`).  The same code runs as plain Python (the reference
path) and inlined in the compiled integrator.  :mod:`rattle_sim.couplings`
vectorizes them for arrays.

The packed layouts are built by :mod:`rattle_sim.driveline`:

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
"""

import math

from rattle_sim.jit import jitable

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
    """Return the smoothed unit step (1 + tanh z) / 2, exactly 0 or 1 when saturated."""
    if z > TANH_SATURATION:
        return 1.0
    if z < -TANH_SATURATION:
        return 0.0
    return 0.5 * (1.0 + math.tanh(z))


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
def clutch_torque(delta, rate, table):
    """Return the total clutch damper torque T_C (Eq. 21) [N·m].

    T_C = T_S(d) + 1/2 H(d) tanh(sigma rate) + T_SPr(d), with d = delta - phi_pr.
    The stiffness and hysteresis sums share their smoothed steps.

    :param delta: clutch twist delta_1 [rad]
    :param rate: twist rate [rad/s]
    :param table: packed clutch table
    """
    sigma = table[7]
    n_pos = int(table[5])
    n_neg = int(table[6])
    d = delta - table[4]
    stiff = table[0] * d
    width = table[1]
    base = CLUTCH_HEADER
    for i in range(n_pos):
        x = d - table[base + 3 * i]
        up = smooth_step(sigma * x)
        stiff += table[base + 3 * i + 1] * x * up
        width += table[base + 3 * i + 2] * up
    base = CLUTCH_HEADER + 3 * n_pos
    for i in range(n_neg):
        x = d + table[base + 3 * i]
        down = smooth_step(-sigma * x)
        stiff += table[base + 3 * i + 1] * x * down
        width += table[base + 3 * i + 2] * down
    torque = stiff + 0.5 * width * saturating_tanh(sigma * rate)
    if table[2] != 0.0 or table[3] != 0.0:
        torque += clutch_preload_torque(d, table)
    return torque


@jitable
def mesh_contact(delta, half_backlash, sigma):
    """Return the smoothed contact indicator of a gear mesh (0 in the gap, 1 in contact).

    :param delta: relative mesh displacement [m]
    :param half_backlash: b/2 [m]
    :param sigma: smoothing factor sigma_g [1/m]
    """
    return smooth_step(sigma * (delta - half_backlash)) + \
        smooth_step(-sigma * (delta + half_backlash))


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
