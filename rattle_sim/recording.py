"""Recording rosbag2 bags (metadata version 9, MCAP storage) through rosbags.

:class:`BagRecorder` hands messages to a writer *process*, so that
serialization to disk never competes with the integration thread for the
interpreter lock.  Producers pass a topic, a type, a timestamp and CDR
bytes (or a batch of integrator samples, serialized in the writer).

Safety:

* an existing path is never overwritten;
* every ``flush_interval_s`` the writer closes the pending MCAP chunk and
  flushes the file, so that a bag whose writer is killed (no
  ``metadata.yaml``, no MCAP summary) still holds everything up to the last
  flush; :mod:`rattle_sim.bag_reader` reads such bags;
* if the recording process dies without closing the recorder (SIGKILL, a
  crash), the writer notices and finalises the bag itself.
"""

import multiprocessing
import os
from pathlib import Path
import queue
import threading
import time
from typing import Union

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from rattle_sim.errors import RattleSimError

#: Metadata version written (rosbag2 on Jazzy reads 9).
BAG_VERSION = 9

#: Topic of the high-rate integrator output.
STATE_TOPIC = '/driveline/state'

#: Message type of the high-rate integrator output.
STATE_TYPE = 'std_msgs/msg/Float64MultiArray'

#: Messages handed to the writer process in one queue item.
BATCH_SIZE = 64

#: Seconds to wait for the writer process to open the bag, and to finish it.
START_TIMEOUT_S = 30.0
CLOSE_TIMEOUT_S = 120.0

_STOP = 'stop'


class RecordingError(RattleSimError):
    """A recording could not be started or written."""


def typestore():
    """Return the rosbags type store of ROS 2 Jazzy."""
    return get_typestore(Stores.ROS2_JAZZY)


def state_batch_cdr(store, rows: np.ndarray, columns: list) -> bytes:
    """Serialize sample rows as a Float64MultiArray (CDR).

    The layout has two dimensions: ``sample`` (rows) and ``column``, whose
    label lists the column names separated by commas.

    :param store: rosbags type store
    :param rows: samples, shape (m, len(columns))
    :param columns: column names
    """
    types = store.types
    dims = [types['std_msgs/msg/MultiArrayDimension'](label='sample', size=rows.shape[0],
                                                      stride=rows.size),
            types['std_msgs/msg/MultiArrayDimension'](label=','.join(columns),
                                                      size=rows.shape[1], stride=rows.shape[1])]
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=dims, data_offset=0)
    msg = types[STATE_TYPE](layout=layout,
                            data=np.ascontiguousarray(rows, dtype=np.float64).ravel())
    return bytes(store.serialize_cdr(msg, STATE_TYPE))


def _flush(writer: Writer) -> None:
    # rosbags' MCAP storage buffers messages in a pending chunk of up to 1 MiB; closing
    # it and flushing the file puts everything so far on disk, readable after a crash.
    storage = getattr(writer, 'storage', None)
    chunk = getattr(storage, 'chunk', None)
    if chunk is not None and chunk.bio.tell():
        storage.close_chunk()
    bio = getattr(storage, 'bio', None)
    if bio is not None:
        bio.flush()


