"""Periodic orbits of the exact engine: the steady state by shooting, stability, continuation.

* :mod:`~rattle_sim.orbits.monodromy`: the state-transition matrix over a span, mode
  exponentials and saltation matrices at the events;
* :mod:`~rattle_sim.orbits.shooting`: the period map, damped Newton, Floquet multipliers,
  the orbit's window and contact margins;
* :mod:`~rattle_sim.orbits.steady`: the steady state by ``method`` auto, shooting or
  simulate (with the acceptance rules of auto);
* :mod:`~rattle_sim.orbits.continuation`: the orbit followed over a parameter, grazing and
  stability loss located by bisection.
"""

__all__ = ['continuation', 'monodromy', 'shooting', 'steady']
