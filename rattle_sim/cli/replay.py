"""``rattle-replay``: a recorded bag republished with its timing.

See :mod:`rattle_sim.ros.replay` for how it streams and orders the messages.
"""

import sys
import time
from typing import Sequence, Union

from rattle_sim.cli.args import bounded_float, OneLineParser
from rattle_sim.errors import BagError, EXIT_OK, EXIT_TRUNCATED, EXIT_USAGE, InputError
from rattle_sim.ros.bag_reader import BagReader
from rattle_sim.ros.domains import check_domain_variable
from rattle_sim.ros.replay import coverage, in_time_order, make_publishers, RATE_RANGE, replay
from rattle_sim.ros.replay import selected_topics

__all__ = ['build_parser', 'main']


def build_parser() -> OneLineParser:
    """Return the argument parser of ``rattle-replay`` (ROS arguments pass through)."""
    parser = OneLineParser(
        prog='rattle-replay',
        description='Republish the topics of a rattle_sim bag with their original timing '
                    '(scaled by --rate), with /clock from the recorded time. A bag that is not '
                    'finalised is replayed up to its last complete record.',
        epilog=f'exit codes: {EXIT_OK} complete recording replayed, {EXIT_TRUNCATED} incomplete '
               'recording (truncated or not finalised, the node died, or the recording failed) '
               f'replayed up to its end, {EXIT_USAGE} bad option or unreadable bag')
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('--rate', type=bounded_float(*RATE_RANGE), default=1.0,
                        help=f'playback speed factor, {RATE_RANGE[0]:g}..{RATE_RANGE[1]:g} '
                             '(default: 1)')
    parser.add_argument('--loop', action='store_true', help='play again from the start')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='replay only these topics (default: all)')
    parser.add_argument('--delay', type=bounded_float(0.0, 60.0), default=1.0, metavar='S',
                        help='seconds to wait after creating the publishers, for discovery '
                             '(default: 1)')
    return parser


def main(argv: Union[Sequence[str], None] = None) -> int:
    """Run ``rattle-replay``; return the exit code."""
    args, ros_args = build_parser().parse_known_args(argv)
    try:
        reader = BagReader(args.bag)
        status = reader.status()  # the first pass: topics, span, completeness
    except BagError as exc:
        print(f'rattle-replay: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    topics = selected_topics(status, args.topics)
    line = coverage(status, topics)
    if not sum(status.counts.get(t, 0) for t in topics):
        print(f'rattle-replay: error: {line} to replay', file=sys.stderr)
        return EXIT_USAGE
    if not status.complete:
        print(f'rattle-replay: warning: replaying {line}', file=sys.stderr)

    try:
        check_domain_variable()
    except InputError as exc:
        print(f'rattle-replay: error: cannot start: {exc}', file=sys.stderr)
        return EXIT_USAGE
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=[sys.argv[0]] + ros_args)
    node = rclpy.create_node('rattle_replay')
    count = 0
    try:
        node.get_logger().info(f'replaying {line} from {args.bag} at rate {args.rate:g}')
        publishers = make_publishers(node, topics)
        time.sleep(max(args.delay, 0.0))  # let subscribers discover the publishers
        count = replay(publishers, lambda: in_time_order(reader.messages(topics=topics)),
                       rate=args.rate, loop=args.loop, should_stop=lambda: not rclpy.ok())
        node.get_logger().info(f'published {count} messages')
        time.sleep(0.2)  # let the last messages leave
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return EXIT_OK if status.complete else EXIT_TRUNCATED


if __name__ == '__main__':
    sys.exit(main())
