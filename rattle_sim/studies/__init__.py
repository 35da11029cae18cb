"""Design studies: factorials over preset paths, speeds and conditions, run on Dask.

* :mod:`~rattle_sim.studies.spec`: the study file and its schema; the built-in studies;
* :mod:`~rattle_sim.model.paths`: paths into a preset's merged data;
* :mod:`~rattle_sim.studies.expand`: a study's cells, resolved, validated and hashed;
* :mod:`~rattle_sim.studies.cells`: one cell, a pure function of its inputs and settings;
* :mod:`~rattle_sim.studies.runner`: Dask distributed (LocalCluster or a scheduler);
* :mod:`~rattle_sim.studies.store`: Parquet + CSV results, the journal, resume by hash;
* :mod:`~rattle_sim.studies.progress`: the progress line;
* :mod:`~rattle_sim.plots.study`: the rattle map and one-factor curves;
* :mod:`~rattle_sim.studies.clutch`: a clutch characteristic as the guidelines read it;
* :mod:`~rattle_sim.studies.guidelines`: the paper's five guidelines against the studies;
* :mod:`~rattle_sim.studies.design_check`: the check of a user's clutch;
* :mod:`~rattle_sim.studies.api`: all of it end to end, under the command-line verbs;
* :mod:`~rattle_sim.bench.study`: study throughput with 1 and 2 workers.
"""

from rattle_sim.studies.api import run, run_design_check, run_guidelines, StudyRun
from rattle_sim.studies.expand import expand
from rattle_sim.studies.spec import builtin_studies, load_study, parse_study, StudySpec

__all__ = ['StudyRun', 'StudySpec', 'builtin_studies', 'expand', 'load_study', 'parse_study',
           'run', 'run_design_check', 'run_guidelines']
