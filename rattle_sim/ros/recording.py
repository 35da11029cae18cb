"""Recording rosbag2 bags (metadata version 9, MCAP storage) through rosbags.

:class:`BagRecorder` hands messages to a writer *process*
(``python -m rattle_sim.ros.recording``), so that writing to disk never competes
with the integration thread for the interpreter lock.  Producers pass a
topic, a type, a timestamp and CDR bytes (or a batch of integrator samples,
serialized in the writer).

Safety:

* an existing path is never overwritten;
* every ``flush_interval_s`` the writer closes the pending MCAP chunk and
  flushes the file, so that a bag whose writer is killed (no
  ``metadata.yaml``, no MCAP summary) still holds everything up to the last
  flush; :mod:`rattle_sim.ros.bag_reader` reads such bags;
* if the recording process dies without closing the recorder (SIGKILL, a
  crash), the writer's input ends and it finalises the bag itself.
"""

from pathlib import Path
import pickle
import queue
import subprocess
import sys
import threading
import time
from typing import Union

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from rattle_sim.errors import RecordingError

#: Metadata version written (rosbag2 on Jazzy reads 9).
BAG_VERSION = 9

#: Topic of the high-rate integrator output.
STATE_TOPIC = '/driveline/state'

#: Message type of the high-rate integrator output.
STATE_TYPE = 'std_msgs/msg/Float64MultiArray'

#: Messages handed to the writer process in one queue item.
BATCH_SIZE = 64

#: Seconds to wait for the writer process to finish the bag.
CLOSE_TIMEOUT_S = 120.0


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


def _read_batches(stream, inbox: queue.Queue) -> None:
    """Unpickle batches from ``stream`` into ``inbox``; end with None at EOF or breakage."""
    try:
        while True:
            inbox.put(pickle.load(stream))
    except (EOFError, pickle.UnpicklingError, OSError, ValueError):
        pass  # the recording process closed the pipe, or died mid-message
    inbox.put(None)


def write_bag(path: str, flush_interval_s: float, stream, report) -> int:
    """Write the batches arriving on ``stream`` into a new bag; return an exit code.

    This is the writer process's main loop (``python -m rattle_sim.ros.recording``).
    It finalises the bag when the stream ends, whether the recorder closed it
    or the recording process died.

    :param path: bag directory to create
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param stream: binary stream of pickled batches of (topic, type, stamp, payload)
    :param report: binary stream for the ('error', message) or ('done', (written, error))
    """
    store = typestore()
    writer = Writer(Path(path), version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
    try:
        writer.open()
    except Exception as exc:  # rosbags raises its own error types
        pickle.dump(('error', f'cannot open bag {path!r}: {exc}'), report)
        report.flush()
        return 1
    inbox = queue.Queue()
    threading.Thread(target=_read_batches, args=(stream, inbox), daemon=True).start()
    connections = {}
    written = 0
    error = None
    last_flush = time.monotonic()
    while True:
        try:
            batch = inbox.get(timeout=flush_interval_s)
        except queue.Empty:
            batch = ()
        if batch is None:
            break
        for topic, msgtype, stamp, payload in batch:
            if error is not None:
                break
            try:
                if isinstance(payload, tuple):  # (rows bytes, shape, columns): a state batch
                    raw, shape, columns = payload
                    payload = state_batch_cdr(store, np.frombuffer(raw).reshape(shape), columns)
                key = (topic, msgtype)
                if key not in connections:
                    connections[key] = writer.add_connection(topic, msgtype, typestore=store)
                writer.write(connections[key], stamp, payload)
                written += 1
            except Exception as exc:  # keep the bag consistent; report once
                error = f'{topic}: {exc}'
        if time.monotonic() - last_flush >= flush_interval_s:
            if error is None:
                _flush(writer)
            last_flush = time.monotonic()
    writer.close()
    try:
        pickle.dump(('done', (written, error)), report)
        report.flush()
    except (BrokenPipeError, OSError):
        pass
    return 0


class BagRecorder:
    """A rosbag2 (v9, MCAP) writer running in its own process.

    Messages are collected in batches of :data:`BATCH_SIZE`; a feeder thread
    pickles each batch into the writer process's standard input.

    :param path: bag directory to create; must not exist
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param max_batches: batches buffered before producers are told to drop
    """

    def __init__(self, path: Union[str, Path], *, flush_interval_s: float = 0.5,
                 max_batches: int = 2000) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f'record path {str(self.path)!r} already exists; '
                                 'refusing to overwrite it (choose a new path)')
        if not self.path.parent.is_dir():
            raise RecordingError(f'record path {str(self.path)!r}: parent directory '
                                 'does not exist')
        self._process = subprocess.Popen(
            [sys.executable, '-m', 'rattle_sim.ros.recording', str(self.path),
             str(float(flush_interval_s))], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._batches = queue.Queue(maxsize=max_batches)
        self._feeder = threading.Thread(target=self._feed, name='rattle_sim_recorder_feed',
                                        daemon=True)
        self._feeder.start()
        self.queued = 0
        self.written = 0
        self.dropped = 0
        self.error: Union[str, None] = None
        self._closed = False
        self._pending = []
        self._lock = threading.Lock()

    def _feed(self) -> None:
        stream = self._process.stdin
        while True:
            batch = self._batches.get()
            if batch is None:
                break
            try:
                pickle.dump(batch, stream, protocol=pickle.HIGHEST_PROTOCOL)
                stream.flush()
            except (BrokenPipeError, OSError) as exc:
                self.error = f'the bag writer stopped: {exc}'
                break
        try:
            stream.close()
        except OSError:
            pass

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

    def write_state(self, timestamp_ns: int, rows: np.ndarray, columns: list) -> None:
        """Queue a batch of integrator samples on :data:`STATE_TOPIC`."""
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        self.write(STATE_TOPIC, STATE_TYPE, timestamp_ns,
                   (rows.tobytes(), rows.shape, list(columns)))

    def flush(self) -> None:
        """Hand what is pending to the writer now."""
        with self._lock:
            self._hand_over()

    def _hand_over(self) -> None:
        if not self._pending:
            return
        batch, self._pending = self._pending, []
        try:
            self._batches.put_nowait(batch)
            self.queued += len(batch)
        except queue.Full:
            self.dropped += len(batch)

    def close(self) -> None:
        """Write what is queued, then finalise the bag (MCAP summary and metadata.yaml)."""
        with self._lock:
            if self._closed:
                return
            self._hand_over()
            self._closed = True
        self._batches.put(None)
        self._feeder.join()
        try:
            status, detail = pickle.load(self._process.stdout)
        except (EOFError, pickle.UnpicklingError, OSError):
            status, detail = 'error', 'the bag writer ended without a report'
        self._process.wait(timeout=CLOSE_TIMEOUT_S)
        if status == 'done':
            self.written, error = detail
            self.error = self.error or error
        else:
            self.error = detail


def _main(argv: list) -> int:
    """Entry point of the writer process: ``python -m rattle_sim.ros.recording PATH FLUSH_S``."""
    return write_bag(argv[0], float(argv[1]), sys.stdin.buffer, sys.stdout.buffer)


if __name__ == '__main__':
    sys.exit(_main(sys.argv[1:]))
