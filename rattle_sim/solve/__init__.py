"""Solving the model.

The compiled kernels, the engines (integrators), the scipy reference, traces and
steady state.
"""
