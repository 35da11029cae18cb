"""Reading rosbag2 MCAP bags in one streaming pass, and telling whether they are complete.

The MCAP files are read record by record with the ``mcap`` library's
:class:`~mcap.stream_reader.StreamReader` (zstd and lz4 chunks included), so
neither ``metadata.yaml`` nor the MCAP summary is needed to read a bag: one
left behind by a crash, a full disk or a cut copy reads up to its last
complete record.  Memory stays at one chunk (about 1 MiB) whatever the bag's
length.

While reading, :class:`BagReader` counts the messages of every topic and
compares them with what the bag claims.  A bag is *finalised* only when
every file ends in its MCAP footer, every MCAP summary's statistics equal
the messages read, and ``metadata.yaml`` lists the same files and counts.
It is *truncated* when a file ends before its footer (in a partial record,
or cut cleanly after its last complete one), has no summary, or claims more
messages than it holds.  ``metadata.yaml`` also says how the recording
session ended (:mod:`rattle_sim.ros.session_end`): a bag is *complete* when
it is finalised and its session neither failed to record nor ended in the
node's death.
"""

from dataclasses import dataclass, field
from pathlib import Path
import struct
from typing import Iterator, Union

from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Message, Schema, Statistics
from mcap.stream_reader import StreamReader
import numpy as np
import yaml

from rattle_sim.errors import BagError
from rattle_sim.ros.session_end import SessionEnd
from rattle_sim.ros.state_recorder import decode_state, INPUT_COLUMNS, STATE_TOPIC
from rattle_sim.ros.state_recorder import StateBatch, typestore

__all__ = ['BagMessage', 'BagReader', 'BagStatus', 'decode', 'is_finalized', 'iter_messages',
           'iter_state', 'mcap_files', 'read_state', 'read_topic_counts']

#: The MCAP magic that opens (and closes) every file.
MCAP_MAGIC = b'\x89MCAP0\r\n'

#: What a damaged or cut MCAP file raises while it is read.
_READ_ERRORS = (McapError, struct.error, EOFError, ValueError, OSError, RuntimeError,
                UnicodeDecodeError, MemoryError)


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


@dataclass
class BagStatus:
    """What a complete read of a bag found.

    :param path: the bag
    :param finalized: footer, MCAP summary and ``metadata.yaml`` all agree with the data
    :param truncated: the data stops short (partial record, no summary, counts short)
    :param problems: one line per disagreement, empty when finalised
    :param counts: ``{topic: messages read}``
    :param types: ``{topic: message type}`` of the topics read
    :param starts: ``{topic: earliest log time read [ns]}``
    :param ends: ``{topic: latest log time read [ns]}``
    :param start_ns: earliest log time read [ns], or None
    :param end_ns: latest log time read [ns], or None
    :param session: how the recording session ended, as ``metadata.yaml`` records it
    """

    path: str
    finalized: bool = False
    truncated: bool = False
    problems: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    types: dict = field(default_factory=dict)
    starts: dict = field(default_factory=dict)
    ends: dict = field(default_factory=dict)
    start_ns: Union[int, None] = None
    end_ns: Union[int, None] = None
    session: SessionEnd = field(default_factory=SessionEnd)

    @property
    def complete(self) -> bool:
        """Return True if the bag is finalised and its session ended neither failed nor dead."""
        return self.finalized and self.session.complete

    @property
    def samples_end_s(self) -> Union[float, None]:
        """Return where the recorded samples end [s]: the state topic's last, else any topic's."""
        end = self.ends.get(STATE_TOPIC, self.end_ns)
        return None if end is None else end * 1e-9

    def describe(self) -> str:
        """Return one line: finalised or what is wrong, and how the session ended."""
        if self.finalized:
            return 'finalized; ' + self.session.describe(self.samples_end_s)
        line = ('TRUNCATED' if self.truncated else 'NOT finalized') + ': ' + \
            '; '.join(self.problems)
        return line + ('; ' + self.session.describe(self.samples_end_s)
                       if self.session.how else '')


