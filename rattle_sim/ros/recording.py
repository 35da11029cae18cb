"""Recording rosbag2 bags (metadata version 9, MCAP storage) through rosbags.

:class:`BagRecorder` hands messages to a writer *process*
(``python -m rattle_sim.ros.recording``), so that writing to disk never
competes with the integration thread for the interpreter lock.  Producers
pass a topic, a type, a timestamp and CDR bytes; they are pickled in batches,
which a feeder thread writes into the writer's standard input.

The MCAP chunks are compressed with zstd (rosbags' ``storage`` compression
mode; ``metadata.yaml`` then names no file or message compression): the
``mcap`` readers, rosbags and rosbag2's own MCAP plugin, whose ``zstd_fast``
preset writes the same, all read them.  Each topic's offered QoS is recorded
as rosbag2 (Jazzy) records it (:data:`OFFERED_QOS`), so that ``ros2 bag play``
offers the description latched again.

Safety:

* an existing path (a dangling symbolic link included) is never
  overwritten, and the bag directory is created first, so that a read-only
  or missing parent fails at once with :class:`RecordingError`;
* every ``flush_interval_s`` the writer closes the pending MCAP chunk and
  flushes the file, so that a bag whose writer is killed (no MCAP summary,
  no ``metadata.yaml``) still holds everything up to the last flush;
  :mod:`rattle_sim.ros.bag_reader` reads such bags and says they are truncated;
* a failure while writing (a full disk, say) is reported at once: the
  writer sends it back and :attr:`BagRecorder.error` is set while the
  recording goes on; the writer stops writing, cuts the file back to the
  end of the last complete chunk and finalises that part if it still can
  (MCAP summary and ``metadata.yaml``), then drains its input;
* the writer ignores the signals that stop the node
  (:data:`rattle_sim.ros.shutdown.STOP_SIGNALS`: SIGINT, SIGTERM, SIGHUP; they
  are blocked from before it starts), so that Ctrl-C in a terminal, a closed
  terminal or ``kill`` of the process group cannot kill it: it finalises the
  bag when its input ends, that is when the recorder is closed or the
  recording process dies (SIGKILL, a crash);
* the bag records how the session ended (:mod:`rattle_sim.ros.session_end`):
  :meth:`BagRecorder.close` sends the node's last word; input that ends
  without it is the node's death, and the writer then records how far the
  node had got (the latest log time handed to the recorder, which the writer
  reads from a few bytes of memory the two processes share);
* :meth:`BagRecorder.close` finishes even when interrupted (a second Ctrl-C),
  and its counts are what the bag holds: :attr:`BagRecorder.written` the
  messages on disk, :attr:`BagRecorder.dropped` every other message handed
  to the recorder.
"""

from collections import defaultdict
import errno
import functools
from io import BytesIO
import mmap
import os
from pathlib import Path
import pickle
import queue
import resource
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Sequence, Union

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import PendingChunk

from rattle_sim.errors import RecordingError
from rattle_sim.ros import topics
from rattle_sim.ros.session_end import CUSTOM_PREFIX, NODE_DIED, RECORDING_FAILED, SessionEnd
from rattle_sim.ros.session_end import STOPPED
from rattle_sim.ros.shutdown import STOP_SIGNALS
from rattle_sim.ros.state_recorder import typestore

__all__ = ['BAG_VERSION', 'BagRecorder', 'OFFERED_QOS', 'offered_qos', 'write_bag']

#: Metadata version written (rosbag2 on Jazzy reads 9).
BAG_VERSION = 9

#: Messages handed to the writer process in one queue item.
BATCH_SIZE = 64

#: Seconds to wait for the writer process to finish the bag.
CLOSE_TIMEOUT_S = 120.0

#: Signals the writer process never acts on: those the node survives (it decides when to stop).
WRITER_IGNORES = STOP_SIGNALS

#: rmw's infinite duration, as rosbag2 records it.
INFINITE = QosTime(9223372036, 854775807)

#: What the recorder tells the writer when it is closed: the node's last word.
END = 'end'


def offered_qos(qos: topics.Qos) -> Qos:
    """Return the rosbags QoS profile that a publisher with ``qos`` offers.

    :param qos: the node's QoS of a topic, as data
    """
    return Qos(QosHistory.KEEP_LAST, qos.depth,
               QosReliability.RELIABLE if qos.reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if qos.latched else QosDurability.VOLATILE,
               INFINITE, INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)


