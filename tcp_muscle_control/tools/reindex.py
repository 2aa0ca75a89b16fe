"""
Make a bag whole again after its recorder died, like ``ros2 bag reindex``.

    reindex run1                 # rewrites run1's files and metadata.yaml
    reindex run1 run2

A bag whose recorder was killed (or whose disk filled) has MCAP files without their summary
and footer, or a sqlite3 database with its write-ahead log, and a ``metadata.yaml`` of its
last checkpoint or none. Every tool of the package opens such a bag as it is; ``reindex``
rewrites it whole, so seeking readers and ``ros2 bag info`` open it too: each storage file
again (MCAP with summary and footer), ``metadata.yaml`` with the counts, the split files and
the parameter snapshot. A torn last record is cut away. Exit codes: 0 done, 1 a bag cannot
be read or written.
"""

import argparse
import sys

from tcp_muscle_control.tools.bag_cli import plain_args

# rosbags is one of the tools' optional packages: without it, say which to install.
try:
    from tcp_muscle_control.bag.maintenance import reindex
    from tcp_muscle_control.bag.storage import BagError
except ImportError as exc:
    from tcp_muscle_control.tools.extras import exit_if_missing
    exit_if_missing(exc, 'reindex')


def build_parser():
    parser = argparse.ArgumentParser(prog='reindex', description=__doc__.split('\n\n')[0])
    parser.add_argument('bags', nargs='+', help='bag directories')
    return parser


def main(args=None):
    opts = build_parser().parse_args(plain_args(args))
    code = 0
    for bag in opts.bags:
        try:
            before, after = reindex(bag)
        except (BagError, OSError) as exc:
            print(f'reindex: {exc}', file=sys.stderr)
            code = 1
            continue
        state = f'was not closed ({before["not_closed"]})' if before['not_closed'] \
            else 'was closed'
        print(f'{bag}: {state}; rewrote {after["messages"]} messages in '
              f'{len(after["files"])} file(s) and metadata.yaml')
        for info in before['files']:
            if info.cut:
                print(f'  {info.name}: {info.cut}')
    return code


if __name__ == '__main__':
    sys.exit(main(sys.argv))