def mcap_files(path: Union[str, Path]) -> list:
    """Return the MCAP files of a bag directory (or the file itself), in order.

    :raises BagError: if there is no such bag or no MCAP file in it
    """
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f'{str(path)!r}: no such bag (directory or .mcap file)')
    info = _metadata(path)
    if isinstance(info, dict):
        files = [path / f for f in info.get('relative_file_paths') or []]
        if files and all(f.is_file() for f in files):
            return files
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise BagError(f'{str(path)!r}: no .mcap file in the bag directory')
    return files


def _metadata(path: Path) -> Union[dict, str, None]:
    """Return ``metadata.yaml``'s bag information, None if absent, or why it is unreadable."""
    meta = path / 'metadata.yaml'
    if not meta.is_file():
        return None
    try:
        info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        return f'metadata.yaml is unreadable ({type(exc).__name__})'
    return info if isinstance(info, dict) else 'metadata.yaml holds no bag information'


def _check_magic(file: Path) -> None:
    try:
        size = file.stat().st_size
        with open(file, 'rb') as stream:
            head = stream.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagError(f'{str(file)!r}: cannot read: {exc.strerror or exc}') from None
    if head != MCAP_MAGIC:
        what = f'too short to be MCAP ({size} bytes)' if size < len(MCAP_MAGIC) \
            else 'not an MCAP file (no MCAP magic)'
        raise BagError(f'{str(file)!r}: {what}')


class BagReader:
    """One bag, read message by message; its :class:`BagStatus` comes with a complete pass.

    :param path: bag directory or MCAP file
    :raises BagError: if the bag is missing or a file is not MCAP
    """

    def __init__(self, path: Union[str, Path]) -> None:
        self.path = Path(path)
        self.files = mcap_files(self.path)
        for file in self.files:
            _check_magic(file)
        self._status = None

    def messages(self, topics=None) -> Iterator[BagMessage]:
        """Yield the bag's messages in file order, up to the last complete record.

        A pass that runs to its end also sets :meth:`status`.

        :param topics: optional collection of topic names to keep (all are counted)
        """
        wanted = None if topics is None else set(topics)
        status = BagStatus(str(self.path))
        for file in self.files:
            yield from self._file_messages(file, wanted, status)
        self._judge(status)
        self._status = status

    def status(self) -> BagStatus:
        """Return what a complete pass found (making one if none has been made yet)."""
        if self._status is None:
            for _ in self.messages(topics=()):
                pass
        return self._status

    def _file_messages(self, file: Path, wanted, status: BagStatus) -> Iterator[BagMessage]:
        schemas, channels, counts = {}, {}, {}
        summary = None
        ended = False
        with open(file, 'rb') as stream:
            size = file.stat().st_size
            records = StreamReader(stream).records
            good_end = 0  # the end of the last complete record read
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except _READ_ERRORS as exc:
                    status.truncated = True
                    if good_end < size:
                        status.problems.append(
                            f'{file.name} ends in a partial record at byte {good_end} of {size} '
                            f'({type(exc).__name__})')
                    else:
                        status.problems.append(f'{file.name} stops cleanly after its last '
                                               f'complete record, at byte {good_end}')
                    break
                good_end = stream.tell()
                if isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        continue
                    topic = channel.topic
                    counts[topic] = counts.get(topic, 0) + 1
                    t = record.log_time
                    if t > status.ends.get(topic, -1):
                        status.ends[topic] = t
                    if t < status.starts.get(topic, t + 1):
                        status.starts[topic] = t
                    status.start_ns = t if status.start_ns is None else min(status.start_ns, t)
                    status.end_ns = t if status.end_ns is None else max(status.end_ns, t)
                    if topic not in status.types:
                        schema = schemas.get(channel.schema_id)
                        status.types[topic] = schema.name if schema else ''
                    if wanted is None or topic in wanted:
                        yield BagMessage(topic, status.types[topic], record.log_time,
                                         bytes(record.data))
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Statistics):
                    summary = record
                elif isinstance(record, DataEnd):
                    ended = True
                elif isinstance(record, Footer):
                    ended = True
        for topic, n in counts.items():
            status.counts[topic] = status.counts.get(topic, 0) + n
        if summary is None:
            status.truncated = True
            status.problems.append(f'{file.name} has no {"" if ended else "end of data and no "}'
                                   'MCAP summary (its writer never finished it)')
            return
        claimed = {}
        for cid, n in summary.channel_message_counts.items():
            topic = channels[cid].topic if cid in channels else f'channel {cid}'
            claimed[topic] = claimed.get(topic, 0) + n
        if claimed != counts or summary.message_count != sum(counts.values()):
            short = any(n > counts.get(t, 0) for t, n in claimed.items())
            status.truncated |= short
            status.problems.append(f'{file.name}: its MCAP summary claims '
                                   f'{summary.message_count} messages, the data holds '
                                   f'{sum(counts.values())}')

    def _judge(self, status: BagStatus) -> None:
        info = _metadata(self.path) if self.path.is_dir() else None
        if info is None:
            status.problems.append('no metadata.yaml')
        elif isinstance(info, str):
            status.problems.append(info)
        else:
            status.session = SessionEnd.from_custom_data(info.get('custom_data'))
            claimed = {}
            for entry in info.get('topics_with_message_count') or []:
                try:
                    claimed[entry['topic_metadata']['name']] = int(entry['message_count'])
                except (KeyError, TypeError, ValueError):
                    status.problems.append('metadata.yaml has a malformed topic entry')
            total = sum(status.counts.values())
            names = sorted(info.get('relative_file_paths') or [])
            if names != sorted(f.name for f in self.files):
                status.problems.append(f'metadata.yaml lists the files {names}')
            if claimed != status.counts or info.get('message_count') != total:
                status.truncated |= any(n > status.counts.get(t, 0) for t, n in claimed.items())
                status.problems.append(f'metadata.yaml claims {info.get("message_count")} '
                                       f'messages, the data holds {total}')
        status.finalized = not status.problems


