"""``rattle-replay``: republish a recorded bag with its original timing.

Messages are published as recorded (raw CDR) on their topics, paced by
their log times scaled by ``--rate``; ``/clock`` carries the recorded time,
so a subscriber with ``use_sim_time`` sees what the node published.  Topics
other than ``/clock`` and ``/diagnostics`` are republished under relative
names (see :func:`rattle_sim.ros.topics.replay_name`), so that
``--ros-args -r __ns:=/car1`` moves them.  The publishers keep every message
until each reliable subscriber has it (keep-all history), so a subscriber
that keeps up receives everything.
"""

import argparse
import sys
import time
from typing import Sequence, Union

from rattle_sim.errors import BagError
from rattle_sim.ros.bag_reader import iter_messages
from rattle_sim.ros.topics import message_class

#: Depth of the replay publishers' queues.
QUEUE_DEPTH = 1000


def load(bag: str, topics: Union[Sequence[str], None]) -> list:
    """Return the bag's messages (optionally only ``topics``), sorted by log time."""
    messages = list(iter_messages(bag, topics=topics))
    messages.sort(key=lambda m: m.log_time_ns)
    return messages


def make_publishers(node, messages: list, *, clock_from_log: bool = True) -> dict:
    """Create one publisher per recorded topic (plus ``/clock`` if the bag has none).

    :param node: an rclpy node that will own the publishers
    :param messages: the bag messages to be replayed
    :param clock_from_log: add a ``/clock`` publisher fed from log times if needed
    :return: ``{topic: publisher}``
    """
    from rosgraph_msgs.msg import Clock

    from rattle_sim.ros.messages import qos_profile
    from rattle_sim.ros.topics import DESCRIPTION, Qos, replay_name

    every = qos_profile(Qos(QUEUE_DEPTH), keep_all=True)
    publishers = {}
    for m in messages:
        if m.topic not in publishers:
            qos = qos_profile(DESCRIPTION.qos) if m.topic == DESCRIPTION.recorded_name else every
            publishers[m.topic] = node.create_publisher(message_class(m.msgtype),
                                                        replay_name(m.topic), qos)
    if clock_from_log and '/clock' not in publishers:
        publishers[None] = node.create_publisher(Clock, '/clock', every)
    return publishers


def replay(publishers: dict, messages: list, *, rate: float = 1.0, loop: bool = False,
           should_stop=lambda: False) -> int:
    """Publish ``messages`` with their recorded timing; return how many were published.

    :param publishers: from :func:`make_publishers`; key None is a synthetic ``/clock``
    :param messages: bag messages sorted by log time
    :param rate: playback speed factor (2 plays twice as fast)
    :param loop: start over at the end, until ``should_stop()``
    :param should_stop: callable polled between messages
    """
    from rosgraph_msgs.msg import Clock

    from rattle_sim.ros.messages import to_time

    clock = publishers.get(None)
    count = 0
    if not messages:
        return 0
    while True:
        start_wall = time.monotonic()
        t0 = messages[0].log_time_ns
        last_clock = None
        for m in messages:
            if should_stop():
                return count
            due = start_wall + (m.log_time_ns - t0) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if clock is not None and m.log_time_ns != last_clock:
                clock.publish(Clock(clock=to_time(m.log_time_ns * 1e-9)))
                last_clock = m.log_time_ns
            publishers[m.topic].publish(m.data)
            count += 1
        if not loop:
            return count


def main(argv: Union[Sequence[str], None] = None) -> int:
    """Run ``rattle-replay``; return the exit code."""
    parser = argparse.ArgumentParser(
        prog='rattle-replay',
        description='Republish the topics of a rattle_sim bag with their original timing '
                    '(scaled by --rate), with /clock from the recorded time.')
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (default: 1)')
    parser.add_argument('--loop', action='store_true', help='play again from the start')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='replay only these topics (default: all)')
    parser.add_argument('--delay', type=float, default=1.0, metavar='S',
                        help='seconds to wait after creating the publishers, for discovery '
                             '(default: 1)')
    args, ros_args = parser.parse_known_args(argv)
    if not args.rate > 0.0:
        parser.error('--rate must be positive')
    try:
        messages = load(args.bag, args.topics)
    except BagError as exc:
        print(f'rattle-replay: error: {exc}', file=sys.stderr)
        return 2
    if not messages:
        print('rattle-replay: error: no messages to replay', file=sys.stderr)
        return 2

    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=[sys.argv[0]] + ros_args)
    node = rclpy.create_node('rattle_replay')
    count = 0
    try:
        span = (messages[-1].log_time_ns - messages[0].log_time_ns) * 1e-9
        node.get_logger().info(f'replaying {len(messages)} messages ({span:.3f} s) from '
                               f'{args.bag} at rate {args.rate:g}')
        publishers = make_publishers(node, messages)
        time.sleep(max(args.delay, 0.0))  # let subscribers discover the publishers
        count = replay(publishers, messages, rate=args.rate, loop=args.loop,
                       should_stop=lambda: not rclpy.ok())
        node.get_logger().info(f'published {count} messages')
        time.sleep(0.2)  # let the last messages leave
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
