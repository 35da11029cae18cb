"""The driveline model.

Units, coupling laws, the driveline, presets, the engine, scenarios, the static
operating point and linear analysis.
"""

__all__ = [
    'conditions', 'driveline', 'engine', 'laws', 'linear', 'operating_point', 'presets',
    'scenario', 'units',
]
