"""Recording rosbag2 bags (metadata version 9, MCAP storage) through rosbags.

:class:`BagRecorder` hands messages to a writer *process*
(``python -m rattle_sim.ros.recording``), so that writing to disk never
competes with the integration thread for the interpreter lock.  Producers
pass a topic, a type, a timestamp and CDR bytes; a feeder thread pickles
them in batches into the writer's standard input.

The MCAP chunks are compressed with zstd (rosbags' ``storage`` compression
mode; ``metadata.yaml`` then names no file or message compression): the
``mcap`` readers, rosbags and rosbag2's own MCAP plugin, whose ``zstd_fast``
preset writes the same, all read them.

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
  end of the last complete chunk (which stays readable) and drains its
  input;
* the writer ignores SIGINT and SIGTERM (they are blocked from before it
  starts), so that Ctrl-C in a terminal, which signals the whole process
  group, cannot kill it: it finalises the bag when its input ends, that is
  when the recorder is closed or the recording process dies (SIGKILL, a
  crash);
* :meth:`BagRecorder.close` finishes even when interrupted (a second Ctrl-C).
"""

import errno
import functools
import os
from pathlib import Path
import pickle
import queue
import resource
import signal
import subprocess
import sys
import threading
import time
from typing import Union

from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from rattle_sim.errors import RecordingError
from rattle_sim.ros.state_recorder import typestore

__all__ = ['BAG_VERSION', 'BagRecorder', 'write_bag']

#: Metadata version written (rosbag2 on Jazzy reads 9).
BAG_VERSION = 9

#: Messages handed to the writer process in one queue item.
BATCH_SIZE = 64

#: Seconds to wait for the writer process to finish the bag.
CLOSE_TIMEOUT_S = 120.0

#: Signals the writer process never acts on (the recording process decides when to stop).
WRITER_IGNORES = (signal.SIGINT, signal.SIGTERM)

#: Prefix of the ``custom_data`` keys of ``metadata.yaml`` written by rattle_sim.
CUSTOM_PREFIX = 'rattle_sim.'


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


class _Storage:
    """The rosbags writer, and the end of the data known to be on disk."""

    def __init__(self, path: Path) -> None:
        self.writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.connections = {}
        self.good_offset = 0
        self.durable = 0
        self.written = 0

    def open(self) -> None:
        self.writer.open()
        self.flush()

    def write(self, topic: str, msgtype: str, stamp: int, data: bytes) -> None:
        key = (topic, msgtype)
        if key not in self.connections:
            self.connections[key] = self.writer.add_connection(topic, msgtype,
                                                               typestore=typestore())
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

    def _sync(self) -> None:
        storage = self.writer.storage
        storage.bio.flush()
        self.good_offset = storage.bio.tell()
        self.durable = self.written

    def abandon(self) -> None:
        """Stop writing after a failure: cut the file back to its last complete chunk."""
        storage, self.writer.storage = self.writer.storage, None
        if storage is None:
            return
        raw = storage.bio.raw  # below the buffer, which holds what failed to go out
        try:
            raw.truncate(self.good_offset)
        except OSError:
            pass
        raw.close()  # a closed raw file makes the buffer's close a no-op


