"""Offline analysis on constructed recordings (no ROS)."""

import numpy as np
import pytest

from rattle_sim.solve.trace import SampleLayout, TraceSpec
from rattle_sim.tools.analyze import analyze_rows, split_segments

HB = 0.05e-3
ROLES = {'engaged_mesh': 'engaged_mesh', 'unloaded_mesh': 'unloaded_mesh',
         'clutch': 'clutch_damper', 'damper': 'clutch_damper'}


def test_segments_follow_the_recorded_throttle():
    """Runs of throttle 1, in between and 0 become wot, mixed and coast segments."""
    throttle = [1.0, 1.0, 1.0, 0.4, 0.6, 0.0, 0.0, 1.0]
    assert split_segments(throttle) == [(0, 3, 'wot'), (3, 5, 'mixed'), (5, 7, 'coast'),
                                        (7, 8, 'wot')]
    assert split_segments([]) == []


def _recording(rate_hz: float = 10_000.0, firing_hz: float = 60.0):
    """Return rows of 1 s WOT (always in contact) then 1 s coast (rattling both flanks)."""
    names = ('clutch_damper', 'input_shaft', 'engaged_mesh', 'unloaded_mesh', 'drive_shaft')
    layout = SampleLayout(names, ROLES)
    columns = layout.column_names() + ['throttle', 'engine_rpm', 'firing_hz']
    t = np.arange(1, int(2 * rate_hz) + 1) / rate_hz
    rows = np.zeros((len(t), len(columns)))
    rows[:, 0] = t
    wot = t <= 1.0
    rows[:, -3] = np.where(wot, 1.0, 0.0)
    rows[:, -2] = 1800.0
    rows[:, -1] = firing_hz
    phase = 2 * np.pi * firing_hz * t
    unloaded = np.where(wot, 2 * HB, 2 * HB * np.sin(phase))  # coast: both flanks per cycle
    rows[:, layout.column('unloaded_mesh', 'delta')] = unloaded
    rows[:, layout.column('engaged_mesh', 'delta')] = 2 * HB
    rows[:, layout.column('unloaded_mesh', 'accel')] = np.where(wot, 3.0, 50.0) * np.cos(phase)
    rows[:, layout.column('engaged_mesh', 'accel')] = 1.0 * np.cos(phase)
    return rows, TraceSpec(layout, (HB, HB))


def test_each_segment_reports_its_last_window():
    """P-P, impact type and impacts per cycle per segment equal the constructed traces."""
    rows, spec = _recording()
    wot, coast = analyze_rows(rows, spec, cycles=20)
    assert (wot['condition'], coast['condition']) == ('wot', 'coast')
    assert wot['unloaded']['impact'] == 'no-impact'
    assert wot['unloaded']['pp_acceleration_m_s2'] == pytest.approx(6.0, rel=1e-3)
    assert coast['unloaded']['impact'] == 'double-sided'
    assert coast['unloaded']['pp_acceleration_m_s2'] == pytest.approx(100.0, rel=1e-3)
    # sin crosses into contact twice per cycle (once per flank).
    assert coast['unloaded']['impacts_per_cycle'] == pytest.approx(2.0, abs=0.1)
    assert coast['window_s'] == pytest.approx(20 / 60.0)
    assert wot['steady'] and coast['steady'] and wot['converged']
