"""Reading rosbag2 MCAP bags, including bags whose writer never closed them.

The MCAP file is read record by record with the ``mcap`` library's
non-seeking reader, so neither ``metadata.yaml`` nor the MCAP summary is
needed: a bag left behind by a crash reads up to its last complete record.
Messages are decoded with the rosbags type store.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Union

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
import numpy as np
import yaml

from rattle_sim.errors import BagError
from rattle_sim.ros.recording import STATE_TOPIC, typestore


@dataclass(frozen=True)
class BagMessage:
    """One raw message of a bag.

    :param topic: topic name
    :param msgtype: ROS type, e.g. ``sensor_msgs/msg/JointState``
    :param log_time_ns: log time [ns]
    :param data: CDR bytes
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


def mcap_files(path: Union[str, Path]) -> list:
    """Return the MCAP files of a bag directory (or the file itself), in order."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f'{str(path)!r}: no such bag (directory or .mcap file)')
    meta = path / 'metadata.yaml'
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
            files = [path / f for f in info.get('relative_file_paths', [])]
            if files and all(f.is_file() for f in files):
                return files
        except (yaml.YAMLError, KeyError, TypeError):
            pass  # fall back to the files on disk
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagError(f'{str(path)!r}: no .mcap file in the bag directory')
    return files


def is_finalized(path: Union[str, Path]) -> bool:
    """Return True if the bag has its ``metadata.yaml`` (it was closed properly)."""
    return (Path(path) / 'metadata.yaml').is_file()


def iter_messages(path: Union[str, Path], topics=None) -> Iterator[BagMessage]:
    """Yield the bag's messages in file order, tolerating a truncated last record.

    :param path: bag directory or MCAP file
    :param topics: optional collection of topic names to keep
    """
    wanted = None if topics is None else set(topics)
    for file in mcap_files(path):
        with open(file, 'rb') as stream:
            reader = NonSeekingReader(stream)
            try:
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    if wanted is not None and channel.topic not in wanted:
                        continue
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     message.log_time, bytes(message.data))
            except (McapError, EOFError, ValueError, OSError):
                # An unfinished bag ends in a partial record; everything before it is kept.
                continue


def read_topic_counts(path: Union[str, Path]) -> dict:
    """Return ``{topic: message count}`` of a bag."""
    counts = {}
    for m in iter_messages(path):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    return counts


def decode(message: BagMessage, store=None):
    """Decode one message into a rosbags dataclass."""
    store = store or typestore()
    return store.deserialize_cdr(message.data, message.msgtype)


def read_state(path: Union[str, Path]) -> tuple:
    """Return ``(rows, columns)`` of the high-rate state topic, rows sorted by time.

    :raises BagError: if the bag holds no state samples
    """
    store = typestore()
    batches = []
    columns = None
    for m in iter_messages(path, topics=[STATE_TOPIC]):
        msg = decode(m, store)
        dims = msg.layout.dim
        width = int(dims[1].size)
        columns = dims[1].label.split(',')
        batches.append(np.asarray(msg.data, dtype=float).reshape(-1, width))
    if not batches:
        raise BagError(f'{str(path)!r}: no {STATE_TOPIC} samples in the bag')
    rows = np.concatenate(batches)
    rows = rows[np.argsort(rows[:, 0], kind='stable')]
    return rows, columns
