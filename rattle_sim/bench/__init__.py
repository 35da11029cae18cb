"""The benchmarks behind ``rattle-sim bench``: the engines, the node, recording and studies.

Each prints its figures and can write a dated page under ``docs/benchmarks``
(:mod:`rattle_sim.bench.page`); none is a test: their goals are targets to read, not
assertions.
"""
