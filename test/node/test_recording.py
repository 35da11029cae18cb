"""Recording, offline analysis and replay: write-then-read round trips on real bags.

The first part needs no ROS: the recorder, the state batches, the reader's
verdicts, the faults (a full tmpfs, a read-only mount, a dangling link, a cut
file) and the offline metrics against the in-process ones.  The second part
runs the installed node and signals its process group as a terminal does.
"""

import errno
from io import BytesIO
import json
import os
from pathlib import Path
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from mcap.records import DataEnd
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
import yaml

from rattle_sim.bench.peak_memory import run_measuring_peak
from rattle_sim.errors import BagError, EXIT_TRUNCATED, EXIT_USAGE, ParameterError, RecordingError
from rattle_sim.live.simulation import LiveSimulation
from rattle_sim.model.scenario import describe
from rattle_sim.ros.analysis import analyze_bag, format_table
from rattle_sim.ros.bag_reader import BagReader, is_finalized, read_state, read_topic_counts
from rattle_sim.ros.recording import BagRecorder
from rattle_sim.ros.session_end import NODE_DIED, RECORDING_FAILED, SessionEnd, STOPPED
from rattle_sim.ros.state_recorder import ANALYSIS, decode_state, FULL, state_message
from rattle_sim.ros.state_recorder import STATE_TOPIC, StateRecorder, typestore
from rattle_sim.solve.trace import RollingWindow, SampleLayout, TraceSpec
from ros_harness import diagnostics_values, executable, next_domain_id, NodeProcess, Probe
from ros_harness import ros_env

RECORDED_TOPICS = {'/driveline/joint_states', '/driveline/mesh_accelerations', '/clock',
                   '/diagnostics', '/driveline/state', '/rattle_sim/description', '/throttle',
                   '/engine_speed', '/engine_torque_profile'}

NAMES = ('clutch_damper', 'input_shaft', 'engaged_mesh', 'unloaded_mesh', 'drive_shaft')
ROLES = {'engaged_mesh': 'engaged_mesh', 'unloaded_mesh': 'unloaded_mesh',
         'clutch': 'clutch_damper', 'damper': 'clutch_damper'}
LAYOUT = SampleLayout(NAMES, ROLES)
DT = 1e-5


def _rows(k0: int, m: int, seed: int = 0) -> np.ndarray:
    """Return ``m`` random sample rows of :data:`LAYOUT` from sample index ``k0`` on."""
    rows = np.random.default_rng(seed + k0).normal(size=(m, LAYOUT.width))
    rows[:, 0] = np.arange(k0, k0 + m) * DT
    return rows


def _run(command: list, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=120, **kwargs)


def _replay_into(probe: Probe, domain: int, bag, *options: str) -> tuple:
    """Replay ``bag`` to ``probe`` (``--delay 3`` for discovery, then ``options``) to its end.

    The probe spins until the replay has ended and half a second more, then is closed.
    Return the replay's exit code and its output.
    """
    replay = subprocess.Popen([executable('rattle-replay'), str(bag), '--delay', '3', *options],
                              env=ros_env(domain), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        probe.spin_until(lambda: replay.poll() is not None, 60.0)
        probe.spin_for(0.5)
    finally:
        probe.close()
        out = replay.communicate(timeout=30)[0]
    return replay.returncode, out


@pytest.fixture
def tmpfs(tmp_path):
    """Yield ``mount(name, size, read_only)``: a tmpfs under tmp_path, unmounted after."""
    mounted = []

    def mount(name: str, size: str = '3m', read_only: bool = False) -> Path:
        target = tmp_path / name
        target.mkdir()
        options = f'size={size}' + (',ro' if read_only else '')
        result = subprocess.run(['mount', '-t', 'tmpfs', '-o', options, 'tmpfs', str(target)],
                                capture_output=True, text=True)
        if result.returncode != 0:
            pytest.skip(f'cannot mount a tmpfs here (needs root): {result.stderr.strip()}')
        mounted.append(target)
        return target
    try:
        yield mount
    finally:
        for target in mounted:
            subprocess.run(['umount', '-l', str(target)], capture_output=True)


# The recorder and its batches (no ROS) ---------------------------------------------------------

def test_bag_recorder_round_trip_without_ros(tmp_path):
    """Messages and state batches written by BagRecorder read back unchanged, in order."""
    store = typestore()
    f64 = store.types['std_msgs/msg/Float64']
    bag = tmp_path / 'bag'
    recorder = BagRecorder(bag)
    state = StateRecorder(recorder, LAYOUT, profile=FULL)
    values = [0.0, 0.25, 1.0, 0.5, 0.75]
    cdr = [store.serialize_cdr(f64(data=v), 'std_msgs/msg/Float64') for v in values]
    for i in range(2):  # one at a time, then a chunk's worth at once (a memoryview among them)
        recorder.write('/throttle', 'std_msgs/msg/Float64', i * 1000, cdr[i])
    recorder.write_many([('/throttle', 'std_msgs/msg/Float64', i * 1000,
                          memoryview(cdr[i]) if i == 3 else cdr[i]) for i in range(2, 5)])
    assert recorder.offered == len(values)
    rows = _rows(0, 2500)
    state.add(rows, 0.5, 2000.0, 66.5)
    state.flush()
    recorder.close()
    assert recorder.error is None and recorder.finalized
    assert recorder.written == len(values) + 3  # 2500 rows in batches of 1000
    status = BagReader(bag).status()
    assert status.finalized and not status.truncated and not status.problems
    assert status.counts == {'/throttle': len(values), STATE_TOPIC: 3}
    got, columns = read_state(bag)
    assert columns == LAYOUT.column_names() + ['throttle', 'engine_rpm', 'firing_hz']
    assert np.array_equal(got[:, :LAYOUT.width], rows)
    assert np.all(got[:, -3:] == [0.5, 2000.0, 66.5])
    with AnyReader([bag], default_typestore=store) as reader:
        read = [reader.deserialize(raw, c.msgtype).data
                for c, _, raw in reader.messages() if c.topic == '/throttle']
    assert read == values
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data']['rattle_sim.record_profile'] == 'full'
    assert meta['compression_mode'] == ''  # chunk compression lives inside the MCAP file
    with open(next(bag.glob('*.mcap')), 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}


def test_analysis_batches_carry_their_time_and_inputs_exactly():
    """The analysis profile: float32 columns, time k * (1 / rate) and the inputs from the label."""
    store = typestore()
    columns = ['engaged_mesh.delta', 'engaged_mesh.accel']
    rows = np.array([[1e-4, 123.456], [-5e-5, -7.0], [3.3e-5, 1e4]])
    label = 'sample k0=300000 dk=2 rate_hz=100000.0 throttle=0.3 engine_rpm=2345.6 firing_hz=78.2'
    msg = store.deserialize_cdr(state_message(store, ANALYSIS, rows, columns, label),
                                'std_msgs/msg/Float32MultiArray')
    batch = decode_state(msg)
    assert batch.columns == tuple(columns)
    assert batch.data.dtype == np.float32
    assert np.array_equal(batch.data, rows.astype(np.float32))
    assert list(batch.t) == [300000 * DT, 300002 * DT, 300004 * DT]
    assert set(batch.throttle) == {0.3} and set(batch.engine_rpm) == {2345.6}
    assert set(batch.firing_hz) == {78.2}


def test_state_recorder_splits_batches_where_inputs_change_or_samples_skip():
    """A batch holds at most batch_rows contiguous samples taken under one set of inputs."""
    class Sink:
        def __init__(self):
            self.batches = []

        def write(self, topic, msgtype, stamp, payload):
            store = typestore()
            batch = decode_state(store.deserialize_cdr(payload, msgtype))
            self.batches.append((stamp, batch))

    sink = Sink()
    state = StateRecorder(sink, LAYOUT, batch_rows=250)
    state.add(_rows(0, 100), 1.0, 1800.0, 60.0)
    state.add(_rows(100, 300), 1.0, 1800.0, 60.0)   # fills one batch of 250, keeps 150
    state.add(_rows(400, 100), 0.5, 1800.0, 60.0)   # new inputs: the 150 go out first
    state.add(_rows(600, 100), 0.5, 1800.0, 60.0)   # a gap: the 100 go out first
    state.flush()
    sizes = [len(b) for _, b in sink.batches]
    assert sizes == [250, 150, 100, 100]
    assert [float(b.throttle[0]) for _, b in sink.batches] == [1.0, 1.0, 0.5, 0.5]
    assert [b.index[0] for _, b in sink.batches] == [0, 250, 400, 600]
    stamps = [s for s, _ in sink.batches]
    assert stamps == [int(round(k * DT * 1e9)) for k in (249, 399, 499, 699)]
    expected = np.concatenate([_rows(0, 100), _rows(100, 300), _rows(400, 100), _rows(600, 100)])
    got = np.concatenate([b.data for _, b in sink.batches])
    columns = [LAYOUT.column_names().index(c) for c in sink.batches[0][1].columns]
    assert np.array_equal(got, expected[:, columns].astype(np.float32))
    assert np.array_equal(np.concatenate([b.t for _, b in sink.batches]), expected[:, 0])
    assert sink.batches[0][1].columns == ('clutch_damper.delta', 'engaged_mesh.delta',
                                          'unloaded_mesh.delta', 'engaged_mesh.accel',
                                          'unloaded_mesh.accel', 'clutch_damper.force')


def test_state_recorder_decimates_to_the_record_rate():
    """record_rate_hz 25 kHz keeps every fourth sample of the 100 kHz grid, times exact."""
    class Sink:
        batches = []

        def write(self, topic, msgtype, stamp, payload):
            self.batches.append(decode_state(typestore().deserialize_cdr(payload, msgtype)))

    sink = Sink()
    state = StateRecorder(sink, LAYOUT, rate_hz=25_000.0)
    state.add(_rows(3, 1000), 1.0, 1800.0, 60.0)
    state.flush()
    (batch,) = sink.batches
    assert list(np.rint(batch.t / DT).astype(int)) == list(range(4, 1003, 4))
    with pytest.raises(ParameterError, match='record_rate_hz'):
        StateRecorder(sink, LAYOUT, rate_hz=30_000.0)
    with pytest.raises(ParameterError, match='record_profile'):
        StateRecorder(sink, LAYOUT, profile='everything')


# Paths that cannot be recorded to ---------------------------------------------------------------

def test_bag_recorder_refuses_an_existing_path(tmp_path):
    """An existing path is never overwritten."""
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'keep.txt').write_text('precious')
    with pytest.raises(RecordingError, match='already exists'):
        BagRecorder(tmp_path / 'bag')
    assert (tmp_path / 'bag' / 'keep.txt').read_text() == 'precious'


