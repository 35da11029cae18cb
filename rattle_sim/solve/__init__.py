"""Solving the model.

The compiled kernels, the engines (integrators), the scipy reference, traces and
steady state.
"""

__all__ = ['dopri', 'engines', 'reference', 'rhs', 'simulate', 'trace']
