"""The pytest plugin (rattle_sim.testing) as another package's tests use it: lock-step, inputs.

These tests use the plugin's fixtures the way a downstream package does (the entry
point registers them); each starts the installed ``sim_node``.
"""

import os
import struct
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _bits(values) -> bytes:
    return struct.pack(f'<{len(values)}d', *values)


def _fields(msg) -> tuple:
    """Return a message's content with every float as its bits (serialized CDR has padding)."""
    if hasattr(msg, 'clock'):
        return (msg.clock.sec, msg.clock.nanosec)
    if hasattr(msg, 'position'):
        return (msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.name),
                _bits(msg.position), _bits(msg.velocity), _bits(msg.effort))
    return (msg.layout.dim[0].label, _bits(msg.data))


def _session_script(sim) -> list:
    """Run a scripted session (WOT, a tip-out, a new speed); return every message's fields."""
    sim.step(0.02)
    sim.publish('throttle', 0.0)
    sim.step(0.03)
    sim.publish('engine_speed', 2400.0)
    sim.publish('throttle', 0.5)
    for _ in range(5):
        sim.step(0.001)
    return [[_fields(m) for m in box]
            for box in (sim.joint_states, sim.mesh_accelerations, sim.clock)]


def test_two_runs_of_a_lock_step_session_publish_the_same_bits(rattle_sim_session):
    """The outputs are a function of the inputs and the steps alone (clutch A rattles).

    The second run shares the machine with two busy processes: its load changes nothing.
    """
    first = _session_script(rattle_sim_session('clutch_a'))
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    try:
        second = _session_script(rattle_sim_session('clutch_a'))
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert [len(box) for box in first] == [56, 56, 56]  # t = 0 and every period stepped
    assert first == second


def test_a_step_publishes_every_period_and_an_input_applies_from_the_next_step(rattle_sim):
    rattle_sim.step(0.005)
    assert [m.header.stamp.nanosec for m in rattle_sim.joint_states] == \
        [k * 1_000_000 for k in range(6)]
    torque = rattle_sim.latest().effort[0]
    assert torque > 0.0  # WOT drives the clutch damper forward
    rattle_sim.publish('throttle', 0.0)
    rattle_sim.step(0.2)
    assert rattle_sim.latest().effort[0] < 0.0  # coast drags it back
    assert rattle_sim.wait_for(lambda: rattle_sim.diagnostics_values().get('condition') ==
                               'coast', 5.0)


def test_a_step_while_running_is_refused_with_its_reason(rattle_sim_session):
    from rattle_sim.testing import SimNodeError

    sim = rattle_sim_session('clutch_c', lockstep=False)
    with pytest.raises(SimNodeError, match='pause it first'):
        sim.step(0.001)
    t = sim.pause()
    assert sim.step(0.01) == pytest.approx(t + 0.01)
    assert sim.resume() == pytest.approx(t + 0.01)


@pytest.mark.rattle_sim(preset='clutch_c', record=True)
def test_a_recorded_session_is_finalised_when_the_test_ends(rattle_sim):
    rattle_sim.step(0.1)
    assert rattle_sim.bag is not None  # the fixture checks that the bag is finalised


def test_a_reset_starts_the_clock_again_and_the_recording_a_new_segment(rattle_sim_session):
    """/clock restarts at 0; the bag's time goes on, and rattle-analyze segments at the reset."""
    from rattle_sim.ros.analysis import analyze_bag

    sim = rattle_sim_session('clutch_c', record=True)
    sim.step(0.3)
    assert sim.reset() == 0.0
    assert sim.wait_for(lambda: sim.latest('clock').clock.nanosec == 0 and
                        sim.latest('clock').clock.sec == 0, 5.0)
    sim.step(0.2)
    assert sim.latest().header.stamp.nanosec == 200_000_000
    assert sim.stop() == 0
    report = analyze_bag(sim.bag)
    runs = [(s['run'], s['condition']) for s in report['segments']]
    assert runs == [(0, 'wot'), (1, 'wot')]
    first, second = report['segments']
    assert first['end_s'] == pytest.approx(0.3) and second['start_s'] > first['end_s']
    assert second['end_s'] - second['start_s'] == pytest.approx(0.2, abs=2e-5)


_SCRIPT = """
import os, sys
from rattle_sim.testing import SimHandle
sim = SimHandle('clutch_c')
sim.step(0.01)
print(sim.process.pid, sim._log_file.name, flush=True)
if sys.argv[1] == 'stop':
    sim.stop()
elif sys.argv[1] == 'raise':
    raise RuntimeError('the script failed before stop()')
"""


@pytest.mark.parametrize('ending, code', [('stop', 0), ('end', 0), ('raise', 1)])
def test_a_script_stops_its_node_however_it_ends(tmp_path, ending, code):
    """Outside pytest: stop(), the end of the script or an exception; no abort, nothing left.

    A handle still running at the interpreter's exit is stopped then (its spinning thread
    ended first: one left in rcl's wait aborted the interpreter, exit code 134), and the
    node's log file is removed once its text is kept.
    """
    result = subprocess.run([sys.executable, '-c', _SCRIPT, ending], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == code, result.stdout + result.stderr
    assert 'terminate called' not in result.stderr
    pid, log = result.stdout.split()[:2]
    assert not os.path.exists(f'/proc/{pid}') or 'Z' in open(f'/proc/{pid}/stat').read()
    assert not os.path.exists(log)


def test_a_node_that_fails_to_start_fails_the_test_with_its_log(pytester, tmp_path,
                                                                monkeypatch):
    """A downstream test whose sim_node exits at once: the test errors, and says why."""
    fake = tmp_path / 'sim_node'
    fake.write_text('#!/bin/sh\necho "this sim_node cannot start" >&2\nexit 1\n')
    fake.chmod(0o755)
    monkeypatch.setenv('RATTLE_SIM_NODE', str(fake))
    pytester.makepyfile(test_downstream="""
        def test_uses_the_node(rattle_sim):
            rattle_sim.step(0.01)
    """)
    result = pytester.runpytest_subprocess('-p', 'no:cacheprovider', '-q')
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(['*sim_node exited with 1 during start-up*',
                                 '*this sim_node cannot start*'])
