"""
``make demo``: the whole hand in simulation over real DDS on localhost, driven like a planner.

It starts the ``hand`` executable (sim backend, its own sim bus) as a child process and is
the example of a grasp planner: it drives the hand through
:class:`~tcp_muscle_control.client.HandClient` on its own node and executor, so through the
public topics only:

* staggered steps, one finger after the other, to the paper's 40, 55, 70, 85 and 100 mN
  (``set_forces``, on ``<ns>/force_setpoints``); ``wait_settled_async`` then reports when
  every finger holds its force;
* once every finger holds, a ramp of every finger at once to a second grasp force: one
  timed profile (``follow``, on ``<ns>/force_trajectory``), sent ahead and stamped with its
  start;
* once every finger holds the ramp's end, a release to 0 (``release``).

Each phase follows the settling of the one before (a short hold, and a latest time for a
finger that never settles), so the run lasts as long as the hand needs: about 20 s.

It prints a one-line progress view every second, then a table per finger (rise time,
settling time, overshoot and steady-state error of the step, peak voltage of the run), and
writes ``<finger>.png`` (force against setpoint, and voltage) and ``hand.png`` into
``demo_out/``. The hand is stopped with SIGINT at the end, which writes 0 to every DAC
channel; the demo checks that on the sim bus.

    python -m tcp_muscle_control.tools.demo [--out demo_out] [--time-scale 1.0]
        [--record BAG | --no-record] [--tuned] [--plant linear|thermal|mujoco]

``--plant thermal`` runs the hand on the thermo-electric muscle (``muscle_sim``'s ``plant``
parameter, doc/thermal_plant.md) instead of the Table 2 model; the table is the same.
``--plant mujoco`` runs it on the MuJoCo hand grasping a cylinder (doc/mujoco.md): beside the
plots it writes ``grasp_open.png``, ``grasp_closed.png`` and ``grasp_released.png``, the
poses ``<ns>/joint_states`` and ``<ns>/object_pose`` carried before the first step, before the
release and at the end, drawn offscreen by ``mujoco_pictures`` in a child process with
``MUJOCO_GL`` (default ``osmesa``); where no GL can be had it says so in one line and skips
only the pictures.

The run is recorded to the bag ``demo_out/bag`` (or ``--record BAG``) with
``tcp_muscle_control.tools.record``, started as a child process on the same domain and stopped
with SIGINT at the end; ``regress demo_out/bag`` then replays it through the controllers.
"""

import argparse
import json
import math
import os
from pathlib import Path
import random
import shutil
import subprocess
import sys
import time
import uuid

import numpy as np

from tcp_muscle_control.bench.procs import stop_all
from tcp_muscle_control.hand_names import (check_namespace, DEFAULT_NAMESPACE, finger_topic,
                                           FINGERS, GRIP_JOINT, hand_topic, NamespaceError)
from tcp_muscle_control.offline.simulation import PAPER_STEPS_N, step_metrics
from tcp_muscle_control.params.yaml_text import scalar
from tcp_muscle_control.tools import extras

REPO = Path(__file__).resolve().parents[2]
HAND = 'tcp_muscle_control.nodes.hand'
RECORD = 'tcp_muscle_control.tools.record'
PICTURES = 'tcp_muscle_control.tools.mujoco_pictures'
# How long the MuJoCo demo waits for the released hand to open before its last picture, s.
OPEN_TIMEOUT_S = 30.0
# How far the grip (0 open, 1 closed) opens after the release before the last picture.
OPEN_GRIP = 0.3
# Band of the settling time in the table, N (the paper's +-2 mN).
BAND_N = 0.002
# The grasp, in seconds of the (unscaled) schedule. The staggered steps are at fixed times;
# the ramp starts once every finger has settled on its step (HandClient.wait_settled), and
# the release once every finger has settled on the ramp's end, each after a hold of HOLD_S:
# the demo waits for what it shows, not for a time. RAMP_START_S and RELEASE_S are the
# latest times, for a finger that never reports settled.
STEP_START_S = {f: 0.5 + 0.75 * i for i, f in enumerate(FINGERS)}
STEP_N = dict(zip(FINGERS, PAPER_STEPS_N))
RAMP_START_S = 22.0
RAMP_S = 4.0
RAMP_TO_N = dict(zip(FINGERS, (0.070, 0.085, 0.100, 0.055, 0.040)))
RELEASE_AFTER_RAMP_S = 4.0
# How long the hand holds each settled grasp, and shows the release, before the next phase.
HOLD_S = 0.5
RELEASE_SHOWN_S = 1.5
# The ramp's profile is sent this long before it starts, stamped with its start time.
RAMP_LEAD_S = 1.0