#: The offered QoS recorded per topic (by recorded name): what the node's publishers offer;
#: none for the inputs, whose publishers are other nodes (rosbag2 plays them with its default).
OFFERED_QOS = {t.recorded_name: (offered_qos(t.qos),) for t in topics.TOPICS
               if t.role != 'subscribed'}


@functools.lru_cache(maxsize=1)
def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.errno is not None:
        name = errno.errorcode.get(exc.errno, str(exc.errno))
        return f'{exc.strerror or exc} ({name})'
    return str(exc) or type(exc).__name__


def _send(report, kind: str, detail) -> None:
    try:
        pickle.dump((kind, detail), report)
        report.flush()
    except (BrokenPipeError, OSError, ValueError):
        pass  # the recording process is gone; the bag is all that matters now


class _Progress:
    """The latest log time handed to the recorder [ns] (-1 before any), in shared memory.

    :param fd: the memory's file descriptor, in the writer process; None creates it
    """

    SIZE = 8

    def __init__(self, fd: Union[int, None] = None) -> None:
        self.fd = os.memfd_create('rattle_sim_progress') if fd is None else fd
        if fd is None:
            os.ftruncate(self.fd, self.SIZE)
        self._map = mmap.mmap(self.fd, self.SIZE)
        if fd is None:
            self.set(-1)
        else:
            os.close(fd)

    def set(self, stamp_ns: int) -> None:
        struct.pack_into('<q', self._map, 0, stamp_ns)

    def get(self) -> int:
        return struct.unpack_from('<q', self._map, 0)[0]


