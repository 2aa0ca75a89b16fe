"""
``grasp``: close fingers to given forces through :class:`~tcp_muscle_control.client.HandClient`.

    grasp --forces thumb=0.05 index=0.08 [--ramp-s 1] [--hold-s 3] [--release]
          [--timeout-s S] [--namespace NS] [--action]

Each finger ramps linearly from its current target to its force over ``--ramp-s`` (one
``<ns>/force_trajectory`` message); the tool prints a progress line every half second, waits
until every finger is settled (``<ns>/force_status``) or ``--timeout-s`` passes, prints a
result per finger, holds for ``--hold-s`` and, with ``--release``, commands 0 N at the end.
``--action`` sends the same ramp as a goal of ``<ns>/follow_joint_trajectory``
(control_msgs/action/FollowJointTrajectory) instead, prints its feedback, and judges the
grasp by the goal's result (the release is a ``<ns>/parallel_gripper_cmd`` goal of 0 N).

Exit status: 0 when every finger settled in time, 1 when one did not (or the hand did not
answer), 2 on bad arguments (unknown finger, a force that is not a number, negative, or above
the finger's ``max_force_n`` as its controller reports it).
"""

import argparse
import math
import sys
import time

from tcp_muscle_control import hand_names as names
from tcp_muscle_control.hand_names import FINGERS

PROGRESS_PERIOD_S = 0.5


def _finite_non_negative(text, value, what):
    """Return ``value`` as a finite float >= 0, or raise naming ``text`` and ``what``."""
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: {value!r} is not a number') from None
    if not (math.isfinite(number) and number >= 0.0):
        raise argparse.ArgumentTypeError(f'{text!r}: expected a finite {what} >= 0')
    return number


def finger_force(text):
    """Parse ``finger=force_n`` (argparse type)."""
    finger, sep, value = text.partition('=')
    if not sep or finger not in FINGERS:
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected FINGER=NEWTONS with FINGER one of {", ".join(FINGERS)}')
    return finger, _finite_non_negative(text, value, 'force, N,')


def non_negative(text):
    """Parse a finite time >= 0, s (argparse type)."""
    return _finite_non_negative(text, text, 'time, s,')


def namespace_arg(text):
    """Parse and normalise a namespace (argparse type)."""
    try:
        return names.check_namespace(text)
    except names.NamespaceError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='grasp', description=__doc__.strip().split('\n')[0])
    parser.add_argument('--forces', nargs='+', type=finger_force, required=True,
                        metavar='FINGER=N', help='force per finger, N (e.g. thumb=0.05)')
    parser.add_argument('--ramp-s', type=non_negative, default=1.0,
                        help='duration of the linear ramp, s (default 1)')
    parser.add_argument('--hold-s', type=non_negative, default=0.0,
                        help='hold this long after settling, s (default 0)')
    parser.add_argument('--release', action='store_true', help='command 0 N at the end')
    parser.add_argument('--timeout-s', type=non_negative, default=None,
                        help='how long to wait for settling after the ramp, s (default 10)')
    parser.add_argument('--ready-timeout-s', type=non_negative, default=15.0,
                        help='how long to wait for the hand to answer, s (default 15)')
    parser.add_argument('--namespace', type=namespace_arg, default=names.DEFAULT_NAMESPACE,
                        help=f'the hand namespace (default {names.DEFAULT_NAMESPACE})')
    parser.add_argument('--action', action='store_true',
                        help='send the ramp as a FollowJointTrajectory goal and judge the '
                             'grasp by its result')
    opts = parser.parse_args(argv)
    forces = dict(opts.forces)
    if len(forces) != len(opts.forces):
        parser.error('--forces: a finger is given twice')
    opts.forces = forces
    if opts.timeout_s is None:
        opts.timeout_s = 10.0
    return opts, parser


def progress_line(client, fingers, t_s):
    parts = [f't={t_s:5.1f}s']
    for f in fingers:
        st = client.status.get(f)
        if st is None:
            parts.append(f'{f}: no status')
            continue

        def mn(value):
            return '  -  ' if value is None else f'{value * 1e3:5.1f}'
        parts.append(f'{f} {mn(st.force_n)}/{mn(st.target_n)} mN {st.mode}')
    return ' | '.join(parts)