def iter_messages(path: Union[str, Path], topics=None) -> Iterator[BagMessage]:
    """Yield the bag's messages in file order, tolerating a truncated end.

    :param path: bag directory or MCAP file
    :param topics: optional collection of topic names to keep
    """
    return BagReader(path).messages(topics)


def is_finalized(path: Union[str, Path]) -> bool:
    """Return True if the bag is finalised: footer, summary and metadata agree with the data."""
    return BagReader(path).status().finalized


def read_topic_counts(path: Union[str, Path]) -> dict:
    """Return ``{topic: message count}`` of the messages a bag holds."""
    return BagReader(path).status().counts


def decode(message: BagMessage, store=None):
    """Decode one message into a rosbags dataclass."""
    store = store or typestore()
    return store.deserialize_cdr(message.data, message.msgtype)


def iter_state(reader: BagReader) -> Iterator[StateBatch]:
    """Yield the state batches of a bag in file order (either recording profile).

    :raises BagError: on a state message that is not a state batch
    """
    store = typestore()
    for m in reader.messages(topics=[STATE_TOPIC]):
        try:
            yield decode_state(decode(m, store))
        except (ValueError, KeyError, AssertionError, struct.error) as exc:
            msg = f'{str(reader.path)!r}: a {STATE_TOPIC} message at ' \
                  f'{m.log_time_ns * 1e-9:.6f} s is not a state batch: {exc}'
            raise BagError(msg) from None


def read_state(path: Union[str, Path]) -> tuple:
    """Return ``(rows, columns)`` of the state topic, in memory (small bags), sorted by time.

    The columns are ``t``, the recorded ``<coupling>.<quantity>`` columns, then
    :data:`~rattle_sim.ros.state_recorder.INPUT_COLUMNS`.

    :raises BagError: if the bag holds no state samples
    """
    blocks, columns = [], None
    for batch in iter_state(BagReader(path)):
        columns = ['t', *batch.columns, *INPUT_COLUMNS]
        blocks.append(np.column_stack([batch.t, batch.data, batch.throttle, batch.engine_rpm,
                                       batch.firing_hz]))
    if not blocks:
        raise BagError(f'{str(path)!r}: no {STATE_TOPIC} samples in the bag')
    rows = np.concatenate(blocks)
    return rows[np.argsort(rows[:, 0], kind='stable')], columns
