"""The driveline model.

Units, coupling laws, the driveline, presets, the engine, scenarios, the static
operating point and linear analysis.
"""
