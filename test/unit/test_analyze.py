"""Offline analysis on constructed recordings (no ROS)."""

import numpy as np
import pytest

from rattle_sim.ros.analysis import analyze_rows, split_segments
from rattle_sim.solve.trace import SampleLayout, TraceSpec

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


def _reference(rows, spec, cycles):
    """Return ``(condition, P-P engaged, P-P unloaded, impact)`` per segment, by hand.

    Written out independently of the streaming analysis: the segment's last
    ``cycles`` firing cycles are the samples later than its last sample minus the
    window (with the trace module's edge tolerance); the P-P is max - min there.
    """
    layout = spec.layout
    out = []
    for start, stop, condition in split_segments(rows[:, -3]):
        seg = rows[start:stop]
        window_s = cycles / float(np.median(seg[:, -1]))
        last = seg[seg[:, 0] > seg[-1, 0] - window_s * (1 + 1e-9)]
        pp = [float(np.ptp(last[:, layout.column(n, 'accel')]))
              for n in ('engaged_mesh', 'unloaded_mesh')]
        out.append((condition, *pp))
    return out


@pytest.mark.parametrize('batch_rows', [1, 37, 1000, 100_000])
def test_streaming_gives_the_same_segments_whatever_the_batch_size(batch_rows):
    """The analysis streamed in batches of any size equals the whole-array reference."""
    rows, spec = _recording()
    rows[:, -1] = np.where(rows[:, 0] < 0.5, 60.0, 66.0)  # a speed change inside the WOT run
    got = analyze_rows(rows, spec, cycles=20, batch_rows=batch_rows)
    assert [(s['condition'], s['engaged']['pp_acceleration_m_s2'],
             s['unloaded']['pp_acceleration_m_s2']) for s in got] == _reference(rows, spec, 20)
    assert got[0]['firing_hz'] == float(np.median(rows[rows[:, -3] == 1.0, -1]))
    assert [s['samples'] for s in got] == [10_000, 10_000]


def test_the_median_of_counted_values_is_numpys_median():
    """Firing frequency and speed medians from value counts equal np.median of the samples."""
    from rattle_sim.ros.analysis import _count, _median
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 10, 11, 1000):
        values = rng.choice([60.0, 61.5, 66.0, 100.0], size=n)
        counts = {}
        _count(counts, values[: n // 2])
        _count(counts, values[n // 2:])
        assert _median(counts) == np.median(values)


def test_a_segment_shorter_than_two_windows_is_not_steady():
    """A 0.5 s coast run with 20-cycle windows (0.33 s) is reported, but not as steady."""
    rows, spec = _recording()
    rows = rows[rows[:, 0] <= 1.5]
    wot, coast = analyze_rows(rows, spec, cycles=20)
    assert wot['steady'] and not coast['steady'] and not coast['converged']
    assert coast['window_start_s'] == pytest.approx(1.5 - 20 / 60.0, abs=2e-4)


def test_a_measurement_band_reports_the_low_tone_under_the_ringing():
    """With --band-hz the segment also reports P-P below the band: the 60 Hz tone alone."""
    rows, spec = _recording(rate_hz=100_000.0)
    layout = spec.layout
    t = rows[:, 0]
    ringing = 40.0 * np.sin(2 * np.pi * 4500.0 * t)  # mesh-mode ringing above the band
    rows[:, layout.column('engaged_mesh', 'accel')] += ringing
    wot, coast = analyze_rows(rows, spec, cycles=20, band_hz=1000.0)
    for segment in (wot, coast):
        assert segment['band_hz'] == 1000.0
        engaged = segment['engaged']
        assert engaged['pp_acceleration_m_s2'] > 80.0
        assert engaged['pp_band_limited_m_s2'] == pytest.approx(2.0, rel=2e-3)
    plain, _ = analyze_rows(rows, spec, cycles=20)
    assert plain['band_hz'] is None and plain['engaged']['pp_band_limited_m_s2'] is None
