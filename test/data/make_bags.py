"""
Regenerate the bags in test/data from a simulated hand: ``python test/data/make_bags.py``.

Each case starts the simulated hand on a private ROS domain, records one finger's topics
with :class:`~tcp_muscle_control.bag.recorder.Recorder` (which snapshots the controllers'
parameters first), and drives it with a setpoint schedule:

* ``open_loop``, ``p``, ``fp``, ``pi``, ``tsk``: the hand with that controller on every
  finger, index driven through two steps;
* ``stale``: pi; the process that publishes the force samples is paused (SIGSTOP) for about
  two seconds, longer than the stale watchdog's timeout, then resumed (SIGCONT);
* ``estop``: tsk; /hand/estop latched, released, then a new setpoint;
* ``switch``: pi, switched to tsk at run time (``controller`` parameter), then a tsk gain
  changed: the node's own ``/parameter_events`` record both.

Setpoints and the e-stop are sent half a period after a force sample, so no recorded input
races a sample. ``jazzy_mcap`` and ``jazzy_sqlite3`` are the ``tsk`` bag rewritten with
rosbags' Writer in the layout ``ros2 bag record`` leaves on Jazzy (metadata version 9, QoS
as a YAML sequence, RIHS01 hashes, ``<bag>_0.<ext>`` files), without the recorder's
parameter snapshot, as a bag recorded with ``ros2 bag`` would be; ``jazzy_params.yaml``
holds the parameters regress needs for them.

The hand is ``python -m tcp_muscle_control.nodes.hand`` on its own sim bus; for ``stale``
its nodes run as separate processes (as ``launch/hand.launch.py`` starts them) so that the
load-cell driver can be paused alone.
"""

import argparse
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
FINGER = 'index'
PERIOD_S = 0.2
CASES = ('open_loop', 'p', 'fp', 'pi', 'tsk', 'stale', 'estop', 'switch')
CASE_CONTROLLER = {'stale': 'pi', 'estop': 'tsk', 'switch': 'pi'}

# (sample index, action, value): what the driver does half a period after that sample.
SCHEDULE = {
    'default': ((3, 'setpoint', 0.05), (25, 'setpoint', 0.08), (45, 'end', None)),
    'stale': ((3, 'setpoint', 0.06), (20, 'pause', 2.2), (40, 'end', None)),
    'estop': ((3, 'setpoint', 0.06), (18, 'estop', True), (23, 'estop', False),
              (26, 'setpoint', 0.04), (42, 'end', None)),
    'switch': ((3, 'setpoint', 0.06), (18, 'parameters', {'controller': 'tsk'}),
               (30, 'parameters', {'tsk.kp': 340.0}), (42, 'end', None)),
}


def _params_file(tmp, controller):
    path = Path(tmp) / 'params.yaml'
    path.write_text(CONFIG.read_text() + '\n/hand/*/force_controller:\n  ros__parameters:\n'
                    f'    controller: {controller}\n')
    return path


def _start_hand(tmp, env, controller, separate):
    """
    Start the simulated hand; return (processes, the process that publishes the forces).

    ``separate`` runs its nodes as separate processes (as ``launch/hand.launch.py`` does) so
    the load-cell driver can be paused alone; otherwise the ``hand`` executable.
    """
    params = _params_file(tmp, controller)
    bus = f'make_bags_{os.getpid()}'
    log = open(Path(tmp) / 'hand.log', 'w')

    def start(*cmd):
        return subprocess.Popen([sys.executable, '-m', *cmd], env=env, cwd=str(REPO),
                                stdout=log, stderr=subprocess.STDOUT)

    if not separate:
        proc = start('tcp_muscle_control.nodes.hand', '--params-file', str(params),
                     '--sim-bus', bus)
        return [proc], proc
    procs = [start(f'tcp_muscle_control.nodes.{name}', '--ros-args', '-r', '__ns:=/hand',
                   '--params-file', str(params), '-p', f'sim_bus:={bus}')
             for name in ('dac_driver', 'muscle_sim', 'load_cell_driver')]
    procs.append(start('tcp_muscle_control.nodes.force_controller', '--ros-args', '-r',
                       f'__ns:=/hand/{FINGER}', '--params-file', str(params)))
    return procs, procs[2]


def _remove_sim_buses():
    from tcp_muscle_control.sim.sim_bus import bus_directory
    for path in Path(bus_directory()).glob(f'*make_bags_{os.getpid()}'):
        path.unlink(missing_ok=True)


