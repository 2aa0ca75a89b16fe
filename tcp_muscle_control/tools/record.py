"""
Record the hand's topics to a rosbag2 bag (MCAP by default), like ``ros2 bag record``.

    record -o run1                      # until Ctrl-C / SIGTERM
    record -o run1 --duration 30 --storage sqlite3
    record --fingers index middle --no-diagnostics
    record --namespace /left_hand --topic /tf:tf2_msgs/msg/TFMessage
    record -o long_run --max-bag-duration 600    # long_run_0.mcap, long_run_1.mcap, ...

Records the setpoints, force trajectories, forces, V**2 commands, applied V**2, e-stop,
/diagnostics and /parameter_events of the hand in --namespace (default /hand), plus a
snapshot of every force controller's parameters at start. A --topic that cannot be recorded
(its type is not installed, or has no definition) is refused with one line; the others are
recorded.

The data so far is put on disk twice a second, with the metadata so far: a recorder that is
killed loses at most the last half second, and every tool opens the bag it leaves
(``reindex`` makes it whole). A write that fails (no space left, a file size limit) stops the
recording with one line on stderr and exit status 1; the bag up to then opens the same way.
"""

import argparse
import datetime
import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

# rosbags is one of the tools' optional packages: without it, say which to install.
try:
    from tcp_muscle_control.bag.recorder import Recorder
    from tcp_muscle_control.bag.storage import BagError, BagReader, STORAGE_IDS
    from tcp_muscle_control.bag.topics import COMMAND, hand_topics, spec_for, TopicSpec
    from tcp_muscle_control.hand_names import (check_namespace, DEFAULT_NAMESPACE, FINGERS,
                                               NamespaceError)
    from tcp_muscle_control.nodes.common import StopSignals
except ImportError as exc:
    from tcp_muscle_control.tools.extras import exit_if_missing
    exit_if_missing(exc, 'record')


def default_bag_name():
    """``rosbag2_YYYY_MM_DD-HH_MM_SS``, the name ``ros2 bag record`` picks."""
    return datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def build_parser():
    parser = argparse.ArgumentParser(prog='record', description=__doc__.split('\n\n')[0])
    parser.add_argument('-o', '--output', help='bag directory to create (default: '
                        'rosbag2_<date>-<time>)')
    parser.add_argument('-s', '--storage', choices=STORAGE_IDS, default='mcap')
    parser.add_argument('-d', '--duration', type=float, default=None, metavar='S',
                        help='stop after S seconds (default: until SIGINT/SIGTERM)')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE, metavar='NS',
                        help="the hand's namespace (default /hand)")
    parser.add_argument('--fingers', nargs='+', choices=FINGERS, default=list(FINGERS))
    parser.add_argument('--no-diagnostics', action='store_true',
                        help='leave out /diagnostics')
    parser.add_argument('--no-parameters', action='store_true',
                        help="do not capture the controllers' parameters at start")
    parser.add_argument('--param-timeout', type=float, default=3.0, metavar='S',
                        help="wait at most S seconds for the controllers' parameters")
    parser.add_argument('--topic', action='append', default=[], metavar='NAME:TYPE',
                        help='also record NAME of TYPE (e.g. /x:std_msgs/msg/Float64)')
    parser.add_argument('--max-bag-duration', type=_positive(float), default=None,
                        metavar='S', help='split the bag into a new file every S seconds '
                        '(<bag>_0, <bag>_1, ...; default: one file)')
    parser.add_argument('--max-bag-size', type=_positive(int), default=None, metavar='BYTES',
                        help='split the bag when a file reaches BYTES (default: no limit)')
    return parser


def _positive(kind):
    def parse(text):
        value = kind(text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f'must be > 0, got {text}')
        return value
    return parse


def extra_topics(items, namespace=DEFAULT_NAMESPACE):
    out = []
    for item in items:
        name, _, msgtype = item.partition(':')
        known = spec_for(name, namespace)
        if known and not msgtype:
            out.append(known)
        elif msgtype:
            out.append(TopicSpec(name, msgtype, COMMAND))
        else:
            raise SystemExit(f'record: --topic {item}: give NAME:TYPE')
    return out


def main(args=None):
    argv = remove_ros_args(sys.argv if args is None else args)[1:]
    opts = build_parser().parse_args(argv)
    try:
        namespace = check_namespace(opts.namespace)
    except NamespaceError as exc:
        print(f'record: {exc}', file=sys.stderr)
        return 2
    topics = list(hand_topics(opts.fingers, diagnostics=not opts.no_diagnostics,
                              namespace=namespace))
    topics += [t for t in extra_topics(opts.topic, namespace)
               if t.name not in {x.name for x in topics}]
    # SIGINT and SIGTERM only set a flag (nodes.common.StopSignals): raised as an exception
    # inside rclpy they can fail the take of a message, and SIGTERM must close the bag like
    # SIGINT does (a bag left open has no metadata.yaml).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignals(deadline_s=None)  # closing a long bag is never cut short
    # A file size limit (ulimit -f) then fails the write, which stops the recording
    # cleanly, instead of killing the process.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    recorder = None
    try:
        recorder = Recorder(opts.output or default_bag_name(), opts.storage, topics,
                            opts.fingers, opts.duration, not opts.no_parameters,
                            opts.param_timeout, hand_namespace=namespace,
                            max_bag_duration_s=opts.max_bag_duration,
                            max_bag_size=opts.max_bag_size)
        while stop.received is None and rclpy.ok() and not recorder.done.is_set():
            rclpy.spin_once(recorder, timeout_sec=0.1)
    except BagError as exc:
        print(f'record: {exc}', file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None:
            recorder.close()
            recorder.destroy_node()
        rclpy.try_shutdown()
    if recorder.error is not None:
        print(f'record: {recorder.error}: recording stopped; the bag holds what was written '
              f'before (reindex {recorder.path} once there is space)', file=sys.stderr)
    try:
        with BagReader(recorder.path, warn=False) as bag:
            files = f' in {len(bag.files)} files' if len(bag.files) > 1 else ''
            print(f'{bag.path}: {bag.message_count} messages{files}, {bag.duration_s:.1f} s')
            for topic in bag.topics.values():
                print(f'  {topic.name:40s} {topic.msgtype:36s} {topic.count}')
    except BagError as exc:
        print(f'record: {exc}', file=sys.stderr)
        return 1
    return 1 if recorder.error is not None else 0


if __name__ == '__main__':
    sys.exit(main())
