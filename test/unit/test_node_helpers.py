"""ROS-free tests of the node's helpers: parameters, diagnostics, topics and stop requests."""

import math
import os
import signal
import subprocess
import sys

import pytest

from rattle_sim.errors import ParameterError
from rattle_sim.live.pacing import DEFAULT_MAX_CATCH_UP_S
from rattle_sim.ros import diagnostics, topics
from rattle_sim.ros.parameters import PARAMETER_SPECS, validate_parameters
from rattle_sim.ros.shutdown import StopRequest
from rattle_sim.solve.engines import DEFAULT_ENGINE, ENGINE_NAMES
from rattle_sim.solve.trace import GearMetrics, Impact, WindowMetrics
from ros_harness import ROOT


# Parameters (the schema itself: test_parameters.py) ---------------------------------------

def test_the_engine_and_catch_up_parameters():
    specs = {s.name: s for s in PARAMETER_SPECS}
    engine = specs['engine']
    assert (engine.default, engine.read_only, engine.choices) == (DEFAULT_ENGINE, True,
                                                                  ENGINE_NAMES)
    assert specs['max_catch_up_s'].range == (0.0, 60.0) and not specs['max_catch_up_s'].read_only
    assert specs['max_catch_up_s'].default == DEFAULT_MAX_CATCH_UP_S
    assert validate_parameters({'max_catch_up_s': 1}).max_catch_up_s == 1.0
    with pytest.raises(ParameterError, match='unknown engine'):
        validate_parameters({'engine': 'euler'})
    with pytest.raises(ParameterError, match='greater than or equal to 0'):
        validate_parameters({'max_catch_up_s': -0.1})


# Diagnostics ---------------------------------------------------------------------------------

def _gear(impact: Impact, pp: float = 10.0) -> GearMetrics:
    return GearMetrics(pp, impact, 0.0, 0.0, 0.0, 0.0)


def _metrics(unloaded: Impact) -> WindowMetrics:
    return WindowMetrics((_gear(Impact.NONE, 5.0), _gear(unloaded, 123.456789)), (0.1, 0.2),
                         (10.0, 20.0), 0.0, 0.0, 0.3)


def _status(**kwargs):
    args = dict(condition='wot', throttle=1.0, rpm=1800.0, sim_time_s=1.25,
                timing=diagnostics.Timing(0.998, 3, (0.0, 2.5e-3), 0.0, 0),
                metrics=_metrics(Impact.NONE), inputs={'throttle': diagnostics.InputCounter()})
    args.update(kwargs)
    return diagnostics.status(**args)


def test_a_quiet_driveline_is_ok_and_reports_every_figure():
    s = _status()
    assert (s.level, s.message) == (diagnostics.OK, 'no-impact')
    v = s.values
    assert (v['condition'], v['throttle'], v['engine_rpm'], v['sim_time_s']) == \
        ('wot', '1.000', '1800', '1.2500')
    assert (v['real_time_factor'], v['missed_deadlines']) == ('0.998', '3')
    assert (v['lateness_median_ms'], v['lateness_p99_ms']) == ('0.00', '2.50')
    assert (v['dropped_behind_s'], v['dropped_behind_count']) == ('0.000', '0')
    assert (v['throttle_received'], v['throttle_rejected'], v['throttle_lost']) == \
        ('0', '0', '0')
    assert v['recording'] == 'off' and 'recording_error' not in v
    assert v['unloaded_impact'] == 'no-impact'
    assert v['unloaded_pp_acceleration_m_s2'] == '123.457'
    assert all(isinstance(x, str) for x in v.values())


