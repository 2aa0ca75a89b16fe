"""
Describe a bag, like ``ros2 bag info``, and say whether it was closed.

    bag_info run1

Prints the storage, the files and their sizes (a bag split by ``record --max-bag-duration``
or ``--max-bag-size`` has several), duration, start and end, messages per topic with type
and offered QoS, and whether the controllers' parameter snapshot is there. A bag that was
not closed (its recorder died) is read as far as its files hold whole messages; the last
line says so, what was cut, and that ``reindex`` makes it whole. Exit codes: 0 a closed bag,
1 a bag that cannot be read, 3 a bag that was not closed.
"""

import argparse
import sys

from tcp_muscle_control.tools.bag_cli import plain_args

# rosbags is one of the tools' optional packages: without it, say which to install.
try:
    from tcp_muscle_control.bag.maintenance import info_text
    from tcp_muscle_control.bag.storage import bag_state, BagError
except ImportError as exc:
    from tcp_muscle_control.tools.extras import exit_if_missing
    exit_if_missing(exc, 'bag_info')

EXIT_NOT_CLOSED = 3


def build_parser():
    parser = argparse.ArgumentParser(prog='bag_info', description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', help='bag directory (or .mcap / .db3 file)')
    return parser


def main(args=None):
    opts = build_parser().parse_args(plain_args(args))
    try:
        print(info_text(opts.bag))
        not_closed = bag_state(opts.bag)[3]
    except (BagError, OSError) as exc:
        print(f'bag_info: {exc}', file=sys.stderr)
        return 1
    return EXIT_NOT_CLOSED if not_closed else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
