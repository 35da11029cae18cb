"""The figures: the driveline's modes and motions, studies' rattle maps, continuation branches.

:mod:`rattle_sim.plots.files` is the one place that writes a figure to a file.
"""