def test_a_measurement_band_adds_the_band_limited_pp_of_each_pair():
    """With diagnostics_band_hz the status carries band_hz and each pair's banded P-P."""
    banded = WindowMetrics((GearMetrics(5.0, Impact.NONE, 0.0, 0.0, 0.0, 0.0, 1.25),
                            GearMetrics(9.0, Impact.NONE, 0.0, 0.0, 0.0, 0.0, 0.5)),
                           (0.1, 0.2), (10.0, 20.0), 0.0, 0.0, 0.3, 1000.0)
    v = _status(metrics=banded).values
    assert (v['band_hz'], v['engaged_pp_band_limited_m_s2'],
            v['unloaded_pp_band_limited_m_s2']) == ('1000', '1.25', '0.5')
    assert 'band_hz' not in _status().values


def test_rattle_warns_and_a_failed_recording_is_an_error():
    rattling = _status(metrics=_metrics(Impact.DOUBLE))
    assert (rattling.level, rattling.message) == (diagnostics.WARN, 'rattle: double-sided')
    failed = _status(metrics=_metrics(Impact.DOUBLE), recording='/tmp/bag',
                     recording_error='No space left on device')
    assert failed.level == diagnostics.ERROR
    assert failed.message == 'recording failed: No space left on device; rattle: double-sided'
    assert failed.values['recording'] == '/tmp/bag'
    assert failed.values['recording_error'] == 'No space left on device'


def test_a_standing_warning_warns_and_no_sample_yet_is_starting():
    s = _status(metrics=None, warnings=['2 publishers on /clock'])
    assert s.level == diagnostics.WARN and s.message == '2 publishers on /clock; starting'
    assert 'unloaded_impact' not in s.values


def test_free_running_has_no_lateness():
    s = _status(timing=diagnostics.Timing(8.0, 0))
    assert s.values['lateness_median_ms'] == s.values['lateness_p99_ms'] == 'n/a'


def test_input_counter_counts_gaps_in_one_publishers_sequence():
    c = diagnostics.InputCounter()
    for seq in (1, 2, 3, 7):
        c.receive(seq)
    c.set_publishers(0)  # the ROS graph lags behind the first messages: the count goes on
    c.set_publishers(1)
    for seq in (8, 20):
        c.receive(seq)
    c.reject()
    assert (c.received, c.lost, c.rejected) == (6, 3 + 11, 1)
    c.receive(1)  # the publisher restarted: no gap, no negative loss
    assert c.lost == 14
    c.set_publishers(2)
    for seq in (21, 5, 22, 6):  # two publishers interleave: gaps mean nothing
        c.receive(seq)
    assert c.lost == 14 and c.values('x')['x_lost'] == 'unknown'
    c.set_publishers(1)
    c.receive(30)
    c.receive(31)
    assert c.values('x') == {'x_received': '13', 'x_rejected': '1', 'x_lost': '14'}


def test_graph_warnings():
    assert diagnostics.graph_warnings(clock_publishers=1, same_name=1, node_name='/a') == {}
    w = diagnostics.graph_warnings(clock_publishers=2, same_name=2, node_name='/car1/rattle_sim')
    assert w['clock'].startswith('2 publishers on /clock')
    assert w['name'] == '2 nodes are named /car1/rattle_sim'


def test_timing_of_a_pacer_and_its_drop_warning():
    class P:
        real_time_factor, missed, dropped_s, drops = 1.0, 4, 1.5, 2

        def achieved_factor(self):
            return 0.97

        def lateness(self):
            return (1e-4, 0.3)
    t = diagnostics.Timing.of(P())
    assert t == diagnostics.Timing(0.97, 4, (1e-4, 0.3), 1.5, 2)
    assert 'max_catch_up_s = 0.25 s' in t.drop_warning(0.25)
    assert '2 x, 1.500 s' in t.drop_warning(1)
    P.real_time_factor = 0.0
    assert all(math.isnan(v) for v in diagnostics.Timing.of(P()).lateness_s)


# Topics --------------------------------------------------------------------------------------

