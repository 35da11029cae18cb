"""Shared builders for the numeric tests: hand-made drivelines wrapped as scenarios."""

import os
from pathlib import Path
from typing import Callable, Sequence, Union

import numpy as np
import pytest

# The numba JIT cache lives in the repository (see the Makefile); default to it so that a
# bare `pytest` run does not recompile the integrator.
os.environ.setdefault('NUMBA_CACHE_DIR', str(Path(__file__).resolve().parents[1] / '.numba_cache'))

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
