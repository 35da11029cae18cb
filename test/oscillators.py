"""Small test drivelines with closed-form answers, shared by the engine and the orbit tests.

A two-inertia pair ``a``-``b`` on one coupling.  With a linear shaft and three engine
harmonics it is the forced linear oscillator ``x'' + A c x' + A k x = g T(t)`` in the
relative coordinate ``x`` (``A`` the mobility ``1/I_a + 1/I_b``, ``g = 1/I_a`` the gain
of the engine torque ``T(t) = T_M + sum_k a_k cos(k Omega t + phi_k)``), whose steady
harmonic response is known in closed form.
"""

import math

import numpy as np

from rattle_sim.model.driveline import Coupling, Driveline, Inertia
from rattle_sim.model.engine import TorqueProfile
from rattle_sim.model.laws import LinearShaft
from rattle_sim.model.scenario import Scenario

#: Inertias of the pair [kg m^2].
I_A, I_B = 0.2, 0.05
#: Shaft stiffness [N m/rad] and damping [N m s/rad].
K, C = 100.0, 0.05
MOBILITY = 1.0 / I_A + 1.0 / I_B
GAIN = 1.0 / I_A
#: Mean engine torque [N m].
T_MEAN = 5.0
#: Engine harmonics: amplitude [N m], phase [rad].
HARMONICS = ((3.0, 0.4), (1.5, -1.1), (0.7, 2.0))
#: Fundamental angular frequency [rad/s].
OMEGA = 2.0 * math.pi * 13.0


def two_inertias(law, damping: float, profile: TorqueProfile, omega: float, factory,
                 inertias=(I_A, I_B), name: str = 'clutch_damper') -> Scenario:
    """Return the scenario of two inertias on one coupling ``law`` (``factory`` builds it)."""
    driveline = Driveline('pair', (Inertia('a', inertias[0]), Inertia('b', inertias[1])),
                          (Coupling(name, law, {'a': 1.0, 'b': -1.0}),), 'a')
    return factory(driveline, [damping], profile, omega)


def forced_oscillator(factory, name: str = 'clutch_damper') -> Scenario:
    """Return the forced linear oscillator (a linear shaft, the three harmonics)."""
    amplitudes, phases = zip(*HARMONICS)
    return two_inertias(LinearShaft(K), C, TorqueProfile(T_MEAN, amplitudes, phases), OMEGA,
                        factory, name=name)


def harmonic_response(t, order: int = 0) -> np.ndarray:
    """Return the ``order``-th time derivative of the oscillator's steady response at ``t``.

    ``x_p(t) = g T_M / (A k) + sum_k Re(z_k exp(i k Omega t))``, with
    ``z_k = g a_k exp(i phi_k) / (A k - (k Omega)^2 + i k Omega A c)`` [rad, rad/s^order].
    """
    s = np.asarray(t, dtype=float)
    total = (GAIN * T_MEAN / (MOBILITY * K) if order == 0 else 0.0) + np.zeros_like(s)
    for k, (a, ph) in enumerate(HARMONICS, start=1):
        w = k * OMEGA
        z = GAIN * a * np.exp(1j * ph) / (MOBILITY * K - w ** 2 + 1j * w * MOBILITY * C)
        total = total + ((1j * w) ** order * z * np.exp(1j * w * s)).real
    return total