def test_bag_recorder_refuses_a_dangling_symlink_at_once(tmp_path):
    """A dangling symbolic link is refused by name, before any writer starts."""
    link = tmp_path / 'bag'
    link.symlink_to(tmp_path / 'nowhere')
    with pytest.raises(RecordingError, match='dangling symbolic link'):
        BagRecorder(link)
    assert not (tmp_path / 'nowhere').exists()


def test_bag_recorder_names_a_file_in_the_way_of_the_record_path(tmp_path):
    """A record path under a regular file names that file, not a missing directory."""
    (tmp_path / 'notes.txt').write_text('x')
    for path in (tmp_path / 'notes.txt' / 'bag', tmp_path / 'notes.txt' / 'deeper' / 'bag'):
        with pytest.raises(RecordingError,
                           match=re.escape(f"'{tmp_path / 'notes.txt'}' is not a directory")):
            BagRecorder(path)
    with pytest.raises(RecordingError, match='parent directory does not exist'):
        BagRecorder(tmp_path / 'missing' / 'bag')


def test_bag_recorder_refuses_a_read_only_directory_at_once(tmpfs):
    """A read-only file system fails in the constructor, naming EROFS."""
    target = tmpfs('ro', read_only=True)
    with pytest.raises(RecordingError, match='Read-only file system'):
        BagRecorder(target / 'bag')


def _session(bag: Path) -> SessionEnd:
    return BagReader(bag).status().session


def test_a_full_disk_is_reported_while_recording_and_the_start_stays_readable(tmpfs):
    """On a 3 MB tmpfs the error is known before close; the bag keeps what was written.

    The writer cuts the file back to its last complete chunk and finalises that part when
    the room freed suffices (the summary takes a few kB), recording the failure; else the
    file stays cut cleanly.  Either way every message is counted: written or dropped.
    """
    target = tmpfs('small', size='3m')
    recorder = BagRecorder(target / 'bag', flush_interval_s=0.1)
    state = StateRecorder(recorder, LAYOUT, profile=FULL)
    assert recorder.wait_ready(30.0), recorder.error
    k, deadline = 0, time.monotonic() + 60.0
    while recorder.error is None and time.monotonic() < deadline:
        state.add(_rows(k, 1000), 1.0, 1800.0, 60.0)
        k += 1000
        time.sleep(0.005)
    error = recorder.error
    assert error is not None and 'No space left on device (ENOSPC)' in error
    assert k * DT < 2.0  # 192 kB per 1000 full rows: the 3 MB fill within ~16 batches
    for _ in range(20):  # the recording goes on: no exception, the rest counted as dropped
        state.add(_rows(k, 1000), 1.0, 1800.0, 60.0)
        k += 1000
    state.flush()
    recorder.close()
    assert recorder.offered == k // 1000 and recorder.dropped >= 20
    assert recorder.written + recorder.dropped == recorder.offered
    status = BagReader(target / 'bag').status()
    assert not status.complete
    if status.finalized:
        assert status.session.how == RECORDING_FAILED and 'ENOSPC' in status.session.error
        assert 'the recording FAILED' in status.describe()
    else:
        assert status.truncated
        assert any('stops cleanly after its last complete record' in p for p in status.problems)
    rows, _ = read_state(target / 'bag')
    assert len(rows) == 1000 * recorder.written
    assert np.array_equal(rows[:, :LAYOUT.width], np.concatenate(
        [_rows(a, 1000) for a in range(0, len(rows), 1000)]))