class _Storage:
    """The rosbags writer, the end of the data known to be on disk, and its bookkeeping there.

    At every point where everything written is on disk (:meth:`_sync`) the writer's
    bookkeeping is noted, so that after a failure the bag can be finalised as it was then.
    """

    def __init__(self, path: Path) -> None:
        self.writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.connections = {}
        self.good_offset = 0
        self.durable = 0
        self.written = 0
        self._noted = None

    def open(self) -> None:
        self.writer.open()
        self.flush()

    def write(self, topic: str, msgtype: str, stamp: int, data: bytes) -> None:
        key = (topic, msgtype)
        if key not in self.connections:
            self.connections[key] = self.writer.add_connection(
                topic, msgtype, typestore=typestore(),
                offered_qos_profiles=OFFERED_QOS.get(topic, ()))
        storage = self.writer.storage
        chunks = len(storage.chunks)
        self.writer.write(self.connections[key], stamp, data)
        self.written += 1
        if len(storage.chunks) != chunks:  # a full chunk went out: make it count
            self._sync()

    def flush(self) -> None:
        # rosbags' MCAP storage buffers messages in a pending chunk of up to 1 MiB; closing
        # it and flushing the file puts everything so far on disk, readable after a crash.
        storage = self.writer.storage
        if storage.chunk.bio.tell():
            storage.close_chunk()
        self._sync()

    def finish(self, end: SessionEnd, cpu_s: float) -> None:
        """Finalise the bag (MCAP summary, ``metadata.yaml``), recording how it ended."""
        self._set_custom(end.custom_data())
        self.writer.set_custom_data(CUSTOM_PREFIX + 'writer_cpu_s', f'{cpu_s:.3f}')
        self.writer.close()
        self.durable = self.written

    def _set_custom(self, values: dict) -> None:
        for key, value in values.items():
            self.writer.set_custom_data(CUSTOM_PREFIX + key, str(value))

    def _sync(self) -> None:
        storage = self.writer.storage
        storage.bio.flush()
        self.good_offset = storage.bio.tell()
        self.durable = self.written
        w = self.writer
        self._noted = (len(w.connections), dict(w.counts), set(w.added_types), w.min_timestamp,
                       w.max_timestamp, len(storage.schemas), len(storage.channels),
                       len(storage.chunks), dict(storage.channel_stats),
                       storage.message_start_time, storage.message_end_time,
                       dict(self.connections))

    def _cut(self, storage) -> None:
        raw = storage.bio.raw  # below the buffer, which holds what failed to go out
        try:
            raw.truncate(self.good_offset)
        except OSError:
            pass
        raw.close()  # a closed raw file makes the buffer's close a no-op

    def abandon(self) -> None:
        """Stop writing: cut the file back to its last complete chunk."""
        storage, self.writer.storage = self.writer.storage, None
        if storage is not None:
            self._cut(storage)

    def salvage(self, end: SessionEnd) -> bool:
        """After a failure, finalise the bag as it was at its last complete chunk.

        The file is cut back there and the writer's bookkeeping set back to what it
        was then; its summary and ``metadata.yaml`` (which records ``end``) are then
        written if there is room.  Return True if the bag is finalised; if not, it
        stays cut at its last complete chunk.
        """
        storage = self.writer.storage
        if storage is None or self._noted is None:
            return False
        self._cut(storage)
        (connections, counts, types, t_min, t_max, schemas, channels, chunks, stats, start,
         stop, keys) = self._noted
        w = self.writer
        del w.connections[connections:], storage.schemas[schemas:]
        del storage.channels[channels:], storage.chunks[chunks:]
        w.counts, w.added_types, w.min_timestamp, w.max_timestamp = counts, types, t_min, t_max
        storage.channel_stats, storage.message_start_time = stats, start
        storage.message_end_time, self.connections = stop, keys
        storage.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self.written = self.durable
        try:
            storage.bio = open(storage.path, 'r+b')
            storage.bio.seek(self.good_offset)
            self._set_custom(end.custom_data())
            w.close()
            return True
        except Exception:  # no room for the summary either: keep the cut file
            w.storage = None
            if not storage.bio.closed:
                self._cut(storage)
            for leftover in (w.metapath, w.metapath.with_suffix('.yaml.tmp')):
                try:
                    leftover.unlink(missing_ok=True)
                except OSError:
                    pass
            return False


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def write_bag(path: str, flush_interval_s: float, stream, report,
              progress: Union[_Progress, None] = None) -> int:
    """Write the items arriving on ``stream`` into a new bag; return an exit code.

    This is the writer process's main loop (``python -m rattle_sim.ros.recording``).
    It finalises the bag when the stream ends, whether the recorder closed it
    (its last word, an ``end`` item, came first) or the recording process died.
    It reports on ``report``, each as soon as it happens: ``('ready', mcap path)``,
    ``('durable', messages on disk)``, ``('error', message)`` and finally
    ``('done', {'written', 'durable', 'finalized', 'session_end', 'cpu_s'})``.

    :param path: bag directory to create
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param stream: binary stream of pickled ``('messages', [(topic, type, stamp, cdr)])``,
        ``('custom', {key: value})`` and finally ``('end', {'reason', 'dropped'})`` items
    :param report: binary stream for the reports
    :param progress: the latest log time handed to the recorder, shared with it
    """
    storage = None
    try:
        storage = _Storage(Path(path))
        storage.open()
    except Exception as exc:  # rosbags raises its own error types, and OSError
        _send(report, 'error', f'cannot open bag {path!r}: {_describe(exc)}')
        if storage is not None:
            storage.abandon()
        return 1
    _send(report, 'ready', str(storage.writer.storage.path))
    inbox = queue.Queue()
    threading.Thread(target=_read_items, args=(stream, inbox), daemon=True).start()
    last_word, end, finalized = None, None, False
    last_flush, reported = time.monotonic(), storage.durable
    while True:
        try:
            item = inbox.get(timeout=flush_interval_s)
        except queue.Empty:
            item = ('messages', ())
        if item is None:
            break
        kind, data = item
        if kind == END:
            last_word = data
            continue
        if end is not None:
            continue  # failed: drain the input, so that the recording process never blocks
        try:
            if kind == 'custom':
                for key, value in data.items():
                    storage.writer.set_custom_data(CUSTOM_PREFIX + key, str(value))
            else:
                for topic, msgtype, stamp, payload in data:
                    storage.write(topic, msgtype, stamp, payload)
            if time.monotonic() - last_flush >= flush_interval_s:
                storage.flush()
                last_flush = time.monotonic()
        except Exception as exc:  # a full disk, an I/O error, a bad message
            error = f'writing {path!r} failed: {_describe(exc)}'
            end = SessionEnd(RECORDING_FAILED, error=error)
            finalized = storage.salvage(end)
            _send(report, 'error', f'{error}; the bag keeps the {storage.durable} messages '
                                   'written before' + ('' if finalized else ', not finalised'))
        if storage.durable != reported:
            reported = storage.durable
            _send(report, 'durable', reported)
    if end is None:
        reached = progress.get() if progress is not None else -1
        reached_s = reached * 1e-9 if reached >= 0 else None
        if last_word is not None:
            end = SessionEnd(STOPPED, reason=last_word.get('reason'), reached_s=reached_s)
            if last_word.get('dropped'):
                storage.writer.set_custom_data(CUSTOM_PREFIX + 'dropped_messages',
                                               str(last_word['dropped']))
        else:
            end = SessionEnd(NODE_DIED, reached_s=reached_s)
        try:
            storage.finish(end, _cpu_s())
            finalized = True
        except Exception as exc:
            error = f'finalising {path!r} failed: {_describe(exc)}'
            end = SessionEnd(RECORDING_FAILED, error=error)
            finalized = storage.salvage(end)
            _send(report, 'error', f'{error}; the bag keeps the {storage.durable} messages '
                                   'written before' + ('' if finalized else ', not finalised'))
    _send(report, 'done', {'written': storage.written, 'durable': storage.durable,
                           'finalized': finalized, 'session_end': end.how, 'cpu_s': _cpu_s()})
    return 0 if finalized and end.how != RECORDING_FAILED else 1