def test_topic_names_are_relative_but_clock_and_diagnostics():
    for topic in topics.TOPICS:
        if topic in (topics.CLOCK, topics.DIAGNOSTICS):
            assert topic.name.startswith('/')
        else:
            assert not topic.name.startswith('/'), topic.name
    assert topics.DESCRIPTION.name == '~/description'
    assert topics.DESCRIPTION.recorded_name == '/rattle_sim/description'
    assert topics.JOINT_STATES.recorded_name == '/driveline/joint_states'
    assert topics.CLOCK.recorded_name == '/clock'
    assert {t.name for t in topics.INPUTS} == {'throttle', 'engine_speed',
                                               'engine_torque_profile'}
    assert topics.DESCRIPTION.qos.latched and all(t.qos.reliable for t in topics.TOPICS)
    assert topics.THROTTLE.qos.depth == topics.INPUT_DEPTH


def test_replay_names_move_with_a_namespace_but_clock_and_diagnostics():
    assert topics.replay_name('/driveline/joint_states') == 'driveline/joint_states'
    assert topics.replay_name('/rattle_sim/description') == 'rattle_sim/description'
    assert topics.replay_name('/clock') == '/clock'
    assert topics.replay_name('/diagnostics') == '/diagnostics'


@pytest.mark.parametrize('t,expected', [(0.0, (0, 0)), (2.439, (2, 439_000_000)),
                                        (1.9999999999, (1, 999_999_999)), (7.0, (7, 0))])
def test_split_stamp(t, expected):
    assert topics.split_stamp(t) == expected


def test_help_text_lists_every_parameter_topic_and_service():
    text = topics.help_text(PARAMETER_SPECS)
    for spec in PARAMETER_SPECS:
        assert f'  {spec.name} (default ' in text
    for topic in topics.TOPICS:
        assert f'  {topic.name} ({topic.msgtype}, {topic.role})' in text
    for service in topics.SERVICES:
        assert f'  {service.name} (std_srvs/srv/Trigger): ' in text
    assert '[1800, 3000]' in text and f'one of {", ".join(ENGINE_NAMES)}' in text


# Stop requests -------------------------------------------------------------------------------

def test_signals_request_a_stop_and_never_raise():
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN in a job started in the background
    stop = StopRequest().install()
    try:
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.wait(5.0)
        assert stop.reason == 'SIGINT' and stop.unreported() == []
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100):  # handlers run between bytecodes of the main thread
            if len(stop.received) == 3:
                break
        assert stop.received == [signal.SIGINT, signal.SIGTERM, signal.SIGINT]
        assert stop.reason == 'SIGINT'
        assert stop.unreported() == ['SIGTERM', 'SIGINT'] and stop.unreported() == []
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGINT) is before  # restored as it was


def test_a_programs_request_comes_first_and_later_signals_are_late():
    stop = StopRequest().install()
    try:
        stop.request('the simulation ended')
        os.kill(os.getpid(), signal.SIGHUP)
        assert stop.reason == 'the simulation ended'
        assert stop.unreported() == ['SIGHUP']
    finally:
        stop.restore()


def test_sim_node_takes_a_signal_during_its_imports_as_a_stop_request():
    """The sim_node script handles SIGINT before it imports the node (a second of imports)."""
    code = """if True:
        import importlib.abc, importlib.util, os, signal, sys

        class Node(importlib.abc.Loader):  # stands for rattle_sim.ros.node, hit by a Ctrl-C
            def create_module(self, spec):
                return None

            def exec_module(self, module):
                os.kill(os.getpid(), signal.SIGINT)
                module.main = lambda args=None, stop=None: 0 if stop.reason == 'SIGINT' else 1

        class Finder(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name == 'rattle_sim.ros.node':
                    return importlib.util.spec_from_loader(name, Node())
                return None

        sys.meta_path.insert(0, Finder())
        import runpy
        runpy.run_path(sys.argv[1], run_name='__main__')
    """
    result = subprocess.run([sys.executable, '-c', code, str(ROOT / 'scripts' / 'sim_node')],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'Traceback' not in result.stderr