def test_after_a_write_failure_the_bag_is_finalised_as_it_was_at_its_last_chunk(
        tmp_path, monkeypatch):
    """A failure in the middle of a chunk (injected): the chunks before it make a whole bag.

    The MCAP summary, metadata.yaml and the readers agree on the messages of the complete
    chunks; metadata.yaml records the failure; later messages are drained, not written.
    """
    from rattle_sim.ros import recording

    store = typestore()
    f64 = store.types['std_msgs/msg/Float64']
    payload = bytes(store.serialize_cdr(f64(data=0.5), 'std_msgs/msg/Float64'))
    columns = ['t', *(f'c{j}.delta' for j in range(20)), 'throttle', 'engine_rpm', 'firing_hz']
    state = state_message(store, FULL, np.random.default_rng(0).normal(size=(1000, 24)),
                          columns)  # 192 kB
    original = recording._Storage.write
    calls = []

    def failing(self, topic, msgtype, stamp, data):
        calls.append(stamp)
        if len(calls) == 30:  # past the first 1 MiB chunk (each state batch is ~192 kB)
            raise OSError(errno.EIO, 'Input/output error')
        original(self, topic, msgtype, stamp, data)
    monkeypatch.setattr(recording._Storage, 'write', failing)
    items = [('messages', [('/throttle', 'std_msgs/msg/Float64', k * 1000, payload),
                           (STATE_TOPIC, 'std_msgs/msg/Float64MultiArray', k * 1000 + 1,
                            state)]) for k in range(40)]
    items.append(('end', {'reason': 'SIGINT', 'dropped': 0}))
    stream, report = BytesIO(), BytesIO()
    for item in items:
        pickle.dump(item, stream)
    stream.seek(0)
    code = recording.write_bag(str(tmp_path / 'bag'), 60.0, stream, report)
    report.seek(0)
    reports = []
    while report.tell() < len(report.getvalue()):
        reports.append(pickle.load(report))
    done = reports[-1][1]
    errors = [d for k, d in reports if k == 'error']
    assert code == 1 and done['finalized'] and done['session_end'] == RECORDING_FAILED
    assert len(errors) == 1 and 'Input/output error (EIO)' in errors[0]
    durable = done['durable']
    assert 0 < durable < 29 and durable % 2 == 0  # whole chunks only, each /throttle + state
    status = BagReader(tmp_path / 'bag').status()
    assert status.finalized and not status.complete
    assert status.counts == {'/throttle': durable // 2, STATE_TOPIC: durable // 2}
    assert status.session.how == RECORDING_FAILED and 'EIO' in status.session.error
    with AnyReader([tmp_path / 'bag'], default_typestore=store) as reader:
        assert sum(1 for _ in reader.messages()) == durable


def test_the_writer_survives_every_stop_signal_and_finalises_when_its_input_ends(tmp_path):
    """SIGINT, SIGTERM and SIGHUP to the writer, twice each, change nothing; close finalises."""
    recorder = BagRecorder(tmp_path / 'bag')
    state = StateRecorder(recorder, LAYOUT)
    assert recorder.wait_ready(30.0)
    state.add(_rows(0, 1500), 1.0, 1800.0, 60.0)
    recorder.flush()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP) * 2:
        os.kill(recorder._process.pid, sig)
        time.sleep(0.05)
    state.add(_rows(1500, 500), 1.0, 1800.0, 60.0)
    state.flush()
    recorder.close(reason='SIGHUP')
    assert recorder.error is None and recorder._process.returncode == 0
    assert (recorder.written, recorder.dropped, recorder.session_end) == (2, 0, STOPPED)
    status = BagReader(tmp_path / 'bag').status()
    assert status.complete and status.session.reason == 'SIGHUP'
    assert status.session.reached_s == pytest.approx(1999 * DT, abs=1e-9)
    assert status.describe() == 'finalized; the session stopped (SIGHUP)'
    rows, _ = read_state(tmp_path / 'bag')
    assert len(rows) == 2000 and rows[-1, 0] == 1999 * DT


def test_a_killed_writer_is_named_and_the_counts_say_what_the_bag_holds(tmp_path):
    """SIGKILL of the writer alone: the error names the signal; written is what the file holds.

    The writer reports what is on disk after every flush, so the recorder still knows it
    when the writer is gone; every other message handed over counts as dropped.
    """
    store = typestore()
    f64 = store.types['std_msgs/msg/Float64']
    payload = store.serialize_cdr(f64(data=1.0), 'std_msgs/msg/Float64')
    recorder = BagRecorder(tmp_path / 'bag', flush_interval_s=0.05)
    assert recorder.wait_ready(30.0)
    for k in range(640):
        recorder.write('/clock', 'std_msgs/msg/Float64', k, payload)
    deadline = time.monotonic() + 30.0
    while recorder.written < 640 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(recorder._process.pid, signal.SIGKILL)
    for k in range(640, 1000):
        recorder.write('/clock', 'std_msgs/msg/Float64', k, payload)
    recorder.close()
    assert recorder.error == ('the bag writer ended unexpectedly (killed by SIGKILL); the bag '
                              'keeps the 640 messages it had on disk, not finalised')
    assert (recorder.written, recorder.dropped, recorder.offered) == (640, 360, 1000)
    status = BagReader(tmp_path / 'bag').status()
    assert status.truncated and status.counts == {'/clock': 640}


_PRODUCER = """
import sys, time
from rattle_sim.ros.recording import BagRecorder
from rattle_sim.ros.state_recorder import typestore
store = typestore()
f64 = store.types['std_msgs/msg/Float64']
recorder = BagRecorder(sys.argv[1], flush_interval_s=0.05)
assert recorder.wait_ready(30.0)
for k in range(640):  # 10 batches, handed over
    recorder.write('/clock', 'std_msgs/msg/Float64', k * 1_000_000,
                   store.serialize_cdr(f64(data=k), 'std_msgs/msg/Float64'))
time.sleep(0.5)  # on disk now
for k in range(640, 660):  # pending in this process: lost with it
    recorder.write('/clock', 'std_msgs/msg/Float64', k * 1_000_000,
                   store.serialize_cdr(f64(data=k), 'std_msgs/msg/Float64'))
print('ready', recorder._process.pid, flush=True)
time.sleep(600)
"""


def test_a_recording_process_that_dies_leaves_a_bag_that_says_so(tmp_path):
    """SIGKILL of the process that records (not its writer): the bag says the node died.

    The writer sees its input end without the last word, finalises what it received and
    records how far the dead process had got: 659 ms, where the bag ends at 639 ms.
    """
    bag = tmp_path / 'bag'
    producer = subprocess.Popen([sys.executable, '-c', _PRODUCER, str(bag)],
                                stdout=subprocess.PIPE, text=True)
    try:
        line = producer.stdout.readline().split()
        assert line[0] == 'ready', line
        writer = int(line[1])
    finally:
        producer.kill()
        producer.wait(30)
    deadline = time.monotonic() + 30.0
    while (bag / 'metadata.yaml').exists() is False and time.monotonic() < deadline:
        time.sleep(0.05)
    while os.path.exists(f'/proc/{writer}') and time.monotonic() < deadline:
        time.sleep(0.05)
    status = BagReader(bag).status()
    assert status.finalized and not status.complete
    assert status.counts == {'/clock': 640}
    session = status.session
    assert session.how == NODE_DIED and session.reached_s == pytest.approx(0.659, abs=1e-9)
    assert session.missing_s(status.samples_end_s) == pytest.approx(0.020, abs=1e-9)
    assert status.describe() == ('finalized; the node DIED (killed or crashed) after 0.659 s '
                                 'simulated: up to 0.020 s before its death is missing')


def test_recorded_qos_is_what_rosbag2_jazzy_writes(tmp_path):
    """metadata.yaml (v9) lists each topic's offered QoS as rosbag2 Jazzy does.

    The description is transient local (latched), the outputs volatile; the inputs'
    publishers are other nodes, whose offers are not known (rosbag2 plays its default).
    """
    store = typestore()
    recorder = BagRecorder(tmp_path / 'bag')
    for topic, msgtype, msg in (
            ('/rattle_sim/description', 'std_msgs/msg/String',
             store.types['std_msgs/msg/String'](data='{}')),
            ('/clock', 'std_msgs/msg/Float64', store.types['std_msgs/msg/Float64'](data=0.0)),
            ('/throttle', 'std_msgs/msg/Float64', store.types['std_msgs/msg/Float64'](data=1.0))):
        recorder.write(topic, msgtype, 0, store.serialize_cdr(msg, msgtype))
    recorder.close()
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in info['rosbag2_bagfile_information']['topics_with_message_count']}
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    assert qos['/rattle_sim/description'] == [{
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': infinite, 'lifespan': infinite,
        'liveliness': 'automatic', 'liveliness_lease_duration': infinite,
        'avoid_ros_namespace_conventions': False}]
    assert [(p['reliability'], p['durability'], p['depth']) for p in qos['/clock']] == \
        [('reliable', 'volatile', 10)]
    assert qos['/throttle'] == []
    # The MCAP channel carries the same profiles as a YAML string (rosbag2's MCAP plugin).
    with open(next((tmp_path / 'bag').glob('*.mcap')), 'rb') as stream:
        channels = make_reader(stream).get_summary().channels.values()
    by_topic = {c.topic: yaml.safe_load(c.metadata['offered_qos_profiles']) for c in channels}
    assert by_topic['/rattle_sim/description'] == qos['/rattle_sim/description']


# Truncated and malformed bags -------------------------------------------------------------------

