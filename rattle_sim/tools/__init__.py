"""The command-line tools.

``rattle-sim``, ``rattle-analyze``, the benchmarks, the paper tables, the demo and plots.
"""
