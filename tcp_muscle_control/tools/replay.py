"""
Publish a bag's topics with their recorded timing, like ``ros2 bag play``.

    replay run1                                   # every topic, real time
    replay run1 --rate 2 --topics /hand/index/force /hand/index/force_setpoint
    replay run1 --remap /hand/index/force:=/hand/middle/force --loop
    replay run1 --namespace /left_hand            # the hand's topics under /left_hand

Nodes can then run against a recorded sensor stream (replay only the forces and setpoints
and let the controllers compute their own commands). Every topic of a robot's bag whose type
is installed is played; the others are skipped with one line each.
"""

import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from tcp_muscle_control.tools.bag_cli import plain_args

# rosbags is one of the tools' optional packages: without it, say which to install.
try:
    from tcp_muscle_control.bag.player import parse_remaps, Player
    from tcp_muscle_control.bag.regression import hand_in_bag
    from tcp_muscle_control.bag.storage import BagError, BagReader
    from tcp_muscle_control.bag.topics import move_topic
    from tcp_muscle_control.hand_names import check_namespace, NamespaceError
    from tcp_muscle_control.nodes.common import StopSignals
except ImportError as exc:
    from tcp_muscle_control.tools.extras import exit_if_missing
    exit_if_missing(exc, 'replay')


def build_parser():
    parser = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', help='bag directory (or .mcap / .db3 file)')
    parser.add_argument('-r', '--rate', type=float, default=1.0,
                        help='speed factor (default 1.0)')
    parser.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                        help='play only these topics')
    parser.add_argument('--exclude', nargs='+', default=(), metavar='TOPIC',
                        help='do not play these topics')
    parser.add_argument('--remap', nargs='+', default=(), metavar='OLD:=NEW',
                        help='publish a recorded topic under another name')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help="publish the hand's topics under NS (default: where they were "
                        'recorded, e.g. /hand)')
    parser.add_argument('-l', '--loop', action='store_true', help='start over at the end')
    parser.add_argument('-d', '--delay', type=float, default=0.5, metavar='S',
                        help='wait S seconds before the first message, for discovery '
                             '(default 0.5)')
    return parser


def namespace_remaps(bag_path, namespace):
    """Return ``{recorded: published}`` moving the bag's hand topics into ``namespace``."""
    with BagReader(bag_path) as bag:
        recorded, _ = hand_in_bag(bag)
        target = check_namespace(namespace)
        return {t: move_topic(t, recorded, target) for t in bag.topics
                if move_topic(t, recorded, target) != t}


def main(args=None):
    opts = build_parser().parse_args(plain_args(args))
    if not opts.rate > 0.0:
        print('replay: --rate must be > 0', file=sys.stderr)
        return 2
    try:
        if opts.namespace is not None:
            check_namespace(opts.namespace)
        remap = parse_remaps(opts.remap)
    except ValueError as exc:
        print(f'replay: {exc}', file=sys.stderr)
        return 2
    if opts.namespace is not None:
        try:
            remap = dict(namespace_remaps(opts.bag, opts.namespace), **remap)
        except (BagError, NamespaceError) as exc:
            print(f'replay: {exc}', file=sys.stderr)
            return 2 if isinstance(exc, NamespaceError) else 1
    # SIGINT and SIGTERM only set a flag (nodes.common.StopSignals), never raise inside rclpy.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignals()
    player = None
    code = 0
    try:
        player = Player(opts.bag, opts.rate, opts.topics, opts.exclude, remap, opts.loop,
                        opts.delay)
        player.get_logger().info(
            f'playing {player.message_count} messages from {opts.bag} at {opts.rate:g}x'
            + (' (loop)' if opts.loop else ''))
        player.start()
        while stop.received is None and rclpy.ok() and not player.done.is_set():
            rclpy.spin_once(player, timeout_sec=0.1)
    except BagError as exc:
        print(f'replay: {exc}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
