"""The command-line tools.

``rattle-sim``, ``rattle-analyze``, the benchmarks, the paper tables, the demo and plots.
"""

__all__ = ['analyze', 'bench', 'cli', 'demo', 'node_bench', 'plots', 'reproduce', 'ros_session']
