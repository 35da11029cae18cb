"""Shared builders for the numeric tests: hand-made drivelines wrapped as scenarios."""

import os
from pathlib import Path
from typing import Callable, Sequence, Union

import numpy as np
import pytest

# The numba JIT cache lives in the repository (see the Makefile); default to it so that a
# bare `pytest` run does not recompile the integrator.
os.environ.setdefault('NUMBA_CACHE_DIR', str(Path(__file__).resolve().parents[1] / '.numba_cache'))

#: pytester runs a downstream package's tests against the rattle_sim plugin.
pytest_plugins = ['pytester']

from rattle_sim.model.driveline import Driveline  # noqa: E402
from rattle_sim.model.engine import TorqueProfile  # noqa: E402
from rattle_sim.model.scenario import Scenario  # noqa: E402


def make_scenario(driveline: Driveline, damping: Sequence[float], profile: TorqueProfile,
                  omega: float, deflections: Union[Sequence[float], None] = None) -> Scenario:
    """Return a Scenario around a hand-made driveline (no preset, no drags).

    :param driveline: the driveline
    :param damping: viscous damping per coupling
    :param profile: engine torque profile
    :param omega: firing angular frequency [rad/s]
    :param deflections: initial relative displacements (default zeros)
    """
    n = driveline.n_couplings
    damping = np.asarray(damping, dtype=float)
    deflections = np.zeros(n) if deflections is None else np.asarray(deflections, dtype=float)
    stiffness = np.array([c.law.stage_stiffness(d)
                          for c, d in zip(driveline.couplings, deflections)])
    return Scenario(preset=None, condition='wot', rpm=omega * 60.0 / (4.0 * np.pi), throttle=1.0,
                    driveline=driveline, model=driveline.assemble(damping), profile=profile,
                    omega=float(omega), drag_torques=np.zeros(driveline.n_dof),
                    static_forces=np.zeros(n), static_deflections=deflections,
                    stiffness=stiffness, damping=damping, damping_ratio=0.0)


@pytest.fixture
def scenario_factory() -> Callable[..., Scenario]:
    """Return :func:`make_scenario`, the builder of hand-made scenarios."""
    return make_scenario


#: The longest tests (10 s or more each on 2 cores), started first: with the test
#: processes side by side (``make test``), none of them is left to run alone at the end.
LONGEST = (
    'examples/tip_out_shaper/test/test_tip_out.py::',
    'test/node/test_demo.py::',
    'test/system/test_studies.py::test_a_killed_study_resumes_computing_only_the_missing_cells',
    'test/system/test_calibration.py::test_a_common_damping_ratio',
    'test/system/test_calibration.py::test_per_coupling_damping_ratios',
    'test/system/test_calibration.py::test_an_impact_type_the_bounds_cannot_reach',
    'test/system/test_real_output.py::test_every_real_output_block',
    'test/system/test_studies.py::test_the_guideline_report_runs_on_a_small_built_in_study',
    'test/system/test_studies.py::test_design_check',
    'test/node/test_recording.py::test_replaying_a_60_s_recording_streams_in_under_300_mb',
    'test/node/test_node_startup.py::test_every_config_file_starts_the_node',
    'test/system/test_package_build.py::',
    'test/node/test_recording.py::test_a_full_disk_under_the_node_keeps_what_was_written',
)


def pytest_collection_modifyitems(config, items) -> None:
    """Run the longest tests first, in the order above (the order of the others stays)."""
    def rank(item) -> int:
        return next((i for i, prefix in enumerate(LONGEST) if item.nodeid.startswith(prefix)),
                    len(LONGEST))
    items.sort(key=rank)