def write_bag(path: str, flush_interval_s: float, stream, report) -> int:
    """Write the items arriving on ``stream`` into a new bag; return an exit code.

    This is the writer process's main loop (``python -m rattle_sim.ros.recording``).
    It finalises the bag when the stream ends, whether the recorder closed it
    or the recording process died.  It reports on ``report``, each as soon as
    it happens: ``('ready', mcap path)``, ``('error', message)`` and finally
    ``('done', {'written', 'durable', 'finalized', 'cpu_s'})``.

    :param path: bag directory to create
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param stream: binary stream of pickled ``('messages', [(topic, type, stamp, cdr)])``
        and ``('custom', {key: value})`` items
    :param report: binary stream for the reports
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
    failed = False
    last_flush = time.monotonic()
    while True:
        try:
            item = inbox.get(timeout=flush_interval_s)
        except queue.Empty:
            item = ('messages', ())
        if item is None:
            break
        kind, data = item
        if failed:
            continue  # drain the input, so that the recording process never blocks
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
            failed = True
            _send(report, 'error', f'writing {path!r} failed: {_describe(exc)}; the bag keeps '
                                   f'the {storage.durable} messages written before')
            storage.abandon()
    finalized = False
    if not failed:
        try:
            usage = resource.getrusage(resource.RUSAGE_SELF)
            storage.writer.set_custom_data(CUSTOM_PREFIX + 'writer_cpu_s',
                                           f'{usage.ru_utime + usage.ru_stime:.3f}')
            storage.writer.close()
            storage.durable = storage.written
            finalized = True
        except Exception as exc:
            _send(report, 'error', f'finalising {path!r} failed: {_describe(exc)}; the bag '
                                   f'keeps the {storage.durable} messages written before')
            storage.abandon()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    _send(report, 'done', {'written': storage.written, 'durable': storage.durable,
                           'finalized': finalized, 'cpu_s': usage.ru_utime + usage.ru_stime})
    return 0 if finalized else 1


def _read_items(stream, inbox: queue.Queue) -> None:
    """Unpickle items from ``stream`` into ``inbox``; end with None at EOF or breakage."""
    try:
        while True:
            inbox.put(pickle.load(stream))
    except (EOFError, pickle.UnpicklingError, OSError, ValueError):
        pass  # the recording process closed the pipe, or died mid-item
    inbox.put(None)


def _spawn_writer(path: Path, flush_interval_s: float) -> subprocess.Popen:
    """Start the writer process with SIGINT and SIGTERM blocked from its first instruction."""
    command = [sys.executable, '-m', 'rattle_sim.ros.recording', str(path),
               repr(float(flush_interval_s))]
    # The child inherits the signal mask of the thread that starts it, and exec keeps it:
    # a terminal's Ctrl-C reaches the writer before Python has run a line, so block it here.
    old = signal.pthread_sigmask(signal.SIG_BLOCK, WRITER_IGNORES)
    try:
        return subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                close_fds=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class BagRecorder:
    """A rosbag2 (v9, MCAP, zstd chunks) writer running in its own process.

    Messages are collected in batches of :data:`BATCH_SIZE`; a feeder thread
    pickles each batch into the writer process's standard input.

    :param path: bag directory to create; must not exist
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param max_batches: batches buffered before producers are told to drop
    :raises RecordingError: if the path exists or its directory cannot be created
    """

    def __init__(self, path: Union[str, Path], *, flush_interval_s: float = 0.5,
                 max_batches: int = 2000) -> None:
        self.path = Path(path)
        _check_path(self.path)
        self.queued = 0
        self.written = 0
        self.dropped = 0
        self.finalized = False
        self.writer_cpu_s = None
        self.mcap_path = None
        #: The first failure of the recording, as soon as it is known (None while all is well).
        self.error: Union[str, None] = None
        self._closed = False
        self._pending = []
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._done = threading.Event()
        self._batches = queue.Queue(maxsize=max_batches)
        self._process = _spawn_writer(self.path, flush_interval_s)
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
                pickle.dump(item, stream, protocol=pickle.HIGHEST_PROTOCOL)
                stream.flush()
            except (BrokenPipeError, OSError, ValueError) as exc:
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
                elif kind == 'error':
                    self._fail(detail)
                elif kind == 'done':
                    self.written = detail['durable']
                    self.finalized = detail['finalized']
                    self.writer_cpu_s = detail['cpu_s']
                    break
        except (EOFError, pickle.UnpicklingError, OSError, ValueError):
            self._fail('the bag writer ended unexpectedly (exit code '
                       f'{self._process.poll()}); the bag is not finalised')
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
        if isinstance(payload, (memoryview, bytearray)):
            payload = bytes(payload)
        with self._lock:
            if self._closed:
                return
            if self.error is not None:
                self.dropped += 1
                return
            self._pending.append((topic, msgtype, int(timestamp_ns), payload))
            if len(self._pending) >= BATCH_SIZE:
                self._hand_over()

    def set_custom_data(self, **values) -> None:
        """Record ``rattle_sim.<key>: value`` pairs in ``metadata.yaml``'s ``custom_data``."""
        with self._lock:
            if not self._closed:
                self._hand_over()
                try:
                    self._batches.put_nowait(('custom', dict(values)))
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
            self._batches.put_nowait(('messages', batch))
            self.queued += len(batch)
        except queue.Full:
            self.dropped += len(batch)

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> None:
        """Write what is queued, then finalise the bag (MCAP summary and metadata.yaml).

        Runs to its end even if interrupted (KeyboardInterrupt is held back while it
        waits): the bag matters more than a second Ctrl-C.
        """
        with self._lock:
            if self._closed:
                return
            self._hand_over()
            self._closed = True
            if self.dropped:
                try:
                    self._batches.put_nowait(('custom', {'dropped_messages': self.dropped}))
                except queue.Full:
                    pass
        deadline = time.monotonic() + timeout
        self._uninterrupted(lambda: self._end_input(deadline), deadline)
        self._uninterrupted(lambda: self._feeder.join(max(deadline - time.monotonic(), 0.0)),
                            deadline)
        self._uninterrupted(lambda: self._done.wait(max(deadline - time.monotonic(), 0.0)),
                            deadline)
        self._uninterrupted(lambda: self._process.wait(max(deadline - time.monotonic(), 0.1)),
                            deadline)
        if not self._done.is_set():
            self._fail(f'the bag writer did not finish within {timeout:g} s')

    def _end_input(self, deadline: float) -> None:
        while self._feeder.is_alive() and time.monotonic() < deadline:
            try:
                self._batches.put(None, timeout=0.1)
                return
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
    if not path.parent.is_dir():
        msg = f'record path {str(path)!r}: parent directory does not exist'
        raise RecordingError(msg)
    try:
        path.mkdir()
    except OSError as exc:
        msg = f'record path {str(path)!r}: cannot create the bag directory: {_describe(exc)}'
        raise RecordingError(msg) from None
    path.rmdir()  # rosbags' writer creates it again, and refuses an existing one


def _main(argv: list) -> int:
    """Entry point of the writer process: ``python -m rattle_sim.ros.recording PATH FLUSH_S``."""
    for sig in WRITER_IGNORES:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, WRITER_IGNORES)  # ignored now, not pending
    return write_bag(argv[0], float(argv[1]), sys.stdin.buffer, sys.stdout.buffer)


if __name__ == '__main__':
    sys.exit(_main(sys.argv[1:]))