def record_case(case, out_dir, timeout_s=60.0):
    """Run one case and leave its bag at ``out_dir/case``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                           ReliabilityPolicy)
    from geometry_msgs.msg import WrenchStamped
    from rcl_interfaces.srv import ListParameters
    from std_msgs.msg import Bool, Float64

    from tcp_muscle_control.bag.recorder import Recorder
    from tcp_muscle_control.bag.topics import hand_topics

    controller = CASE_CONTROLLER.get(case, case)
    schedule = {k: (a, v) for k, a, v in SCHEDULE.get(case, SCHEDULE['default'])}
    domain = random.Random(os.getpid() ^ time.time_ns()).randint(10, 99)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOCALHOST_ONLY='1',
               ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    ros_keys = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY', 'ROS_DOMAIN_ID')
    os.environ.update({k: env[k] for k in ros_keys})
    target = Path(out_dir) / case
    if target.exists():
        shutil.rmtree(target)
    with tempfile.TemporaryDirectory() as tmp:
        procs, sampler = _start_hand(tmp, env, controller, separate=case == 'stale')
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        executor = SingleThreadedExecutor(context=context)
        driver = rclpy.create_node('make_bags_driver', context=context)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        setpoint_pub = driver.create_publisher(Float64, f'/hand/{FINGER}/force_setpoint',
                                               latched)
        estop_pub = driver.create_publisher(Bool, '/hand/estop', latched)
        samples = []
        commands = []
        driver.create_subscription(WrenchStamped, f'/hand/{FINGER}/force',
                                   lambda m: samples.append(time.monotonic()),
                                   qos_profile_sensor_data)
        driver.create_subscription(Float64, f'/hand/{FINGER}/voltage_squared',
                                   lambda m: commands.append(time.monotonic()), 10)
        executor.add_node(driver)
        recorder = None
        try:
            deadline = time.monotonic() + timeout_s
            # The controllers must answer before recording starts, so the snapshot has them.
            client = driver.create_client(
                ListParameters, f'/hand/{FINGER}/force_controller/list_parameters')
            # ...and answer the samples (discovery done, no start-up watchdog zeros left).
            while not client.service_is_ready() or len(commands) < 5 or len(samples) < 5:
                executor.spin_once(timeout_sec=0.1)
                if time.monotonic() > deadline:
                    raise RuntimeError(f'{case}: the hand did not come up:\n'
                                       + (Path(tmp) / 'hand.log').read_text()[-3000:])
            recorder = Recorder(target, 'mcap',
                                hand_topics([FINGER], diagnostics=False),
                                [FINGER], context=context)
            executor.add_node(recorder)
            done = set()
            count_at_start = len(samples)
            resume_at = None
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
                if resume_at is not None and time.monotonic() >= resume_at:
                    sampler.send_signal(signal.SIGCONT)
                    resume_at = None
                index = len(samples) - count_at_start
                due = [k for k in schedule if k <= index and k not in done]
                if not due or time.monotonic() < samples[-1] + PERIOD_S / 2:
                    continue
                k = min(due)
                done.add(k)
                action, value = schedule[k]
                if action == 'setpoint':
                    setpoint_pub.publish(Float64(data=value))
                elif action == 'estop':
                    estop_pub.publish(Bool(data=value))
                elif action == 'parameters':
                    from rcl_interfaces.srv import SetParameters
                    from rclpy.parameter import Parameter
                    setter = driver.create_client(
                        SetParameters, f'/hand/{FINGER}/force_controller/set_parameters')
                    setter.wait_for_service(timeout_sec=5.0)
                    setter.call_async(SetParameters.Request(parameters=[
                        Parameter(n, value=v).to_parameter_msg() for n, v in value.items()]))
                elif action == 'pause':
                    # Keep spinning meanwhile: the recorder's receive times must stay true.
                    sampler.send_signal(signal.SIGSTOP)
                    resume_at = time.monotonic() + value
                elif action == 'end':
                    break
            else:
                raise RuntimeError(f'{case}: timed out')
            # Let the last command arrive.
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        finally:
            if recorder is not None:
                recorder.close()
                recorder.destroy_node()
            driver.destroy_node()
            executor.shutdown()
            rclpy.try_shutdown(context=context)
            for proc in procs:
                proc.send_signal(signal.SIGINT)
            for proc in procs:
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
            _remove_sim_buses()
    return target


def write_jazzy_fixtures(source, out_dir):
    """Rewrite ``source`` as ``ros2 bag record`` would have written it (MCAP and sqlite3)."""
    from tcp_muscle_control.bag.convert import SNAPSHOT_KEY
    from tcp_muscle_control.bag.storage import BagReader, BagWriter

    with BagReader(source) as bag:
        topics = {n: t for n, t in bag.topics.items() if n != '/parameter_events'}
        messages = list(bag.messages(set(topics)))
        params = bag.custom_data.get(SNAPSHOT_KEY, '')
    for storage in ('mcap', 'sqlite3'):
        target = Path(out_dir) / f'jazzy_{storage}'
        if target.exists():
            shutil.rmtree(target)
        with BagWriter(target, storage) as writer:
            for name, info in topics.items():
                writer.add_topic(name, info.msgtype, info.offered_qos)
            for msg in messages:
                writer.write(msg.topic, msg.timestamp_ns, msg.data)
    (Path(out_dir) / 'jazzy_params.yaml').write_text(
        '# Parameters of the force controllers when the tsk bag was recorded.\n' + params)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=str(HERE), help='where to write the bags')
    parser.add_argument('--cases', nargs='+', choices=CASES, default=list(CASES))
    opts = parser.parse_args(argv)
    sys.path.insert(0, str(REPO))
    for case in opts.cases:
        path = record_case(case, opts.out)
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f'{path}: {size / 1024:.1f} KiB')
    if 'tsk' in opts.cases:
        write_jazzy_fixtures(Path(opts.out) / 'tsk', opts.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