def localhost_env():
    """Environment for the demo's ROS processes: this host only, one domain."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOCALHOST_ONLY'] = '1'
    env.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(10, 99)))
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Schedule:
    """
    The grasp as setpoints over time, scaled by ``scale``.

    The ramp and the release are at their latest times until :meth:`start_ramp` and
    :meth:`release_at` bring them forward (the demo calls them when the fingers settle).

    :param scale: multiplies every time of the schedule (0.5 runs it twice as fast).
    """

    def __init__(self, scale=1.0):
        self.scale = float(scale)
        self.step_start_s = {f: t * scale for f, t in STEP_START_S.items()}
        self.start_ramp(RAMP_START_S * scale)

    def start_ramp(self, t_s):
        """Start the ramp at ``t_s``; the latest release follows from it."""
        self.ramp_start_s = float(t_s)
        self.ramp_end_s = self.ramp_start_s + RAMP_S * self.scale
        self.release_at(self.ramp_end_s + RELEASE_AFTER_RAMP_S * self.scale)

    def release_at(self, t_s):
        """Release every finger at ``t_s``; the run ends a little later."""
        self.release_s = float(t_s)
        self.end_s = self.release_s + RELEASE_SHOWN_S * self.scale

    def setpoint(self, finger, t_s):
        """Return the setpoint of ``finger`` at ``t_s``, N (None before its step)."""
        if t_s < self.step_start_s[finger]:
            return None
        if t_s >= self.release_s:
            return 0.0
        if t_s < self.ramp_start_s:
            return STEP_N[finger]
        frac = min((t_s - self.ramp_start_s) / (self.ramp_end_s - self.ramp_start_s), 1.0)
        return STEP_N[finger] + (RAMP_TO_N[finger] - STEP_N[finger]) * frac


class Planner:
    """
    The demo's ROS side: a planner node with a HandClient, recording what the hand does.

    :param context: an initialised rclpy Context.
    :param namespace: the hand's namespace.
    """

    def __init__(self, context, namespace=DEFAULT_NAMESPACE):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import Float64

        from tcp_muscle_control.client import HandClient

        self.node = Node('demo_grasp_planner', context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self.node)
        self.client = HandClient(self.node, namespace=namespace)
        self.t0 = None
        self.forces = {f: [] for f in FINGERS}
        self.applied = {f: [] for f in FINGERS}
        self.commands = {f: [] for f in FINGERS}
        self.sent = {f: [] for f in FINGERS}
        for f in FINGERS:
            self.node.create_subscription(
                WrenchStamped, finger_topic(namespace, f, 'force'),
                lambda m, f=f: self.forces[f].append(
                    (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.wrench.force.z)),
                qos_profile_sensor_data)
            self.node.create_subscription(
                Float64, finger_topic(namespace, f, 'applied_voltage_squared'),
                lambda m, f=f: self.applied[f].append((self.now_s(), m.data)), 50)
            self.node.create_subscription(
                Float64, finger_topic(namespace, f, 'voltage_squared'),
                lambda m, f=f: self.commands[f].append((self.now_s(), m.data)), 50)

    def now_s(self):
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_for(self, duration_s):
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.exe.spin_once(timeout_sec=max(min(deadline - time.monotonic(), 0.02), 0.0))

    def wait_ready(self, hand, timeout_s):
        """Wait until all five controllers report and listen, and every finger has forces."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if hand.poll() is not None:
                return False
            if self.client.ready(FINGERS) and all(self.forces[f] for f in FINGERS):
                return True
            self.spin_for(0.1)
        return False

    def wait_recorder(self, recorder, timeout_s):
        """Wait until the recorder (a child process) subscribes to the forces; return True."""
        topic = finger_topic(self.client.namespace, FINGERS[-1], 'force')
        deadline = time.monotonic() + timeout_s
        # The planner's own subscription is one of the count.
        while self.node.count_subscribers(topic) < 2:
            if recorder.poll() is not None or time.monotonic() > deadline:
                return False
            self.spin_for(0.05)
        return True

    def send_step(self, finger, force_n):
        self.client.set_forces({finger: float(force_n)})
        self.sent[finger].append((self.now_s(), float(force_n)))

    def send_ramp(self, start_s, duration_s, from_n, to_n):
        """Send one profile: every finger from ``from_n`` to ``to_n`` from ``start_s`` on."""
        from tcp_muscle_control.control.trajectory import parse_profile
        profile = parse_profile(FINGERS, [0.0, duration_s],
                                [[from_n[f] for f in FINGERS], [to_n[f] for f in FINGERS]])
        self.client.follow(profile, start_s=start_s)
        # For the plots (drawn as steps): the profile as the controllers sample it.
        steps = max(int(duration_s / 0.1), 1)
        for f in FINGERS:
            self.sent[f] += [(start_s + duration_s * k / steps,
                              from_n[f] + (to_n[f] - from_n[f]) * k / steps)
                             for k in range(steps + 1)]

    def release(self):
        self.client.release(FINGERS)
        now = self.now_s()
        for f in FINGERS:
            self.sent[f].append((now, 0.0))

    def close(self):
        self.client.destroy()
        self.exe.shutdown()
        self.node.destroy_node()