def _writer_main(path: str, inbox, outbox, flush_interval_s: float, parent_pid: int) -> None:
    """Run in the writer process: write what arrives until told to stop or orphaned.

    A watchdog thread finalises the bag if the recording process dies, even
    while the main loop is blocked on a message that will never complete.
    """
    store = typestore()
    writer = Writer(Path(path), version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    try:
        writer.open()
    except Exception as exc:  # rosbags raises its own error types
        outbox.send(('error', f'cannot open bag {path!r}: {exc}'))
        return
    outbox.send(('ready', None))
    lock = threading.Lock()
    closed = threading.Event()

    def finish() -> None:
        with lock:
            if not closed.is_set():
                writer.close()
                closed.set()

    def watchdog() -> None:
        while not closed.wait(flush_interval_s):
            if os.getppid() != parent_pid:  # orphaned: the recording process died
                finish()
                os._exit(0)

    threading.Thread(target=watchdog, name='rattle_sim_recorder_watchdog', daemon=True).start()
    connections = {}
    written = 0
    error = None
    last_flush = time.monotonic()
    while True:
        try:
            item = inbox.get(timeout=flush_interval_s)
        except queue.Empty:
            item = None
        except (EOFError, OSError):
            break
        if item == _STOP:
            break
        with lock:
            for topic, msgtype, stamp, payload in (item or ()):
                if error is not None:
                    break
                try:
                    if isinstance(payload, tuple):  # (rows bytes, shape, columns): state batch
                        raw, shape, columns = payload
                        payload = state_batch_cdr(store, np.frombuffer(raw).reshape(shape),
                                                  columns)
                    key = (topic, msgtype)
                    if key not in connections:
                        connections[key] = writer.add_connection(topic, msgtype,
                                                                 typestore=store)
                    writer.write(connections[key], stamp, payload)
                    written += 1
                except Exception as exc:  # keep the bag consistent; report once
                    error = f'{topic}: {exc}'
            if time.monotonic() - last_flush >= flush_interval_s:
                if error is None:
                    _flush(writer)
                last_flush = time.monotonic()
    finish()
    try:
        outbox.send(('done', (written, error)))
    except (BrokenPipeError, OSError):
        pass


class BagRecorder:
    """A rosbag2 (v9, MCAP) writer running in its own process.

    :param path: bag directory to create; must not exist
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param max_queue: messages buffered before producers are told to drop
    """

    def __init__(self, path: Union[str, Path], *, flush_interval_s: float = 0.5,
                 max_queue: int = 100_000) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f'record path {str(self.path)!r} already exists; '
                                 'refusing to overwrite it (choose a new path)')
        if not self.path.parent.is_dir():
            raise RecordingError(f'record path {str(self.path)!r}: parent directory '
                                 'does not exist')
        context = multiprocessing.get_context('spawn')
        self._queue = context.Queue(maxsize=max_queue)
        receive, send = context.Pipe(duplex=False)
        self._results = receive
        self._process = context.Process(
            target=_writer_main, name='rattle_sim_recorder', daemon=False,
            args=(str(self.path), self._queue, send, float(flush_interval_s), os.getpid()))
        self._process.start()
        send.close()
        if not self._results.poll(START_TIMEOUT_S):
            self._process.kill()
            raise RecordingError(f'the bag writer for {str(self.path)!r} did not start')
        status, detail = self._results.recv()
        if status != 'ready':
            self._process.join()
            raise RecordingError(detail)
        self.queued = 0
        self.written = 0
        self.dropped = 0
        self.error: Union[str, None] = None
        self._closed = False
        self._pending = []
        self._lock = threading.Lock()

    def write(self, topic: str, msgtype: str, timestamp_ns: int, payload) -> None:
        """Queue one message (thread-safe); batches go to the writer :data:`BATCH_SIZE` at once.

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
            self._pending.append((topic, msgtype, int(timestamp_ns), payload))
            if len(self._pending) >= BATCH_SIZE:
                self._hand_over()

    def flush(self) -> None:
        """Hand what is pending to the writer now."""
        with self._lock:
            self._hand_over()

    def _hand_over(self) -> None:
        if not self._pending:
            return
        batch, self._pending = self._pending, []
        try:
            self._queue.put_nowait(batch)
            self.queued += len(batch)
        except queue.Full:
            self.dropped += len(batch)

    def write_state(self, timestamp_ns: int, rows: np.ndarray, columns: list) -> None:
        """Queue a batch of integrator samples on :data:`STATE_TOPIC`."""
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        self.write(STATE_TOPIC, STATE_TYPE, timestamp_ns,
                   (rows.tobytes(), rows.shape, list(columns)))

    def close(self) -> None:
        """Write what is queued, then finalise the bag (MCAP summary and metadata.yaml)."""
        with self._lock:
            if self._closed:
                return
            self._hand_over()
            self._closed = True
        self._queue.put(_STOP)
        if self._results.poll(CLOSE_TIMEOUT_S):
            status, detail = self._results.recv()
            if status == 'done':
                self.written, self.error = detail
        else:
            self.error = 'the bag writer did not finish in time'
        self._process.join(timeout=10.0)
        self._queue.close()
        self._queue.join_thread()
