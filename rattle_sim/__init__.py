"""rattle_sim: driveline gear-rattle simulator after Yoon & Kim (2015).

The numerical core (couplings, driveline assembly, integration, analysis and
bag I/O) imports without rclpy; the ROS 2 node is a thin layer over it.
"""

import os

__all__ = ['__version__']

__version__ = '0.1.0'

# The numerical core works on matrices of a few dozen rows at most, where BLAS worker
# threads only cost: idle OpenBLAS workers spin, and on a small machine they take a core
# from the integration (the exact engine ran 40 % slower on 2 cores).  Effective when
# numpy is not imported yet; OPENBLAS_NUM_THREADS set by the caller wins.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