def latest(series, default=math.nan):
    return series[-1][1] if series else default


def progress_line(planner, t_s, setpoints):
    """One line: time, then each finger's force / setpoint in mN and voltage in V."""
    parts = [f't={t_s:5.1f}s']
    for f in FINGERS:
        force = latest(planner.forces[f]) * 1e3
        sp = setpoints.get(f)
        sp_text = '  -  ' if sp is None else f'{sp * 1e3:5.1f}'
        volt = math.sqrt(max(latest(planner.applied[f], 0.0), 0.0))
        parts.append(f'{f[:5]:>6} {force:6.1f}/{sp_text} mN {volt:4.2f} V')
    return ' |'.join(parts)


def settled_line(results, what='grasp', since='the last step'):
    """One line: how long after ``since`` each finger reported settled."""
    parts = [f'{f} {r.time_s:.2f} s' if r.settled else f'{f} NOT ({r.mode})'
             for f, r in results.items()]
    return (f'demo: {what} holds (HandClient.wait_settled, time since {since}): '
            + ', '.join(parts))


def run_grasp(planner, schedule, out=print, poses=None):
    """
    Send the grasp in real time and print progress each second; return the start time.

    The ramp is sent once every finger has settled on its step, and the release once every
    finger has settled on the ramp's end (or at the schedule's latest times).

    :param poses: :class:`Poses` to take ``open`` before the first step and ``closed`` before
        the release (the MuJoCo plant).
    """
    if poses is not None:
        poses.take('open')
    t_start = planner.now_s()
    planner.t0 = t_start
    last_print = -1.0
    stepped = set()
    ramp_sent = ramp_waited = released = False
    settling = None
    hold_s = HOLD_S * schedule.scale
    while True:
        t = planner.now_s() - t_start
        if t >= schedule.end_s:
            break
        current = {f: schedule.setpoint(f, t) for f in FINGERS}
        for f in FINGERS:
            if t < schedule.ramp_start_s and current[f] is not None and f not in stepped:
                planner.send_step(f, current[f])
                stepped.add(f)
                if len(stepped) == len(FINGERS):
                    # Non-blocking: the future completes in this executor's callbacks.
                    settling = planner.client.wait_settled_async(
                        FINGERS, timeout_s=schedule.ramp_start_s - t)
        if settling is not None and not ramp_waited and settling.done():
            out(settled_line(settling.result()))
            if not ramp_sent:
                schedule.start_ramp(min(schedule.ramp_start_s,
                                        t + max(hold_s, RAMP_LEAD_S * schedule.scale)))
            settling = None
        if not ramp_sent and t >= schedule.ramp_start_s - RAMP_LEAD_S * schedule.scale:
            planner.send_ramp(t_start + schedule.ramp_start_s,
                              schedule.ramp_end_s - schedule.ramp_start_s, STEP_N, RAMP_TO_N)
            ramp_sent = True
        if ramp_sent and not ramp_waited and t >= schedule.ramp_end_s:
            settling = planner.client.wait_settled_async(
                FINGERS, timeout_s=max(schedule.release_s - t, 0.0))
            ramp_waited = True
        if settling is not None and ramp_waited and settling.done():
            out(settled_line(settling.result(), 'ramp', "the ramp's end"))
            if not released:
                schedule.release_at(min(schedule.release_s, t + hold_s))
            settling = None
        if not released and t >= schedule.release_s:
            if poses is not None:
                poses.take('closed')
            planner.release()
            released = True
        if t - last_print >= 1.0:
            out(progress_line(planner, t, current))
            last_print = t
        planner.spin_for(0.02)
    return t_start


