"""The smoothed steps of the paper's laws (tanh smoothing, sigma_c and sigma_g).

The paper smooths each non-smooth law with ``tanh(sigma x)`` (§3.2, §3.3).
These kernels are written in the subset of Python that numba compiles
(:mod:`rattle_sim.jit`) and are inlined into every law's force kernel.
"""

import math

from rattle_sim.jit import jitable

__all__ = ['saturating_tanh', 'smooth_step', 'TANH_SATURATION']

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
