"""Recording rosbag2 bags (metadata version 9, MCAP storage) through rosbags.

:class:`BagRecorder` writes on its own thread: producers hand it a topic, a
type, a timestamp and either CDR bytes or a callable that serializes later,
so serialization and disk writes stay off the integration thread.  Every
``flush_interval_s`` the pending MCAP chunk is closed and flushed, so that a
bag whose writer is killed (no ``metadata.yaml``, no MCAP summary) still
holds everything up to the last flush; :mod:`rattle_sim.bag_reader` reads
such bags.  An existing path is never overwritten.
"""

from pathlib import Path
import queue
import threading
import time
from typing import Callable, Union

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

_STOP = object()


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


class BagRecorder:
    """A rosbag2 (v9, MCAP) writer running on its own thread.

    :param path: bag directory to create; must not exist
    :param flush_interval_s: how often pending data is forced to disk [s]
    :param max_queue: messages buffered before producers are told to drop
    """

    def __init__(self, path: Union[str, Path], *, flush_interval_s: float = 0.5,
                 max_queue: int = 200_000) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f'record path {str(self.path)!r} already exists; '
                                 'refusing to overwrite it (choose a new path)')
        if not self.path.parent.is_dir():
            raise RecordingError(f'record path {str(self.path)!r}: parent directory '
                                 'does not exist')
        self.store = typestore()
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except Exception as exc:  # rosbags raises its own error types
            raise RecordingError(f'cannot open bag {str(self.path)!r}: {exc}') from None
        self._connections = {}
        self._queue = queue.Queue(maxsize=max_queue)
        self.flush_interval_s = float(flush_interval_s)
        self.written = 0
        self.dropped = 0
        self.error: Union[str, None] = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name='rattle_sim_recorder', daemon=True)
        self._thread.start()

    def write(self, topic: str, msgtype: str, timestamp_ns: int,
              payload: Union[bytes, Callable[[], bytes]]) -> bool:
        """Queue one message; return False if it had to be dropped.

        :param topic: topic name
        :param msgtype: ROS type, e.g. ``std_msgs/msg/Float64``
        :param timestamp_ns: log time [ns]
        :param payload: CDR bytes, or a callable returning them (run on the writer thread)
        """
        if self._closed:
            return False
        try:
            self._queue.put_nowait((topic, msgtype, int(timestamp_ns), payload))
        except queue.Full:
            self.dropped += 1
            return False
        return True

    def write_state(self, timestamp_ns: int, rows: np.ndarray, columns: list) -> bool:
        """Queue a batch of integrator samples on :data:`STATE_TOPIC` (``rows`` is kept)."""
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        return self.write(STATE_TOPIC, STATE_TYPE, timestamp_ns,
                          lambda: state_batch_cdr(self.store, rows, columns))

    def _connection(self, topic: str, msgtype: str):
        key = (topic, msgtype)
        if key not in self._connections:
            self._connections[key] = self._writer.add_connection(topic, msgtype,
                                                                 typestore=self.store)
        return self._connections[key]

    def _flush(self) -> None:
        # rosbags' MCAP storage buffers messages in a pending chunk of up to 1 MiB; closing
        # it and flushing the file puts everything so far on disk, readable after a crash.
        storage = getattr(self._writer, 'storage', None)
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and chunk.bio.tell():
            storage.close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()

    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=self.flush_interval_s)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if item is not None and self.error is None:
                topic, msgtype, stamp, payload = item
                try:
                    data = payload() if callable(payload) else payload
                    self._writer.write(self._connection(topic, msgtype), stamp, data)
                    self.written += 1
                except Exception as exc:  # keep the bag consistent; report once
                    self.error = f'{topic}: {exc}'
            if time.monotonic() - last_flush >= self.flush_interval_s and self.error is None:
                self._flush()
                last_flush = time.monotonic()

    def close(self) -> None:
        """Write what is queued, then finalize the bag (MCAP summary and metadata.yaml)."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        self._writer.close()