class Poses:
    """The latest ``joint_states`` and ``object_pose`` of the MuJoCo plant, kept by name."""

    def __init__(self, node, namespace):
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        self.joints = {}
        self.object = None
        self.taken = {}
        node.create_subscription(JointState, hand_topic(namespace, 'joint_states'),
                                 lambda m: self.joints.update(zip(m.name, m.position)), 10)
        node.create_subscription(PoseStamped, hand_topic(namespace, 'object_pose'),
                                 self._on_pose, 10)

    def _on_pose(self, msg):
        p, q = msg.pose.position, msg.pose.orientation
        self.object = ([p.x, p.y, p.z], [q.w, q.x, q.y, q.z])

    def wait_heard(self, planner, timeout_s):
        """Spin until a joint state and an object pose have been heard; True if they were."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.joints and self.object is not None:
                return True
            planner.spin_for(0.1)
        return False

    def grip(self):
        """Return the ``hand_grip`` heard last (nan before any)."""
        return next((v for k, v in self.joints.items() if k.endswith(GRIP_JOINT)), math.nan)

    def wait_open(self, planner, timeout_s):
        """
        Spin until the grip has opened by ``OPEN_GRIP`` from its ``closed`` value.

        The muscles cool with a time constant of seconds, so the fingers open slowly.

        :return: True when it did within ``timeout_s``.
        """
        closed = self.taken.get('closed', {}).get('positions', {})
        target = next((v for k, v in closed.items() if k.endswith(GRIP_JOINT)), 0.0) - OPEN_GRIP
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.grip() <= target:
                return True
            planner.spin_for(0.1)
        print(f'demo: the hand had not opened to grip {target:.2f} after {timeout_s:g} s')
        return False

    def take(self, name):
        """Keep the pose now as ``name`` (nothing when none has been heard yet)."""
        if self.joints:
            obj = self.object or (None, None)
            self.taken[name] = {'positions': dict(self.joints), 'object_xyz_m': obj[0],
                                'object_quat': obj[1]}


def write_pictures(poses, out_dir):
    """Draw the poses taken in a child process with an offscreen GL; one line if none."""
    states = out_dir / 'grasp_poses.json'
    states.write_text(json.dumps(poses.taken, indent=1))
    env = dict(os.environ)
    env.setdefault('MUJOCO_GL', 'osmesa')
    done = subprocess.run([sys.executable, '-m', PICTURES, str(states), '--out', str(out_dir)],
                          env=env, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        line = (done.stderr.strip().splitlines() or [f'exit {done.returncode}'])[-1]
        print(f'demo: no pictures of the grasp ({line})')
        return
    print(done.stdout.strip())


def finger_metrics(planner, schedule, finger, t_start):
    """Step metrics of one finger over its step phase, and the peak voltage of the run."""
    start = t_start + schedule.step_start_s[finger]
    stop = t_start + schedule.ramp_start_s
    samples = [(s, f) for s, f in planner.forces[finger] if start <= s < stop]
    out = {'step_n': STEP_N[finger]}
    applied = [u for _, u in planner.applied[finger]]
    out['peak_voltage_v'] = math.sqrt(max(applied)) if applied else math.nan
    if len(samples) < 3:
        return dict(out, rise_time_s=math.nan, settling_time_s=math.nan, overshoot_n=math.nan,
                    steady_state_error_n=math.nan)
    t = np.array([s for s, _ in samples]) - start
    y = np.array([f for _, f in samples])
    # The steady state: the hold once every finger settled, before the ramp.
    tail_s = min(max(HOLD_S, RAMP_LEAD_S) * schedule.scale, 0.3 * (stop - start))
    m = step_metrics(t, y, STEP_N[finger], band_n=BAND_N, tail_s=tail_s)
    out.update({k: m[k] for k in ('rise_time_s', 'settling_time_s', 'overshoot_n',
                                  'steady_state_error_n')})
    return out


def format_table(metrics):
    """Format the end-of-run table, one row per finger."""
    head = (f'{"finger":<8}{"step mN":>9}{"rise s":>9}{"settle s":>10}{"overshoot mN":>14}'
            f'{"ss error mN":>13}{"peak V":>9}')
    rows = [head, '-' * len(head)]
    for finger, m in metrics.items():
        def num(value, scale=1.0, fmt='.2f'):
            return 'n/a' if not math.isfinite(value) else format(value * scale, fmt)
        rows.append(f'{finger:<8}{m["step_n"] * 1e3:>9.0f}{num(m["rise_time_s"]):>9}'
                    f'{num(m["settling_time_s"]):>10}{num(m["overshoot_n"], 1e3):>14}'
                    f'{num(m["steady_state_error_n"], 1e3):>13}'
                    f'{num(m["peak_voltage_v"]):>9}')
    return '\n'.join(rows)


def write_plots(planner, out_dir, t_start, end_s):
    from tcp_muscle_control.tools.demo_plot import plot_finger, plot_hand
    written = []
    overview = {}
    for f in FINGERS:
        force = (np.array([s - t_start for s, _ in planner.forces[f]]),
                 np.array([v for _, v in planner.forces[f]]))
        sent = planner.sent[f] + [(t_start + end_s, planner.sent[f][-1][1])] \
            if planner.sent[f] else []
        setpoint = (np.array([s - t_start for s, _ in sent]), np.array([v for _, v in sent]))
        volt = (np.array([s - t_start for s, _ in planner.applied[f]]),
                np.sqrt(np.maximum([u for _, u in planner.applied[f]], 0.0)))
        keep = force[0] >= -1.0
        force = (force[0][keep], force[1][keep])
        keep = volt[0] >= -1.0
        volt = (volt[0][keep], volt[1][keep])
        written.append(plot_finger(out_dir / f'{f}.png', f, force, setpoint, volt,
                                   ' (simulated TCP muscle)'))
        overview[f] = (force, setpoint)
    written.append(plot_hand(out_dir / 'hand.png', overview))
    return written


def start_recorder(path, env, out_dir, namespace=DEFAULT_NAMESPACE):
    """Start the bag recorder as a child process (the ``--record`` hook), or say why not."""
    try:
        extras.require('demo', 'rosbags')
    except extras.MissingPackage as missing:
        print(f'{missing}; not recording', file=sys.stderr)
        return None
    try:
        import importlib.util
        if importlib.util.find_spec(RECORD) is None:
            raise ImportError
    except ImportError:
        print(f'--record: {RECORD} is not available; not recording', file=sys.stderr)
        return None
    log = open(out_dir / 'record.log', 'wb')
    return subprocess.Popen([sys.executable, '-m', RECORD, '-o', str(path), '--namespace',
                             namespace], env=env, stdout=log, stderr=subprocess.STDOUT)


def stop_processes(recorder, hand, bag):
    """
    Stop the recorder and the hand at once (SIGINT); return their exit statuses.

    The recorder then also records the hand's last messages (its zeroed outputs).
    """
    codes = stop_all([recorder, hand] if recorder is not None else [hand])
    if recorder is None:
        return None, codes[0]
    if codes[0] == 0:
        print(f'recorded {bag}; check it with: regress {bag}')
    return codes[0], codes[1]


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, default=Path('demo_out'),
                        help='directory for the plots and logs (default: demo_out)')
    parser.add_argument('--params-file', type=Path, default=REPO / 'config' / 'hbs2_hand.yaml')
    parser.add_argument('--time-scale', type=float, default=1.0,
                        help='scale of the grasp schedule (default 1: about 20 s)')
    parser.add_argument('--record', type=Path, default=None, metavar='BAG',
                        help='bag directory the run is recorded to (default: OUT/bag; an '
                             'existing bag there is replaced)')
    parser.add_argument('--no-record', action='store_true', help='do not record a bag')
    parser.add_argument('--tuned', action='store_true',
                        help='run the tuned TSK sets of config/tuned/ instead of Table 6')
    parser.add_argument('--plant', choices=('linear', 'thermal', 'mujoco'), default='linear',
                        help="the simulated muscle (muscle_sim's plant): the Table 2 model "
                        '(default), the thermo-electric muscle, or the MuJoCo hand grasping an '
                        'object (with pictures)')
    parser.add_argument('--startup-timeout-s', type=float, default=30.0)
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE, metavar='NS',
                        help="the hand's namespace (default /hand)")
    return parser.parse_args(argv)


def main(args=None):
    opts = parse_args(sys.argv[1:] if args is None else args)
    try:
        namespace = check_namespace(opts.namespace)
    except NamespaceError as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return 2
    try:
        extras.require('demo', 'matplotlib', *(['mujoco'] if opts.plant == 'mujoco' else []))
    except extras.MissingPackage as missing:
        return extras.report(missing)
    env = localhost_env()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                           'ROS_LOCALHOST_ONLY', 'ROS_DOMAIN_ID')})
    out_dir = opts.out
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = None if opts.no_record else (opts.record or out_dir / 'bag')
    if bag is not None and opts.record is None and bag.exists():
        # Only the default bag of an earlier demo is replaced; a named one is the user's.
        shutil.rmtree(bag)
    bus_name = f'demo_{os.getpid()}_{uuid.uuid4().hex[:6]}'
    schedule = Schedule(opts.time_scale)
    print(f'demo: ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]} (localhost only), sim bus {bus_name}')
    hand_log = open(out_dir / 'hand.log', 'wb')
    cmd = [sys.executable, '-m', HAND, '--backend', 'sim', '--sim-bus', bus_name,
           '--params-file', str(opts.params_file)]
    ros_args = [] if namespace == DEFAULT_NAMESPACE else ['-r', f'__ns:={namespace}']
    if opts.tuned:
        # Each fragment names its controller exactly, so rcl merges it over the hand config.
        fragments = sorted((REPO / 'config' / 'tuned').glob('*.yaml'))
        ros_args += [a for f in fragments for a in ('--params-file', str(f))]
        print('demo: TSK gains from ' + ', '.join(f.name for f in fragments))
    if opts.plant != 'linear':
        fragment = out_dir / 'plant.yaml'
        fragment.write_text('/**/muscle_sim:\n  ros__parameters:\n'
                            f'    plant: {scalar(opts.plant)}\n')
        ros_args += ['--params-file', str(fragment)]
        print(f'demo: {opts.plant} muscle plant')
    if ros_args:
        cmd += ['--ros-args'] + ros_args
    hand = subprocess.Popen(cmd, env=env, stdout=hand_log, stderr=subprocess.STDOUT)
    # The recorder starts beside the hand (both import rclpy meanwhile) and records from it.
    recorder = None if bag is None else start_recorder(bag, env, out_dir, namespace)
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    planner = Planner(context, namespace)
    poses = Poses(planner.node, namespace) if opts.plant == 'mujoco' else None
    code = 0
    codes = None
    try:
        if not planner.wait_ready(hand, opts.startup_timeout_s):
            print(f'demo: the hand did not come up; see {out_dir / "hand.log"}',
                  file=sys.stderr)
            return 1
        if recorder is not None and not planner.wait_recorder(recorder,
                                                              opts.startup_timeout_s):
            print(f'demo: the recorder did not subscribe; see {out_dir / "record.log"}',
                  file=sys.stderr)
        if poses is not None and not poses.wait_heard(planner, opts.startup_timeout_s):
            print('demo: no joint_states or object_pose heard from the MuJoCo plant')
        print('demo: hand up; grasping (force measured / setpoint, muscle voltage)')
        t_start = run_grasp(planner, schedule, poses=poses)
        if poses is not None:
            poses.wait_open(planner, OPEN_TIMEOUT_S)
            poses.take('released')
        # The processes stop before the plots are drawn, which then have the CPU.
        codes = stop_processes(recorder, hand, bag)
        metrics = {f: finger_metrics(planner, schedule, f, t_start) for f in FINGERS}
        print()
        print(f'Step responses (settling band +-{BAND_N * 1e3:g} mN; peak voltage over the '
              'whole run):')
        print(format_table(metrics))
        for path in write_plots(planner, out_dir, t_start, schedule.end_s):
            print(f'wrote {path}')
        if poses is not None:
            write_pictures(poses, out_dir)
    except KeyboardInterrupt:
        code = 130
    finally:
        hand_code = codes[1] if codes else stop_processes(recorder, hand, bag)[1]
        planner.close()
        rclpy.try_shutdown(context=context)
        hand_log.close()
        zeroed = dac_zeroed(bus_name)
        print(f'demo: hand exited with {hand_code}; DAC channels at 0 V: '
              f'{"yes" if zeroed else "NO"}')
        if code == 0 and (hand_code != 0 or not zeroed):
            code = 1
    return code


def dac_zeroed(bus_name):
    """Return True when every DAC channel on the bus is at 0 V; remove the bus."""
    from tcp_muscle_control.sim.sim_bus import SimBus
    try:
        with SimBus(bus_name) as bus:
            zeroed = all(v == 0.0 for v in bus.dac_voltages())
    finally:
        SimBus.unlink(bus_name)
    return zeroed


if __name__ == '__main__':
    sys.exit(main())