def _record_inprocess(bag: Path, profile: str, *, wot_s: float = 0.7, coast_s: float = 0.7,
                      preset: str = 'clutch_a', others=None) -> dict:
    """Run a LiveSimulation (WOT, then coast) and record it; return the in-process metrics.

    :return: ``{'wot': WindowMetrics, 'coast': WindowMetrics}`` of each segment's last
        window as the node's RollingWindow cuts it, from the float64 samples
    """
    sim = LiveSimulation(preset, rpm=1800.0, throttle=1.0, damping_ratio=0.05)
    spec = TraceSpec.from_driveline(sim.scenario.driveline)
    window = RollingWindow(spec, 20 / sim.firing_hz)
    store = typestore()
    recorders = [BagRecorder(bag)] + ([BagRecorder(o) for o in others] if others else [])
    states = [StateRecorder(r, sim.stepper.layout, profile=p)
              for r, p in zip(recorders, [profile] + [FULL] * len(others or []))]
    description = json.dumps(describe(sim.scenario), default=float)
    text = store.types['std_msgs/msg/String'](data=description)
    for r in recorders:
        r.write('/rattle_sim/description', 'std_msgs/msg/String', 0,
                store.serialize_cdr(text, 'std_msgs/msg/String'))
    metrics = {}
    for condition, until in (('wot', wot_s), ('coast', wot_s + coast_s)):
        sim.set_throttle(1.0 if condition == 'wot' else 0.0)
        while sim.t < until - 1e-12:
            rows = sim.advance(min(sim.t + 1e-3, until))
            window.add(rows)
            for s in states:
                s.add(rows, sim.throttle, sim.inputs.rpm, sim.firing_hz)
        metrics[condition] = window.metrics(sim.firing_hz)
    for s, r in zip(states, recorders):
        s.flush()
        r.close()
    return metrics


@pytest.fixture(scope='module')
def inprocess(tmp_path_factory):
    """One in-process clutch_a run (0.7 s WOT, 0.7 s coast) recorded in both profiles."""
    base = tmp_path_factory.mktemp('inprocess')
    metrics = _record_inprocess(base / 'analysis', ANALYSIS, others=[base / 'full'])
    return {'analysis': base / 'analysis', 'full': base / 'full', 'metrics': metrics}


def test_offline_pp_equals_in_process_pp_within_1e4(inprocess):
    """float32 samples give the in-process (float64) P-P within 1e-4 and the same impact types."""
    report = analyze_bag(inprocess['analysis'])
    assert report['finalized']
    assert [s['condition'] for s in report['segments']] == ['wot', 'coast']
    for segment in report['segments']:
        online = inprocess['metrics'][segment['condition']]
        assert segment['window_start_s'] == online.start_s and segment['end_s'] == online.end_s
        for pair, m in (('engaged', online.engaged), ('unloaded', online.unloaded)):
            assert segment[pair]['pp_acceleration_m_s2'] == pytest.approx(
                m.pp_acceleration_m_s2, rel=1e-4)
            assert segment[pair]['impact'] == m.impact.value
            assert segment[pair]['out_of_contact_fraction'] == pytest.approx(
                m.out_of_contact_fraction, abs=2e-5)  # at most one sample of the window
    assert report['segments'][0]['unloaded']['impact'] == 'double-sided'


def test_a_gearbox_bag_gives_pp_and_impact_per_pair_as_in_process(tmp_path):
    """five_speed, analysis profile: each of the five pairs analysed offline as online."""
    metrics = _record_inprocess(tmp_path / 'box', ANALYSIS, wot_s=0.4, coast_s=0.3,
                                preset='five_speed')
    report = analyze_bag(tmp_path / 'box')
    assert [s['condition'] for s in report['segments']] == ['wot', 'coast']
    for segment in report['segments']:
        online = metrics[segment['condition']]
        assert segment['gear'] == 'third'
        assert list(segment['pairs']) == ['first', 'second', 'third', 'fourth', 'fifth']
        for pair, m in zip(online.labels, online.pairs):
            assert segment['pairs'][pair]['pp_acceleration_m_s2'] == pytest.approx(
                m.pp_acceleration_m_s2, rel=1e-4)
            assert segment['pairs'][pair]['impact'] == m.impact.value
    header = format_table(report).splitlines()[1]
    assert 'first P-P' in header and 'fifth P-P' in header


def test_both_profiles_give_the_same_table(inprocess):
    """The compact bag and the full bag of one run print the same table."""
    compact, full = analyze_bag(inprocess['analysis']), analyze_bag(inprocess['full'])
    strip = [line for line in format_table(compact).splitlines()[1:]]
    assert strip == format_table(full).splitlines()[1:]
    sizes = [sum(f.stat().st_size for f in inprocess[p].glob('*.mcap'))
             for p in ('analysis', 'full')]
    assert sizes[0] < sizes[1] / 5  # 6 float32 columns of 24: the state alone shrinks 8x
    assert sizes[0] / 1.4 < 2.6e6  # bytes per simulated second of the state topic


def _cut(bag: Path, fraction: float, dest: Path, *, keep_metadata: bool = True) -> Path:
    dest.mkdir()
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    (dest / mcap.name).write_bytes(data[:int(len(data) * fraction)])
    if keep_metadata:
        shutil.copy(bag / 'metadata.yaml', dest / 'metadata.yaml')
    return dest


def test_a_bag_cut_in_half_is_analysed_up_to_its_end_and_labelled_truncated(inprocess, tmp_path):
    """Half a bag (metadata.yaml kept) is truncated: exit 4, the time covered, not finalized."""
    cut = _cut(inprocess['full'], 0.5, tmp_path / 'half')
    status = BagReader(cut).status()
    assert status.truncated and not status.finalized
    assert any('partial record' in p for p in status.problems)
    assert any('metadata.yaml claims' in p for p in status.problems)
    result = _run([executable('rattle-analyze'), str(cut)])
    assert result.returncode == EXIT_TRUNCATED, result.stderr
    header = result.stdout.splitlines()[0]
    assert 'TRUNCATED' in header and 'finalized)' not in header
    assert 'analysed up to its last complete record: 0.000-' in header
    report = json.loads(_run([executable('rattle-analyze'), str(cut), '--json']).stdout)
    first, last = report['covered_s']
    assert report['finalized'] is False and report['truncated'] is True
    assert 0.3 < last < 1.1 and first == 0.0  # about half of the 1.4 s
    rows, _ = read_state(cut)
    assert rows[-1, 0] == last
    full_rows, _ = read_state(inprocess['full'])
    assert np.array_equal(rows, full_rows[:len(rows)])  # what is there is exactly as recorded


def _record_ends(mcap: Path) -> list:
    """Return the byte offset after each top-level record of an MCAP file (chunks whole)."""
    ends = []
    with open(mcap, 'rb') as stream:
        for _ in StreamReader(stream, emit_chunks=True).records:
            ends.append(stream.tell())
    return ends


def test_the_truncation_message_says_where_and_how_the_file_ends(inprocess, tmp_path):
    """Cut mid-record: the offset named is where the partial record starts, not the size.

    Cut at the end of a complete chunk (what the writer does after a failure): the file
    stops cleanly there, and the message says so.
    """
    mcap = next(inprocess['full'].glob('*.mcap'))
    data = mcap.read_bytes()
    ends = _record_ends(mcap)
    middle = len(data) // 2
    last_whole = max(e for e in ends if e <= middle)
    assert last_whole < middle
    for name, size in (('partial', middle), ('clean', last_whole)):
        (tmp_path / name).mkdir()
        (tmp_path / name / mcap.name).write_bytes(data[:size])
    partial = BagReader(tmp_path / 'partial').status().problems
    assert f'{mcap.name} ends in a partial record at byte {last_whole} of {middle} ' \
           '(EndOfFile)' in partial[0], partial
    clean = BagReader(tmp_path / 'clean').status()
    assert clean.truncated and clean.problems[:2] == [
        f'{mcap.name} stops cleanly after its last complete record, at byte {last_whole}',
        f'{mcap.name} has no end of data and no MCAP summary (its writer never finished it)']
    assert clean.counts == BagReader(tmp_path / 'partial').status().counts


