"""Calibration: fit model parameters to measured P-P and impact types (``rattle-sim calibrate``).

* :mod:`~rattle_sim.calibration.targets`: the targets file and its schema; the shipped ones;
* :mod:`~rattle_sim.calibration.evaluator`: parameter points as study cells, run on Dask;
* :mod:`~rattle_sim.calibration.objective`: log-ratio residuals and impact-type penalties;
* :mod:`~rattle_sim.calibration.fit`: the start sample, least_squares and the uncertainty;
* :mod:`~rattle_sim.calibration.report`: the report (text, JSON) and the calibrated presets;
* :mod:`~rattle_sim.calibration.api`: all of it end to end, under the command-line verb.
"""

from rattle_sim.calibration.api import calibrate
from rattle_sim.calibration.report import Calibration
from rattle_sim.calibration.targets import builtin_targets, load_targets, Targets

__all__ = ['Calibration', 'Targets', 'builtin_targets', 'calibrate', 'load_targets']
