"""A calibration end to end, the layer under the ``rattle-sim calibrate`` verb.

:func:`calibrate` takes a targets file (or a shipped name) to its result: load and
validate it, check every parameter on every preset and build the cells of the
initial point (so that a bad file fails in one line before a cluster starts), start
a Dask cluster (or connect to one), fit, and write the calibrated presets and the
report into the output folder.
"""

from pathlib import Path
import sys
import time
from typing import Optional, TextIO, Union

from rattle_sim.calibration.evaluator import EVALUATIONS_FOLDER, Evaluator, initial_point
from rattle_sim.calibration.fit import fit
from rattle_sim.calibration.report import Calibration, write_outputs
from rattle_sim.calibration.targets import load_targets, Targets
from rattle_sim.errors import InputError
from rattle_sim.studies.runner import dask_client

__all__ = ['DEFAULT_ROOT', 'calibrate', 'default_out']

#: Folder that holds each calibration's output folder by default.
DEFAULT_ROOT = Path('calibrations')


def default_out(targets: Targets) -> Path:
    """Return the default output folder of ``targets``: ``calibrations/<name>``."""
    return DEFAULT_ROOT / targets.name


def calibrate(targets: Union[str, Targets], *, out: Union[str, Path, None] = None,
              workers: Optional[int] = None, scheduler: Optional[str] = None,
              resume: bool = False, engine: Optional[str] = None,
              duration_s: Optional[float] = None,
              stream: Union[TextIO, None] = sys.stderr, client=None) -> Calibration:
    """Fit the parameters of a targets file and write the calibrated presets.

    :param targets: a targets file path, a shipped name (``paper``) or a Targets
    :param out: output folder (default ``calibrations/<name>``)
    :param workers: local worker processes (default: one per core)
    :param scheduler: address of an existing Dask scheduler
    :param resume: reuse the cells stored in ``out`` by an earlier run
    :param engine: engine overriding the targets' ``options.engine``
    :param duration_s: fixed simulated duration per cell [s] overriding ``options``
    :param stream: progress output (None: quiet)
    :param client: a connected Dask client to use
    :raises InputError: for a bad targets file, or an output folder that holds an
        earlier calibration (without ``resume``)
    """
    start = time.monotonic()
    t = load_targets(targets) if isinstance(targets, str) else targets
    out = Path(out) if out is not None else default_out(t)
    if (out / EVALUATIONS_FOLDER).exists() and not resume:
        raise InputError(f'{out} already holds a calibration: pass --resume to reuse its '
                         'cells, or choose another --out')
    probe = Evaluator(t, client=None, out=out, engine=engine, duration_s=duration_s)
    engine_name = probe.cells(initial_point(t))[0].settings.engine  # validates every cell
    out.mkdir(parents=True, exist_ok=True)

    def run(connected) -> Calibration:
        evaluator = Evaluator(t, client=connected, out=out, engine=engine,
                              duration_s=duration_s, resume=resume, stream=stream)
        result = fit(t, evaluator, stream=stream)
        return Calibration(t, result, engine_name, evaluator.cluster, out, evaluator.computed,
                           evaluator.reused, time.monotonic() - start)

    if client is not None:
        calibration = run(client)
    else:
        with dask_client(workers=workers, scheduler=scheduler) as connected:
            calibration = run(connected)
    calibration.wall_s = time.monotonic() - start
    write_outputs(calibration)
    return calibration