def result_lines(results, forces):
    lines = [f'{"finger":<8}{"target mN":>10}{"settled":>9}{"error mN":>10}{"time s":>8}'
             f'  mode']
    for f, r in results.items():
        err = 'n/a' if math.isnan(r.error_n) else f'{r.error_n * 1e3:.2f}'
        lines.append(f'{f:<8}{forces[f] * 1e3:>10.1f}{("yes" if r.settled else "NO"):>9}'
                     f'{err:>10}{r.time_s:>8.2f}  {r.mode}')
    return lines


def run(client, opts, out=print):
    """Do the grasp on a ready client; return the exit status."""
    from tcp_muscle_control.client import spin_for
    from tcp_muscle_control.control.trajectory import ramp_profile
    fingers = list(opts.forces)
    for f in fingers:
        limit = client.status[f].values.get('max_force_n')
        if limit is not None and opts.forces[f] > float(limit):
            out(f'grasp: {f}={opts.forces[f]:g} N is above its max_force_n = '
                f'{float(limit):g} N')
            return 2
    node = client.node
    if opts.action:
        return run_goal(client, opts, out)
    client.follow(ramp_profile(opts.forces, ramp_s=opts.ramp_s))
    future = client.wait_settled_async(fingers, timeout_s=opts.ramp_s + opts.timeout_s)
    executor = client.spin_executor()
    start = time.monotonic()
    last = -math.inf
    while not future.done():
        now = time.monotonic() - start
        if now - last >= PROGRESS_PERIOD_S:
            out(progress_line(client, fingers, now))
            last = now
        executor.spin_once(timeout_sec=0.05)
    results = future.result()
    for line in result_lines(results, opts.forces):
        out(line)
    ok = all(r.settled for r in results.values())
    out('grasp: all fingers settled' if ok else 'grasp: NOT all fingers settled in time')
    if opts.hold_s > 0.0:
        out(f'grasp: holding {opts.hold_s:g} s')
        spin_for(node, opts.hold_s)
    if opts.release:
        client.release(fingers)
        spin_for(node, 0.5)
        out('grasp: released')
    return 0 if ok else 1


def run_goal(client, opts, out=print):
    """Do the grasp as a FollowJointTrajectory goal; return the exit status."""
    from tcp_muscle_control.client import spin_for
    from tcp_muscle_control.control.trajectory import ramp_profile
    fingers = list(opts.forces)
    start = time.monotonic()
    last = [-math.inf]

    def progress(feedback):
        now = time.monotonic() - start
        if now - last[0] >= PROGRESS_PERIOD_S:
            last[0] = now
            out(f't={now:5.1f}s | ' + ' | '.join(
                f'{f} {a * 1e3:5.1f}/{d * 1e3:5.1f} mN' for f, a, d in zip(
                    feedback.joint_names, feedback.actual.effort, feedback.desired.effort)))
    result = client.follow_joint_trajectory(
        ramp_profile(opts.forces, ramp_s=opts.ramp_s), goal_time_tolerance_s=opts.timeout_s,
        timeout_s=opts.ramp_s + opts.timeout_s + opts.ready_timeout_s,
        feedback_callback=progress)
    if not result.accepted:
        out('grasp: the goal was refused (the hand logs why) or not answered')
        return 1
    text = '' if result.result is None else result.result.error_string
    out(f'grasp: goal ended with status {result.status}: {text}')
    ok = result.succeeded
    out('grasp: all fingers settled' if ok else 'grasp: NOT all fingers settled in time')
    if opts.hold_s > 0.0:
        out(f'grasp: holding {opts.hold_s:g} s')
        spin_for(client.node, opts.hold_s)
    if opts.release:
        client.grip({f: 0.0 for f in fingers}, timeout_s=opts.ready_timeout_s)
        out('grasp: released')
    return 0 if ok else 1


def main(args=None):
    argv = sys.argv[1:] if args is None else list(args)
    try:
        opts, _ = parse_args(argv)
    except SystemExit as exc:
        return 2 if exc.code not in (0, None) else 0
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from tcp_muscle_control.client import HandClient
    context = Context()
    rclpy.init(context=context)
    node = Node('grasp', context=context)
    code = 1
    try:
        client = HandClient(node, namespace=opts.namespace)
        fingers = list(opts.forces)
        if not client.wait_ready(fingers, timeout_s=opts.ready_timeout_s):
            print(f'grasp: the hand in {opts.namespace} was not ready within '
                  f'{opts.ready_timeout_s:g} s: still waiting for '
                  f'{client.not_ready(fingers)}', file=sys.stderr)
            return 1
        code = run(client, opts)
    except KeyboardInterrupt:
        code = 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return code


if __name__ == '__main__':
    sys.exit(main())
