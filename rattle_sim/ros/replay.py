"""Republishing a recorded bag with its original timing, streamed (``rattle-replay``).

Messages are published as recorded (raw CDR) on their topics, paced by
their log times scaled by ``--rate``; ``/clock`` carries the recorded time,
so a subscriber with ``use_sim_time`` sees what the node published.  Topics
other than ``/clock`` and ``/diagnostics`` are republished under relative
names (see :func:`rattle_sim.ros.topics.replay_name`), so that
``--ros-args -r __ns:=/car1`` moves them.  The publishers keep every message
until each reliable subscriber has it (keep-all history), so a subscriber
that has discovered them receives everything from then on; the description
is published latched (transient local), as the node offers it.

The bag is read twice, message by message, never held in memory: a first
pass finds its topics, what it covers and whether it is complete (see
:class:`rattle_sim.ros.bag_reader.BagStatus`); the second publishes.  The
second puts the messages in log-time order within :data:`REORDER_WINDOW_NS`
(the node records a few messages, such as ``/diagnostics``, a little after
later ones), so memory stays at that window's messages whatever the bag's
length.

A bag that is not finalised (cut, killed, a full disk) is replayed up to its
last complete record, and a finalised one whose node died or whose recording
failed is replayed as it is: the tool says so, with how much simulated time
that covers, and exits with :data:`rattle_sim.errors.EXIT_TRUNCATED`.
"""

import heapq
import itertools
import time
from typing import Iterable, Iterator, Sequence, Union

from rattle_sim.ros.bag_reader import BagMessage, BagStatus
from rattle_sim.ros.topics import message_class

__all__ = ['coverage', 'in_time_order', 'make_publishers', 'RATE_RANGE', 'replay',
           'REORDER_WINDOW_NS', 'selected_topics']

#: Depth of the replay publishers' queues.
QUEUE_DEPTH = 1000

#: Accepted playback speed factors.
RATE_RANGE = (1e-3, 1e3)

#: Span of log time within which messages recorded out of order are put back in order [ns].
REORDER_WINDOW_NS = 1_000_000_000


def selected_topics(status: BagStatus, topics: Union[Sequence[str], None]) -> dict:
    """Return ``{topic: message type}`` of the bag's topics to replay (all, or ``topics``)."""
    wanted = None if topics is None else set(topics)
    return {t: msgtype for t, msgtype in status.types.items() if wanted is None or t in wanted}


def coverage(status: BagStatus, topics: dict) -> str:
    """Return one line on what is replayed: the messages, their span, and the bag's state.

    :param status: a complete pass's status
    :param topics: the topics to replay (:func:`selected_topics`)
    """
    count = sum(status.counts.get(t, 0) for t in topics)
    if not count:
        return f'no messages ({status.describe()})'
    first = min(status.starts[t] for t in topics) * 1e-9
    last = max(status.ends[t] for t in topics) * 1e-9
    line = f'{count} messages, {first:.3f}-{last:.3f} s of recorded time'
    if not status.finalized:
        line += f' (the bag is {status.describe()}; replaying up to its last complete record)'
    elif not status.complete:
        line += f' (the bag is {status.describe()})'
    return line


def in_time_order(messages: Iterable[BagMessage],
                  window_ns: int = REORDER_WINDOW_NS) -> Iterator[BagMessage]:
    """Yield ``messages`` sorted by log time within ``window_ns``, holding only that window.

    A message is released once one more than ``window_ns`` later has been read; one that
    comes later than that after its successors is yielded as soon as it is read.
    """
    heap, order, newest = [], itertools.count(), None
    for m in messages:
        newest = m.log_time_ns if newest is None else max(newest, m.log_time_ns)
        heapq.heappush(heap, (m.log_time_ns, next(order), m))
        while heap[0][0] < newest - window_ns:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def make_publishers(node, topics: dict, *, clock_from_log: bool = True) -> dict:
    """Create one publisher per recorded topic (plus ``/clock`` if the bag has none).

    :param node: an rclpy node that will own the publishers
    :param topics: ``{recorded topic: message type}`` to be replayed
    :param clock_from_log: add a ``/clock`` publisher fed from log times if needed
    :return: ``{topic: publisher}``
    """
    from rosgraph_msgs.msg import Clock

    from rattle_sim.ros.messages import qos_profile
    from rattle_sim.ros.topics import DESCRIPTION, Qos, replay_name

    every = qos_profile(Qos(QUEUE_DEPTH), keep_all=True)
    publishers = {}
    for topic, msgtype in topics.items():
        qos = qos_profile(DESCRIPTION.qos) if topic == DESCRIPTION.recorded_name else every
        publishers[topic] = node.create_publisher(message_class(msgtype), replay_name(topic), qos)
    if clock_from_log and '/clock' not in publishers:
        publishers[None] = node.create_publisher(Clock, '/clock', every)
    return publishers


def replay(publishers: dict, passes, *, rate: float = 1.0, loop: bool = False,
           should_stop=lambda: False) -> int:
    """Publish the messages of each pass with their recorded timing; return how many.

    :param publishers: from :func:`make_publishers`; key None is a synthetic ``/clock``
    :param passes: called with no argument, returns the messages of one pass over the bag,
        in log-time order (:func:`in_time_order`)
    :param rate: playback speed factor (2 plays twice as fast)
    :param loop: start over at the end, until ``should_stop()``
    :param should_stop: callable polled between messages
    """
    from rosgraph_msgs.msg import Clock

    from rattle_sim.ros.messages import to_time

    clock = publishers.get(None)
    count = 0
    while True:
        start_wall, t0, last_clock, published = None, None, None, count
        for m in passes():
            if should_stop():
                return count
            if t0 is None:
                start_wall, t0 = time.monotonic(), m.log_time_ns
            delay = start_wall + (m.log_time_ns - t0) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if clock is not None and m.log_time_ns != last_clock:
                clock.publish(Clock(clock=to_time(m.log_time_ns * 1e-9)))
                last_clock = m.log_time_ns
            publishers[m.topic].publish(m.data)
            count += 1
        if not loop or count == published:
            return count