def _pickled(item) -> bytes:
    """Return an item for the writer's input, pickled.

    The producer pickles (the integration thread, which holds the interpreter lock
    anyway), so that the feeder thread only writes bytes, which it does without the lock:
    pickling on the feeder would hand the lock back and forth with the integration thread.
    """
    return pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)


def _read_items(stream, inbox: queue.Queue) -> None:
    """Unpickle items from ``stream`` into ``inbox``; end with None at EOF or breakage."""
    try:
        while True:
            inbox.put(pickle.load(stream))
    except (EOFError, pickle.UnpicklingError, OSError, ValueError):
        pass  # the recording process closed the pipe, or died mid-item
    inbox.put(None)


def _spawn_writer(path: Path, flush_interval_s: float, progress: _Progress) -> subprocess.Popen:
    """Start the writer process with the stop signals blocked from its first instruction."""
    command = [sys.executable, '-m', 'rattle_sim.ros.recording', str(path),
               repr(float(flush_interval_s)), str(progress.fd)]
    # The child inherits the signal mask of the thread that starts it, and exec keeps it:
    # a terminal's Ctrl-C reaches the writer before Python has run a line, so block it here.
    old = signal.pthread_sigmask(signal.SIG_BLOCK, WRITER_IGNORES)
    try:
        return subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                close_fds=True, pass_fds=(progress.fd,))
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        os.close(progress.fd)  # the map keeps the memory; the writer has its own descriptor


def _exit_text(code: Union[int, None]) -> str:
    if code is None:
        return 'still running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


