"""What the bag tools (record's readers: replay, regress, reindex, bag_info) share."""

import sys


def plain_args(args=None):
    """
    Return the tool's own arguments: ``args`` (default ``sys.argv``) without the program name.

    Everything from ``--ros-args`` on is left out; it is split off by hand because rcl would
    take ``OLD:=NEW`` outside ``--ros-args`` (replay's ``--remap``) for its own remapping.
    """
    argv = list(sys.argv if args is None else args)[1:]
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    return argv
