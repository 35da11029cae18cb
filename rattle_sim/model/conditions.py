"""The operating conditions of the paper: wide-open throttle and coast, and in between."""

import enum

__all__ = ['Condition', 'condition_for_throttle', 'CONDITIONS', 'DEFAULT_RPM']


class Condition(str, enum.Enum):
    """An operating condition: WOT (§4.1), coast after a tip-out (§4.2), or a blend."""

    WOT = 'wot'
    COAST = 'coast'
    MIXED = 'mixed'

    def __str__(self) -> str:
        """Return the condition's name as the command line spells it."""
        return self.value


#: The conditions a scenario is built for (a throttle between them is ``mixed``).
CONDITIONS = (Condition.WOT.value, Condition.COAST.value)

#: The engine speed of a condition where none is given [rev/min]: the paper's WOT tables
#: start at 1800 rpm, its coast results are at 3000 rpm (Table 6).
DEFAULT_RPM = {Condition.WOT.value: 1800.0, Condition.COAST.value: 3000.0}


def condition_for_throttle(throttle: float) -> Condition:
    """Return ``wot`` for throttle 1, ``coast`` for 0 and ``mixed`` in between."""
    if throttle >= 1.0:
        return Condition.WOT
    if throttle <= 0.0:
        return Condition.COAST
    return Condition.MIXED
