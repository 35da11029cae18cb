"""The engines that integrate the one model, interchangeable behind one stepper interface.

A *stepper* (:class:`rattle_sim.solve.stepper.Stepper`, the base of both) holds the
relative state of one scenario and advances it on the uniform output grid: ``t``,
``y``, ``layout``, ``advance(t_end, record=True, out=None)``, ``row_capacity(t_end)``,
``set_load(excitation, drag_accel)``, ``counters()`` and ``describe()``.  The base
owns the time, the grid, the rows and the counters; each engine implements its step.

Every engine is built from a scenario and one :class:`EngineOptions`:

* ``exact`` (the default): the event-driven propagation of the laws' non-smooth
  limit sigma -> infinity, mode by mode with cached exponentials
  (:mod:`rattle_sim.solve.exact`); its ``advance(t_end, record=False)`` steps
  coarsely without output;
* ``dopri5``: the compiled Dormand-Prince integration of the smoothed model
  (the paper's method, and the reference engine).
"""

from dataclasses import dataclass

from rattle_sim.errors import ParameterError
from rattle_sim.solve.dopri import DEFAULT_RTOL, DopriStepper
from rattle_sim.solve.exact import ExactStepper

__all__ = ['DEFAULT_ENGINE', 'DEFAULT_SAMPLE_RATE_HZ', 'ENGINE_NAMES', 'EngineOptions',
           'make_stepper']

#: Default output sample rate [Hz]; resolves the ~4.5 kHz impact ringing (see README).
DEFAULT_SAMPLE_RATE_HZ = 100_000.0

#: Stepper class of each engine, by name.
ENGINES = {ExactStepper.name: ExactStepper, DopriStepper.name: DopriStepper}

#: Names of the engines, as ``--engine`` spells them.
ENGINE_NAMES = tuple(ENGINES)

#: The engine used unless told otherwise.
DEFAULT_ENGINE = 'exact'


@dataclass(frozen=True)
class EngineOptions:
    """Settings of an engine; each engine reads those it has.

    :param sample_rate_hz: output sample rate [Hz]
    :param rtol: relative tolerance (``dopri5``; the ``exact`` engine has none)
    :param compiled: run the compiled kernels (False runs the same code as Python)
    """

    sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ
    rtol: float = DEFAULT_RTOL
    compiled: bool = True

    def __post_init__(self) -> None:
        """Validate the settings."""
        for name in ('sample_rate_hz', 'rtol'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value > 0.0 or value == float('inf'):
                raise ParameterError(name, value, 'must be a finite positive number')


def make_stepper(engine: str, scenario, options: EngineOptions = EngineOptions()):
    """Return a stepper of ``engine`` for ``scenario``, started at its static point.

    :param engine: one of :data:`ENGINE_NAMES`
    :param scenario: the resolved scenario
    :param options: the engine settings
    :raises ParameterError: for an unknown engine
    """
    try:
        cls = ENGINES[engine]
    except KeyError:
        raise ParameterError('engine', engine, f'must be one of {list(ENGINE_NAMES)}') from None
    return cls(scenario, options)