class BagRecorder:
    """A rosbag2 (v9, MCAP, zstd chunks) writer running in its own process.

    Messages are collected in batches of :data:`BATCH_SIZE`, each pickled where it is
    complete; a feeder thread writes the batches into the writer process's standard input.

    :param path: bag directory to create; must not exist
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param max_batches: batches buffered before producers are told to drop
    :raises RecordingError: if the path exists or its directory cannot be created
    """

    def __init__(self, path: Union[str, Path], *, flush_interval_s: float = 0.5,
                 max_batches: int = 2000) -> None:
        self.path = Path(path)
        _check_path(self.path)
        #: Messages handed to :meth:`write` (dropped ones included).
        self.offered = 0
        self.queued = 0
        #: Messages on disk in the bag (as the writer last reported).
        self.written = 0
        #: Messages handed to the recorder that the bag does not hold (all of them once
        #: closed; before that, those the recorder itself dropped).
        self.dropped = 0
        self.finalized = False
        #: How the session ended, as the bag records it (set by :meth:`close`).
        self.session_end = None
        self.writer_cpu_s = None
        self.mcap_path = None
        #: The first failure of the recording, as soon as it is known (None while all is well).
        self.error: Union[str, None] = None
        self._closed = False
        self._pending = []
        self._latest = -1
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._done = threading.Event()
        self._batches = queue.Queue(maxsize=max_batches)
        self._progress = _Progress()
        self._process = _spawn_writer(self.path, flush_interval_s, self._progress)
        self._feeder = threading.Thread(target=self._feed, name='rattle_sim_recorder_feed',
                                        daemon=True)
        self._reporter = threading.Thread(target=self._read_reports,
                                          name='rattle_sim_recorder_reports', daemon=True)
        self._feeder.start()
        self._reporter.start()

    # Writer process -------------------------------------------------------------------------

    def _fail(self, message: str) -> None:
        if self.error is None:
            self.error = message

    def _feed(self) -> None:
        stream = self._process.stdin
        while True:
            item = self._batches.get()
            if item is None:
                break
            try:
                stream.write(item)  # pickled by the producer: no GIL held while it is written
                stream.flush()
            except (BrokenPipeError, OSError, ValueError) as exc:
                # The writer is gone: its report (how it ended) is the error to keep.
                self._done.wait(10.0)
                self._fail(f'the bag writer stopped: {_describe(exc)}')
                break
        try:
            stream.close()
        except OSError:
            pass

    def _read_reports(self) -> None:
        stream = self._process.stdout
        try:
            while True:
                kind, detail = pickle.load(stream)
                if kind == 'ready':
                    self.mcap_path = detail
                    self._ready.set()
                elif kind == 'durable':
                    self.written = detail
                elif kind == 'error':
                    self._fail(detail)
                elif kind == 'done':
                    self.written = detail['durable']
                    self.finalized = detail['finalized']
                    self.session_end = detail['session_end']
                    self.writer_cpu_s = detail['cpu_s']
                    break
        except (EOFError, pickle.UnpicklingError, OSError, ValueError):
            try:
                code = self._process.wait(5.0)
            except subprocess.TimeoutExpired:
                code = None
            self._fail(f'the bag writer ended unexpectedly ({_exit_text(code)}); the bag keeps '
                       f'the {self.written} messages it had on disk, not finalised')
        finally:
            self._ready.set()
            self._done.set()

    def wait_ready(self, timeout: float = 30.0) -> bool:
        """Wait until the writer has created the bag (or failed); return True if it is ready."""
        self._ready.wait(timeout)
        return self.mcap_path is not None and self.error is None

    # Producers ------------------------------------------------------------------------------

    def write(self, topic: str, msgtype: str, timestamp_ns: int, payload) -> None:
        """Queue one message (thread-safe); batches go to the writer :data:`BATCH_SIZE` at once.

        After a failure messages are counted as dropped.

        :param topic: topic name
        :param msgtype: ROS type, e.g. ``std_msgs/msg/Float64``
        :param timestamp_ns: log time [ns]
        :param payload: CDR bytes (a memoryview is copied to bytes)
        """
        self.write_many(((topic, msgtype, int(timestamp_ns), payload),))

    def write_many(self, messages: Sequence[tuple]) -> None:
        """Queue messages ``(topic, msgtype, timestamp_ns, payload)`` as :meth:`write` does.

        One call per chunk of the simulation instead of one per message: the lock is
        taken once, and the messages are taken as they are (bytes payloads and int
        timestamps, as the node's wire templates give them, cost nothing more; other
        buffers are copied to bytes when their batch is handed over).
        """
        if not messages:
            return
        with self._lock:
            if self._closed:
                return
            self.offered += len(messages)
            latest = max([m[2] for m in messages])
            if latest > self._latest:
                self._latest = latest
                self._progress.set(latest)
            if self.error is not None:
                self.dropped += len(messages)
                return
            self._pending.extend(messages)
            if len(self._pending) >= BATCH_SIZE:
                self._hand_over()

    def set_custom_data(self, **values) -> None:
        """Record ``rattle_sim.<key>: value`` pairs in ``metadata.yaml``'s ``custom_data``."""
        with self._lock:
            if not self._closed:
                self._hand_over()
                try:
                    self._batches.put_nowait(_pickled(('custom', dict(values))))
                except queue.Full:
                    pass

    def backlog(self) -> int:
        """Return the batches queued for the writer and not yet taken (0..max_batches)."""
        return self._batches.qsize()

    def flush(self) -> None:
        """Hand what is pending to the writer now."""
        with self._lock:
            self._hand_over()

    def _hand_over(self) -> None:
        if not self._pending:
            return
        batch, self._pending = self._pending, []
        try:
            item = _pickled(('messages', batch))
        except TypeError:  # a memoryview or bytearray payload: as bytes
            item = _pickled(('messages', [(topic, msgtype, int(stamp), bytes(payload))
                                          for topic, msgtype, stamp, payload in batch]))
        try:
            self._batches.put_nowait(item)
            self.queued += len(batch)
        except queue.Full:
            self.dropped += len(batch)

    def close(self, reason: str = 'the recorder was closed',
              timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Write what is queued, then finalise the bag (MCAP summary and metadata.yaml).

        Runs to its end even if interrupted (KeyboardInterrupt is held back while it
        waits): the bag matters more than a second Ctrl-C.  Afterwards :attr:`written`
        is what the bag holds and :attr:`dropped` every other message handed over.

        :param reason: why the session stops, recorded in the bag (``stop_reason``)
        :param timeout: longest wait for the writer [s]
        """
        with self._lock:
            if self._closed:
                return
            self._hand_over()
            self._closed = True
            last_word = (END, {'reason': str(reason), 'dropped': self.dropped})
        deadline = time.monotonic() + timeout
        self._uninterrupted(lambda: self._end_input(last_word, deadline), deadline)
        self._uninterrupted(lambda: self._feeder.join(max(deadline - time.monotonic(), 0.0)),
                            deadline)
        self._uninterrupted(lambda: self._done.wait(max(deadline - time.monotonic(), 0.0)),
                            deadline)
        self._uninterrupted(lambda: self._process.wait(max(deadline - time.monotonic(), 0.1)),
                            deadline)
        if not self._done.is_set():
            self._fail(f'the bag writer did not finish within {timeout:g} s')
        self.dropped = max(self.offered - self.written, 0)

    def _end_input(self, last_word: tuple, deadline: float) -> None:
        for item in (last_word, None):
            while self._feeder.is_alive() and time.monotonic() < deadline:
                try:
                    self._batches.put(item if item is None else _pickled(item), timeout=0.1)
                    break
                except queue.Full:
                    continue

    @staticmethod
    def _uninterrupted(step, deadline: float) -> None:
        while True:
            try:
                step()
                return
            except KeyboardInterrupt:
                if time.monotonic() > deadline:
                    return
            except subprocess.TimeoutExpired:
                return


def _check_path(path: Path) -> None:
    """Refuse an existing path; create the bag directory and remove it, to test the parent.

    :raises RecordingError: with the reason, e.g. a read-only file system
    """
    if os.path.lexists(path):
        what = 'is a dangling symbolic link' if path.is_symlink() and not path.exists() \
            else 'already exists'
        msg = f'record path {str(path)!r} {what}; refusing to overwrite it (choose a new path)'
        raise RecordingError(msg)
    parent = path.parent
    if not parent.is_dir():
        ancestor = next((p for p in parent.parents if os.path.lexists(p)), None)
        if parent.exists() or (ancestor is not None and not ancestor.is_dir()):
            blocker = parent if parent.exists() else ancestor
            msg = f'record path {str(path)!r}: {str(blocker)!r} is not a directory'
        else:
            msg = f'record path {str(path)!r}: parent directory does not exist'
        raise RecordingError(msg)
    try:
        path.mkdir()
    except OSError as exc:
        msg = f'record path {str(path)!r}: cannot create the bag directory: {_describe(exc)}'
        raise RecordingError(msg) from None
    path.rmdir()  # rosbags' writer creates it again, and refuses an existing one


def _main(argv: list) -> int:
    """Entry point of the writer process: ``python -m rattle_sim.ros.recording PATH FLUSH_S FD``.

    ``FD`` is the shared memory of :class:`_Progress` (optional).
    """
    for sig in WRITER_IGNORES:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, WRITER_IGNORES)  # ignored now, not pending
    progress = _Progress(int(argv[2])) if len(argv) > 2 else None
    return write_bag(argv[0], float(argv[1]), sys.stdin.buffer, sys.stdout.buffer, progress)


if __name__ == '__main__':
    sys.exit(_main(sys.argv[1:]))