def test_a_bag_without_its_summary_is_not_finalised(inprocess, tmp_path):
    """The data section complete but the summary and footer cut off: truncated."""
    bag = inprocess['analysis']
    mcap = next(bag.glob('*.mcap'))
    with open(mcap, 'rb') as stream:
        for record in StreamReader(stream, emit_chunks=True).records:
            if isinstance(record, DataEnd):
                end = stream.tell()
                break
    cut = tmp_path / 'nosummary'
    cut.mkdir()
    (cut / mcap.name).write_bytes(mcap.read_bytes()[:end])
    status = BagReader(cut).status()
    assert status.truncated and not status.finalized
    assert status.counts == BagReader(bag).status().counts  # every message is there
    assert any('no MCAP summary' in p for p in status.problems)


@pytest.mark.parametrize('size', [0, 1, 7, 8])
def test_files_too_short_to_be_mcap_give_one_line_and_exit_2(tmp_path, size):
    """0-8 byte files (8: the magic alone) are refused in one line, no traceback."""
    path = tmp_path / 'tiny.mcap'
    path.write_bytes(b'\x89MCAP0\r\n'[:size])
    for tool in ('rattle-analyze', 'rattle-replay'):
        result = _run([executable(tool), str(path)])
        assert result.returncode == EXIT_USAGE, (tool, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert 'Traceback' not in result.stderr


@pytest.mark.parametrize('tool, option', [
    ('rattle-analyze', ['--cycles', '0']), ('rattle-analyze', ['--cycles', '1e9']),
    ('rattle-analyze', ['--cycles', '100000']), ('rattle-replay', ['--rate', '1e-300']),
    ('rattle-replay', ['--rate', 'inf']), ('rattle-replay', ['--rate', '-1']),
    ('rattle-replay', ['--delay', 'nan'])])
def test_absurd_options_give_one_line_and_exit_2(inprocess, tool, option):
    """Out-of-range options name the option and the range in one line, exit 2."""
    result = _run([executable(tool), str(inprocess['analysis']), *option])
    assert result.returncode == EXIT_USAGE, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert option[0] in result.stderr and option[1] in result.stderr
    assert 'must' in result.stderr  # 'must lie in [lo, hi]' or 'must be finite'


def test_analyze_json_into_a_closed_pipe_ends_quietly(inprocess):
    """``rattle-analyze --json | head -1``: no BrokenPipe traceback."""
    result = subprocess.run(f'{executable("rattle-analyze")} --json {inprocess["analysis"]} '
                            '| head -c 1', shell=True, capture_output=True, text=True,
                            timeout=120)
    assert result.stdout == '{'
    assert 'Traceback' not in result.stderr and 'BrokenPipe' not in result.stderr, \
        result.stderr


# The node, signalled as a terminal does it (ROS) ------------------------------------------------

@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record clutch_a WOT 1800 rpm for 5 s with inputs; return what was sent and seen."""
    domain = next_domain_id()
    bag = tmp_path_factory.mktemp('rec') / 'wot_bag'
    probe = Probe(domain)
    states = probe.subscribe('/driveline/joint_states', JointState)
    diags = probe.subscribe('/diagnostics', DiagnosticArray)
    node = NodeProcess(domain, {'preset': 'clutch_a', 'engine_rpm': 1800.0, 'duration_s': 5.0,
                                'record_path': str(bag)})
    table = [168.9, 251.5, 106.9, 29.8, 24.2, 18.0, -1.93, -2.58, 2.16, 0.72, -0.09]
    sent = {'/throttle': [1.0, 1.0], '/engine_speed': [1800.0],
            '/engine_torque_profile': [table, []]}  # Table 2 at 1800 rpm, then restore
    try:
        assert probe.spin_until(lambda: len(states) >= 10, 30.0), node.output()
        throttle = probe.publisher('/throttle', Float64)
        speed = probe.publisher('/engine_speed', Float64)
        profile = probe.publisher('/engine_torque_profile', Float64MultiArray)
        probe.spin_until(lambda: throttle.get_subscription_count() > 0 and
                         profile.get_subscription_count() > 0, 10.0)
        for v in sent['/throttle']:
            throttle.publish(Float64(data=v))
        speed.publish(Float64(data=sent['/engine_speed'][0]))
        for data in sent['/engine_torque_profile']:
            profile.publish(Float64MultiArray(data=data))
        probe.spin_until(lambda: node.proc.poll() is not None, 60.0)
        code = node.wait(10.0)
    finally:
        probe.close()
    assert code == 0, node.output()
    return {'bag': bag, 'sent': sent, 'last_diagnostics': diags[-1][1] if diags else None,
            'log': node.output()}


@pytest.mark.ros
@pytest.mark.slow
def test_metadata_is_version_9_with_mcap_storage(recorded):
    """metadata.yaml is rosbag2 version 9, MCAP storage, with every recorded topic."""
    meta = yaml.safe_load((recorded['bag'] / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    topics = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert set(topics) == RECORDED_TOPICS
    assert topics == read_topic_counts(recorded['bag'])
    assert info['message_count'] == sum(topics.values())
    assert is_finalized(recorded['bag'])


@pytest.mark.ros
@pytest.mark.slow
def test_a_default_recording_takes_at_most_3_mb_per_simulated_second(recorded):
    """The whole bag (every topic, analysis profile, zstd chunks) over 5 simulated seconds."""
    size = sum(f.stat().st_size for f in recorded['bag'].iterdir())
    assert size / 5.0 <= 3.0e6, size


@pytest.mark.ros
@pytest.mark.slow
def test_every_recorded_topic_survives_write_then_read(recorded):
    """Every message read with rosbags decodes with rclpy; inputs read back as sent.

    rclpy's own deserializer is the reference: the inputs were serialized by rclpy
    (Fast-CDR pads empty float64 sequences, which rosbags' strict decoder rejects).
    """
    from rclpy.serialization import deserialize_message

    from rattle_sim.ros.replay import message_class
    seen = {}
    with AnyReader([recorded['bag']], default_typestore=typestore()) as reader:
        for connection, _, raw in reader.messages():
            seen.setdefault(connection.topic, []).append(
                deserialize_message(bytes(raw), message_class(connection.msgtype)))
    assert set(seen) == RECORDED_TOPICS
    assert [m.data for m in seen['/throttle']] == recorded['sent']['/throttle']
    assert [m.data for m in seen['/engine_speed']] == recorded['sent']['/engine_speed']
    assert [list(m.data) for m in seen['/engine_torque_profile']] == \
        recorded['sent']['/engine_torque_profile']
    joints = seen['/driveline/joint_states']
    assert list(joints[-1].name)[0] == 'clutch_damper'
    stamps = [j.header.stamp.sec + 1e-9 * j.header.stamp.nanosec for j in joints]
    assert stamps[-1] == pytest.approx(5.0) and np.all(np.diff(stamps) > 0)
    description = json.loads(seen['/rattle_sim/description'][0].data)
    assert description['preset'] == 'clutch_a'
    state = seen['/driveline/state']
    assert type(state[0]).__name__ == 'Float32MultiArray'
    assert state[-1].layout.dim[0].label.startswith('sample k0=')


@pytest.mark.ros
@pytest.mark.slow
def test_the_mcap_library_decodes_the_file_as_well(recorded):
    """The mcap reader with its ROS 2 decoder (zstd chunks) reads what metadata counts."""
    path = next(recorded['bag'].glob('*.mcap'))
    counts = {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/driveline/joint_states':
                assert len(decoded.name) == 5
            if channel.topic == STATE_TOPIC:
                assert len(decoded.data) == decoded.layout.dim[0].size * \
                    decoded.layout.dim[1].size
    assert counts == read_topic_counts(recorded['bag'])


@pytest.mark.ros
@pytest.mark.slow
def test_offline_pp_equals_the_nodes_own_diagnostics(recorded):
    """The offline analysis of the last window equals the node's last diagnostics (1e-4)."""
    report = analyze_bag(recorded['bag'])
    (segment,) = report['segments']
    assert segment['condition'] == 'wot'
    values = diagnostics_values(recorded['last_diagnostics'])
    assert float(values['sim_time_s']) == pytest.approx(5.0)
    for pair in ('engaged', 'unloaded'):
        online = float(values[f'{pair}_pp_acceleration_m_s2'])  # printed with 6 digits
        assert segment[pair]['pp_acceleration_m_s2'] == pytest.approx(online, rel=1e-4)
        assert segment[pair]['impact'] == values[f'{pair}_impact']
    assert segment['unloaded']['impact'] == 'double-sided'


@pytest.mark.ros
@pytest.mark.slow
def test_offline_analysis_agrees_with_rattle_sim_run(recorded):
    """The recorded run's metrics agree with an offline ``rattle-sim run`` within 2 %."""
    from rattle_sim.model.scenario import build_scenario
    from rattle_sim.solve.simulate import simulate, SteadyState
    report = analyze_bag(recorded['bag'], cycles=60)
    (segment,) = report['segments']
    run = simulate(build_scenario('clutch_a', 'wot', 1800.0), duration_s=5.0,
                   steady=SteadyState(cycles=60))
    assert segment['unloaded']['impact'] == run.unloaded.impact
    assert segment['engaged']['pp_acceleration_m_s2'] == pytest.approx(
        run.engaged.pp_acceleration_m_s2, rel=0.02)
    assert segment['unloaded']['pp_acceleration_m_s2'] == pytest.approx(
        run.unloaded.pp_acceleration_m_s2, rel=0.02)


class _Recording:
    """A recording node (clutch_c) in its own session, and a probe that watches its states."""

    def __init__(self, tmp_path: Path, name: str, params=None) -> None:
        domain = next_domain_id()
        self.bag = tmp_path / name
        self.probe = Probe(domain)
        self.states = self.probe.subscribe('/driveline/joint_states', JointState)
        self.node = NodeProcess(domain, {'preset': 'clutch_c', 'record_path': str(self.bag),
                                         **(params or {})})

    def wait_for(self, seconds: float) -> None:
        """Spin until a state of ``seconds`` simulated time has arrived."""
        assert self.probe.spin_until(lambda: len(self.states) >= 1, 30.0), self.node.output()
        assert self.probe.spin_until(lambda: self.last_seen() >= seconds, 30.0)

    def last_seen(self) -> float:
        """Return the stamp of the last state received [s] (-1 before any)."""
        if not self.states:
            return -1.0
        stamp = self.states[-1][1].header.stamp
        return stamp.sec + 1e-9 * stamp.nanosec

    def signal_group(self, *signals, gap_s: float = 0.05) -> int:
        """Send ``signals`` to the node's process group, as a terminal does; return its code."""
        for k, sig in enumerate(signals):
            if k:
                self.probe.spin_for(gap_s)
            os.killpg(self.node.proc.pid, sig)
        # Keep receiving: whatever the node still publishes must be in the bag too.
        self.probe.spin_until(lambda: self.node.proc.poll() is not None, 30.0)
        self.probe.spin_for(0.2)
        code = self.node.wait(10.0)
        self.probe.close()
        return code


def _assert_holds_everything_published(bag: Path, last_seen: float) -> None:
    """Check that the bag is finalised and holds every sample up to the last state seen.

    A state stamped ``t`` (rounded to the nanosecond) ends a chunk at ``t`` +- 1 ns, which
    holds every sample at or before its end: the sample after the bag's last one must lie
    past that end.
    """
    status = BagReader(bag).status()
    assert status.finalized, status.problems
    rows, _ = read_state(bag)
    assert rows[-1, 0] + DT > last_seen - 1e-9, (rows[-1, 0], last_seen)
    k = np.rint(rows[:, 0] / DT).astype(int)
    assert np.array_equal(k, np.arange(k[0], k[0] + len(k))) and k[0] <= 1  # no gap
    with AnyReader([bag], default_typestore=typestore()) as reader:
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                  for c, _, raw in reader.messages() if c.topic == '/driveline/joint_states'
                  for m in [reader.deserialize(raw, c.msgtype)]]
    assert max(stamps) >= last_seen - 1e-9


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('signals', [(signal.SIGINT,), (signal.SIGTERM,), (signal.SIGHUP,),
                                     (signal.SIGINT, signal.SIGINT)],
                         ids=['SIGINT', 'SIGTERM', 'SIGHUP', 'SIGINT-twice'])
def test_a_signal_to_the_process_group_finalises_the_recording(tmp_path, signals):
    """Ctrl-C (once or twice) or SIGTERM to the group: exit 0, and the bag holds all published."""
    run = _Recording(tmp_path, 'signalled')
    run.wait_for(1.0)
    code = run.signal_group(*signals)
    assert code == 0, run.node.output()
    assert run.last_seen() >= 1.0
    _assert_holds_everything_published(run.bag, run.last_seen())
    assert BagReader(run.bag).status().session.how == STOPPED
    meta = yaml.safe_load((run.bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == sum(read_topic_counts(run.bag).values())


@pytest.mark.ros
@pytest.mark.slow
def test_a_signal_during_start_up_leaves_no_broken_bag(tmp_path):
    """Ctrl-C to the group while the node starts: any bag it created gets finalised."""
    run = _Recording(tmp_path, 'startup')
    deadline = time.monotonic() + 30.0
    while not any(run.bag.glob('*.mcap')) and time.monotonic() < deadline:
        time.sleep(0.005)  # the writer has created the bag: the node is still starting
    run.signal_group(signal.SIGINT)
    output = run.node.output()
    assert 'Fatal Python error' not in output and 'recording.py' not in output, output
    status = BagReader(run.bag).status()
    assert status.finalized, status.problems


@pytest.mark.ros
@pytest.mark.slow
def test_a_bag_is_finalised_when_the_node_is_killed(tmp_path):
    """SIGKILL of the node alone: its writer finalises the bag and records the node's death.

    What a subscriber received and the bag lacks lies within what the bag says may be
    missing; rattle-analyze reports the death and exits 4, not as a clean run.
    """
    run = _Recording(tmp_path, 'killed_node')
    run.wait_for(2.0)
    assert run.node.stop(signal.SIGKILL) == -signal.SIGKILL
    run.probe.spin_for(0.3)
    last_seen = run.last_seen()
    run.probe.close()
    for _ in range(100):  # the orphaned writer finishes within a flush interval or two
        if (run.bag / 'metadata.yaml').exists():
            break
        time.sleep(0.1)
    status = BagReader(run.bag).status()
    assert status.finalized and not status.complete
    session = status.session
    assert session.how == NODE_DIED and session.reached_s >= last_seen - 1e-9
    rows, _ = read_state(run.bag)
    assert rows[-1, 0] > 1.0 and rows[-1, 0] == pytest.approx(status.samples_end_s, abs=1e-9)
    missing = session.missing_s(rows[-1, 0])
    assert last_seen - rows[-1, 0] <= missing + 1e-9 < 0.25  # the node's buffers, a few ms
    result = _run([executable('rattle-analyze'), str(run.bag), '--json'])
    assert result.returncode == EXIT_TRUNCATED, result.stderr
    report = json.loads(result.stdout)
    assert report['complete'] is False and report['session_end']['how'] == NODE_DIED
    assert report['session_end']['missing_at_most_s'] == pytest.approx(missing)
    assert 'the node DIED' in result.stderr and 'is missing' in result.stderr
    # the replay says so too, replays what there is and exits 4
    result = _run([executable('rattle-replay'), str(run.bag), '--rate', '1000', '--delay', '0'],
                  env=ros_env(next_domain_id()))
    assert result.returncode == EXIT_TRUNCATED, result.stderr
    assert 'the node DIED' in result.stderr and 'is missing' in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_a_bag_is_recovered_after_a_hard_crash(tmp_path):
    """SIGKILL of the whole group leaves an MCAP without summary that reads, labelled truncated."""
    run = _Recording(tmp_path, 'crashed')
    run.wait_for(2.0)
    # the writer process opens the bag while the node starts publishing, and flushes every
    # 0.5 s: under heavy load its start can lag by seconds, so wait until more than 1 s of
    # samples is on disk (what a kill keeps), then kill
    durable, deadline = -1.0, time.monotonic() + 60.0
    while durable <= 1.0 and time.monotonic() < deadline:
        run.probe.spin_for(0.2)
        if list(run.bag.glob('*.mcap')):
            try:
                durable = read_state(run.bag)[0][-1, 0]
            except (BagError, IndexError):
                pass
    run.probe.close()
    assert run.node.kill_group() == -signal.SIGKILL
    status = BagReader(run.bag).status()
    assert status.truncated and not status.finalized
    rows, columns = read_state(run.bag)
    assert rows[-1, 0] >= durable > 1.0 and columns[0] == 't'
    assert np.all(np.diff(rows[:, 0]) > 0)
    result = _run([executable('rattle-analyze'), str(run.bag), '--json'])
    assert result.returncode == EXIT_TRUNCATED, result.stderr
    report = json.loads(result.stdout)
    assert report['finalized'] is False and report['truncated'] is True
    assert report['covered_s'][1] == rows[-1, 0]
    assert report['segments'][0]['unloaded']['impact'] == 'no-impact'
    assert 'TRUNCATED' in result.stderr and f'{rows[-1, 0]:.3f} s simulated' in result.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_a_full_disk_under_the_node_keeps_what_was_written(tmp_path, tmpfs):
    """The node recording into a 3 MB tmpfs: the run goes on, the bag's start reads."""
    target = tmpfs('small_node', size='3m')
    run = _Recording(target, 'bag', {'record_profile': 'full'})
    run.wait_for(4.0)  # about 19 MB/s: the disk fills within the first 0.2 s
    # 3 s of states received (a probe that discovers the node late misses its first ones)
    assert run.probe.spin_until(lambda: len(run.states) >= 3000, 30.0)
    code = run.signal_group(signal.SIGINT)
    output = run.node.output()
    assert code == 1 and 'No space left on device' in output, output
    assert 'Traceback' not in output, (code, output)
    status = BagReader(run.bag).status()
    assert not status.complete
    assert status.session.how == RECORDING_FAILED if status.finalized else status.truncated
    rows, _ = read_state(run.bag)
    assert 0.0 < rows[-1, 0] < 0.5
    # Every message from the failure to the end is counted: at least the joint state, mesh
    # accelerations and clock of every chunk published after the bag's last sample.
    written, dropped = (int(n) for n in re.search(
        r'recorded (\d+) messages to \S+ \((\d+) dropped\)', output).groups())
    assert written == sum(status.counts.values())
    after = sum(1 for _, m in run.states
                if m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec > rows[-1, 0])
    assert after > 2000 and dropped >= 3 * after, (after, dropped)
    assert _run([executable('rattle-analyze'), str(run.bag)]).returncode == EXIT_TRUNCATED


@pytest.mark.ros
def test_an_existing_record_path_stops_the_node_with_a_clear_error(tmp_path):
    """The node refuses to overwrite a bag and exits with code 2."""
    existing = tmp_path / 'taken'
    existing.mkdir()
    node = NodeProcess(next_domain_id(), {'record_path': str(existing)})
    assert node.wait(30.0) == 2
    assert 'already exists' in node.output()
    assert list(existing.iterdir()) == []


@pytest.mark.ros
def test_a_dangling_symlink_record_path_stops_the_node_at_once(tmp_path):
    """A record_path that is a dangling link: one line naming it, exit 2."""
    link = tmp_path / 'bag'
    link.symlink_to(tmp_path / 'gone' / 'bag')
    node = NodeProcess(next_domain_id(), {'record_path': str(link)})
    assert node.wait(30.0) == 2
    assert 'dangling symbolic link' in node.output()


@pytest.mark.ros
@pytest.mark.slow
def test_replay_delivers_every_message_in_order(recorded):
    """A subscriber in another process receives the recorded messages in order, none lost.

    What the protocol guarantees: the replay's publishers and this subscriber are reliable
    with keep-all history, so from the moment they have discovered each other no message
    is dropped on either side, however slowly this process reads.  Messages published
    before that moment (durability volatile) are not delivered; ``--delay 3`` gives
    discovery time, but on a loaded machine it can take longer.  So what arrives is the
    recorded sequence from some message on, to its end, without a gap.
    """
    with AnyReader([recorded['bag']], default_typestore=typestore()) as reader:
        expected = [reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in
                    reader.messages() if c.topic == '/driveline/joint_states']
    expected = [(t.sec, t.nanosec) for t in expected]
    counts = read_topic_counts(recorded['bag'])
    domain = next_domain_id()
    probe = Probe(domain)
    joints = probe.subscribe('/driveline/joint_states', JointState, keep_all=True)
    throttle = probe.subscribe('/throttle', Float64, keep_all=True)
    code, out = _replay_into(probe, domain, recorded['bag'], '--rate', '2', '--topics',
                             '/driveline/joint_states', '/throttle')
    assert code == 0, out
    assert f"published {counts['/driveline/joint_states'] + counts['/throttle']} messages" in out
    got = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in joints]
    assert got and got == expected[len(expected) - len(got):], out
    sent = recorded['sent']['/throttle']
    assert [m.data for _, m in throttle] == sent[len(sent) - len(throttle):]


@pytest.mark.ros
@pytest.mark.slow
def test_replay_offers_the_description_latched(recorded):
    """The replay's description publisher is transient local: a late subscriber still gets it.

    The probe subscribes only once the replay's publisher is in the graph and has had half
    a second to publish (the description is the bag's first message, replayed at once).
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    domain = next_domain_id()
    probe = Probe(domain)
    replay = subprocess.Popen([executable('rattle-replay'), str(recorded['bag']), '--delay', '0',
                               '--topics', '/rattle_sim/description', '/clock'],
                              env=ros_env(domain), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        info = []
        assert probe.spin_until(lambda: info.extend(probe.node.get_publishers_info_by_topic(
            '/rattle_sim/description')) or info, 30.0)
        assert info[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        probe.spin_for(0.5)
        got = []
        probe.node.create_subscription(
            String, '/rattle_sim/description', got.append,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert probe.spin_until(lambda: got, 10.0)
        assert json.loads(got[0].data)['preset'] == 'clutch_a'
    finally:
        replay.kill()
        replay.communicate(timeout=30)
        probe.close()


@pytest.mark.ros
@pytest.mark.slow
def test_a_gearbox_bag_replays_a_joint_state_per_coupling_and_the_pairs_layout(tmp_path):
    """five_speed recorded by the node and replayed: the pairs' names and their order.

    Each replayed JointState has an entry per coupling, the pairs' named after them, and
    each mesh_accelerations message one entry per pair under the label that lists them.
    """
    meshes = [f'{p}_mesh' for p in ('first', 'second', 'third', 'fourth', 'fifth')]
    bag = tmp_path / 'box'
    node = NodeProcess(next_domain_id(), {'preset': 'five_speed', 'duration_s': 0.3,
                                          'real_time_factor': 0.0, 'record_path': str(bag)})
    assert node.wait(120.0) == 0, node.output()
    counts = read_topic_counts(bag)
    domain = next_domain_id()
    probe = Probe(domain)
    joints = probe.subscribe('/driveline/joint_states', JointState, keep_all=True)
    accel = probe.subscribe('/driveline/mesh_accelerations', Float64MultiArray, keep_all=True)
    code, out = _replay_into(probe, domain, bag, '--topics', '/driveline/joint_states',
                             '/driveline/mesh_accelerations')
    assert code == 0, out
    published = counts['/driveline/joint_states'] + counts['/driveline/mesh_accelerations']
    assert f'published {published} messages' in out
    assert joints and accel, out
    for _, msg in joints:
        assert list(msg.name) == ['clutch_damper', 'input_shaft'] + meshes + ['drive_shaft']
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 8
    for _, msg in accel:
        assert [d.label for d in msg.layout.dim] == [','.join(meshes)]
        assert msg.layout.dim[0].size == len(msg.data) == 5


def _write_long_bag(bag: Path, seconds: int) -> int:
    """Record ``seconds`` of what the node records at its defaults, built from canned messages.

    Per simulated millisecond a joint state, the mesh accelerations and the clock; every
    10 ms an analysis-profile state batch of 1000 samples (random float32, 24 kB, which
    zstd cannot shrink); every second the diagnostics.  Return the messages written.
    """
    store = typestore()
    types = store.types
    joint = types['sensor_msgs/msg/JointState'](
        header=types['std_msgs/msg/Header'](stamp=types['builtin_interfaces/msg/Time'](
            sec=0, nanosec=0), frame_id=''), name=list(NAMES), position=np.zeros(5),
        velocity=np.zeros(5), effort=np.zeros(5))
    mesh = types['std_msgs/msg/Float64MultiArray'](
        layout=types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0), data=np.zeros(2))
    clock = types['rosgraph_msgs/msg/Clock'](clock=types['builtin_interfaces/msg/Time'](
        sec=0, nanosec=0))
    text = types['std_msgs/msg/String'](data=json.dumps({'preset': 'clutch_a'}))
    canned = {topic: bytes(store.serialize_cdr(msg, msgtype)) for topic, msgtype, msg in (
        ('/driveline/joint_states', 'sensor_msgs/msg/JointState', joint),
        ('/driveline/mesh_accelerations', 'std_msgs/msg/Float64MultiArray', mesh),
        ('/clock', 'rosgraph_msgs/msg/Clock', clock),
        ('/rattle_sim/description', 'std_msgs/msg/String', text))}
    columns = ['engaged_mesh.delta', 'unloaded_mesh.delta', 'clutch_damper.delta',
               'engaged_mesh.accel', 'unloaded_mesh.accel', 'clutch_damper.force']
    rng = np.random.default_rng(1)
    recorder = BagRecorder(bag)
    recorder.write('/rattle_sim/description', 'std_msgs/msg/String', 0,
                   canned['/rattle_sim/description'])
    for ms in range(1, seconds * 1000 + 1):
        stamp = ms * 1_000_000
        for topic, msgtype in (('/driveline/joint_states', 'sensor_msgs/msg/JointState'),
                               ('/driveline/mesh_accelerations',
                                'std_msgs/msg/Float64MultiArray'),
                               ('/clock', 'rosgraph_msgs/msg/Clock')):
            recorder.write(topic, msgtype, stamp, canned[topic])
        if ms % 10 == 0:
            label = (f'sample k0={(ms - 10) * 100} dk=1 rate_hz=100000.0 throttle=1.0 '
                     'engine_rpm=1800.0 firing_hz=60.0')
            recorder.write(STATE_TOPIC, 'std_msgs/msg/Float32MultiArray', stamp,
                           state_message(store, ANALYSIS, rng.normal(size=(1000, 6)), columns,
                                         label))
        if ms % 1000 == 0:
            recorder.write('/rattle_sim/description', 'std_msgs/msg/String', stamp,
                           canned['/rattle_sim/description'])
            while recorder.backlog() > 50:  # a producer no faster than the writer
                time.sleep(0.01)
    recorder.close()
    assert recorder.error is None and recorder.dropped == 0
    return recorder.written


@pytest.mark.ros
@pytest.mark.slow
def test_replaying_a_60_s_recording_streams_in_under_300_mb(tmp_path, monkeypatch):
    """rattle-replay of 60 simulated seconds (186,000 messages, 130 MB) peaks under 300 MB.

    It reads the bag message by message twice, holding at most a second of it; holding its
    messages in memory instead takes about 370 MiB on this bag (measured).
    """
    bag = tmp_path / 'long'
    count = _write_long_bag(bag, 60)
    size = sum(f.stat().st_size for f in bag.iterdir())
    assert count == 60 * 3100 + 61 and size > 120e6
    monkeypatch.setenv('ROS_DOMAIN_ID', str(next_domain_id()))
    proc, peak_kb = run_measuring_peak('rattle_sim.cli.replay',
                                       [str(bag), '--rate', '1000', '--delay', '0'],
                                       timeout_s=600)
    assert proc.returncode == 0, proc.stderr
    assert f'published {count} messages' in proc.stdout + proc.stderr
    print(f'peak RSS of rattle-replay on 60 s ({size / 1e6:.0f} MB): {peak_kb / 1024:.0f} MiB')
    assert 0 < peak_kb < 300 * 1024, peak_kb


@pytest.mark.ros
@pytest.mark.slow
def test_replay_of_a_truncated_bag_says_how_much_it_replays(recorded, tmp_path):
    """Half a bag replays what it holds, names the span and exits 4."""
    cut = _cut(recorded['bag'], 0.5, tmp_path / 'half_replay')
    result = _run([executable('rattle-replay'), str(cut), '--rate', '1000', '--delay', '0',
                   '--topics', '/throttle', '/clock'], env=ros_env(next_domain_id()))
    assert result.returncode == EXIT_TRUNCATED, result.stdout + result.stderr
    warning = [line for line in result.stderr.splitlines() if 'warning' in line]
    assert warning and 'TRUNCATED' in warning[0] and 's of recorded time' in warning[0]
    assert 'replaying up to its last complete record' in warning[0]


@pytest.mark.slow
def test_analysing_a_120_s_recording_stays_under_500_mb(tmp_path):
    """A 120-s recording (12 million samples) streams through rattle-analyze in < 500 MB.

    The samples are constructed (WOT: in contact, P-P 6; coast: both flanks, P-P 100), so
    the result is known exactly; the bag is written by the real recorder.
    """
    from rattle_sim.model.scenario import build_scenario
    bag = tmp_path / 'long'
    recorder = BagRecorder(bag)
    state = StateRecorder(recorder, LAYOUT)
    store = typestore()
    text = json.dumps(describe(build_scenario('clutch_a', 'wot', 1800.0)), default=float)
    recorder.write('/rattle_sim/description', 'std_msgs/msg/String', 0,
                   store.serialize_cdr(store.types['std_msgs/msg/String'](data=text),
                                       'std_msgs/msg/String'))
    hb, firing, m = 5e-5, 60.0, 10_000
    for k0 in range(0, 12_000_000, m):
        rows = np.zeros((m, LAYOUT.width))
        t = np.arange(k0, k0 + m) * DT
        rows[:, 0] = t
        phase = 2 * np.pi * firing * t
        wot = k0 < 6_000_000
        rows[:, LAYOUT.column('engaged_mesh', 'delta')] = 2 * hb
        rows[:, LAYOUT.column('unloaded_mesh', 'delta')] = 2 * hb * (1.0 if wot else
                                                                     np.sin(phase))
        rows[:, LAYOUT.column('unloaded_mesh', 'accel')] = (3.0 if wot else 50.0) * np.cos(phase)
        rows[:, LAYOUT.column('engaged_mesh', 'accel')] = np.cos(phase)
        state.add(rows, 1.0 if wot else 0.0, 1800.0, firing)
        while recorder.backlog() > 100:  # a producer no faster than the writer
            time.sleep(0.01)
    state.flush()
    recorder.close()
    assert recorder.error is None and recorder.dropped == 0
    # The analysis reports its own peak resident set (run_measuring_peak: getrusage would
    # charge the child with the memory of this whole test run, which forked it).
    proc, peak_kb = run_measuring_peak('rattle_sim.cli.analyze', [str(bag), '--json'])
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    report = json.loads(out)
    wot, coast = report['segments']
    assert (wot['condition'], coast['condition']) == ('wot', 'coast')
    assert wot['end_s'] == pytest.approx(60.0 - DT) and coast['end_s'] == pytest.approx(120 - DT)
    assert wot['unloaded']['pp_acceleration_m_s2'] == pytest.approx(6.0, rel=1e-6)
    assert coast['unloaded']['pp_acceleration_m_s2'] == pytest.approx(100.0, rel=1e-6)
    assert (wot['unloaded']['impact'], coast['unloaded']['impact']) == ('no-impact',
                                                                        'double-sided')
    assert peak_kb < 500_000, peak_kb  # kB
    print(f'peak RSS of rattle-analyze on 120 s: {peak_kb / 1024:.0f} MiB')
