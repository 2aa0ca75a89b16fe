"""
The action servers' cost: a goal's way to the DAC against a setpoint's, and idle CPU.

    python -m tcp_muscle_control.bench.actions [--trials 20] [--cpu-window-s 20]

Two measurements on the composed simulated hand (the ``hand`` executable, a sim bus of its
own), both in the same run:

* **goal accepted -> first DAC word.** Each trial starts from a released finger (its DAC
  channel at 0 V) and commands it to a force, alternately as a ParallelGripperCommand goal
  (from the moment this process has the acceptance) and as a ``force_setpoints`` message
  (from the moment it is published), and polls the emulated DAC channel every
  ``POLL_S`` until it leaves 0 V: the first word written for the new target. Both paths end
  at the controller's next sample, so most of either figure is the wait for that sample
  (uniform over one period at the YAML's ``sample_period_s``); the difference of their
  medians is what the server adds.
* **idle CPU** of the hand process with the servers and with ``--no-action-servers``,
  alternating, each over ``cpu_window_s`` after it is ready, no goal running.

Reported, never asserted (doc/performance.md).
"""

import argparse
import os
import subprocess
import sys
import time
import uuid

import numpy as np

from tcp_muscle_control.bench.pipeline import channel_map
from tcp_muscle_control.bench.procs import cpu_rates, stop, thread_times
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE
from tcp_muscle_control.nodes.dds_profile import package_file

FINGER = 'index'
FORCE_N = 0.05
POLL_S = 0.0005


def start_hand(config, bus, env, extra=()):
    """Start the composed simulated hand; return its Popen."""
    return subprocess.Popen([sys.executable, '-m', 'tcp_muscle_control.nodes.hand',
                             '--sim-bus', bus, '--params-file', str(config), *extra],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def percentiles_ms(values_s):
    """Return p50, p99 and max of ``values_s`` in ms, and their count."""
    arr = np.asarray(values_s, dtype=float) * 1e3
    if not arr.size:
        return {'count': 0}
    return {'count': int(arr.size), 'p50_ms': float(np.percentile(arr, 50)),
            'p99_ms': float(np.percentile(arr, 99)), 'max_ms': float(arr.max())}


class _Client:
    """A planner node with a HandClient on the bench's domain."""

    def __init__(self, domain_id):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from tcp_muscle_control.client import HandClient
        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(f'bench_actions_{uuid.uuid4().hex[:6]}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.hand = HandClient(self.node, namespace=DEFAULT_NAMESPACE)

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _wait_voltage(bus, channel, nonzero, timeout_s=5.0):
    """Poll a DAC channel until it is (non)zero; return the monotonic time, or None."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (bus.dac_voltage(channel) > 0.0) == nonzero:
            return time.monotonic()
        time.sleep(POLL_S)
    return None


def measure_latency(client, bus, channel, trials):
    """Return ``{'goal': [s], 'topic': [s]}``: command -> first DAC word off 0 V."""
    from control_msgs.action import ParallelGripperCommand
    from sensor_msgs.msg import JointState

    action = client.hand.action_client('parallel_gripper_cmd')
    assert action.wait_for_server(timeout_sec=30.0), 'no parallel_gripper_cmd server'
    out = {'goal': [], 'topic': []}
    for i in range(2 * trials):
        client.hand.set_forces({FINGER: 0.0})
        spin_until(client, lambda: bus.dac_voltage(channel) == 0.0, 5.0)
        # A released finger's next samples stay at 0 V: start between two of them.
        spin_until(client, lambda: False, 0.05)
        if i % 2 == 0:
            goal = ParallelGripperCommand.Goal(command=JointState(name=[FINGER],
                                                                  effort=[FORCE_N]))
            sent = action.send_goal_async(goal)
            spin_until(client, sent.done, 5.0)
            start = time.monotonic()
            if not sent.done() or not sent.result().accepted:
                continue
            kind = 'goal'
        else:
            client.hand.set_forces({FINGER: FORCE_N})
            start = time.monotonic()
            kind = 'topic'
        seen = _wait_voltage(bus, channel, True)
        if seen is not None:
            out[kind].append(seen - start)
    client.hand.set_forces({FINGER: 0.0})
    return out


def spin_until(client, predicate, timeout_s):
    """Spin the client's executor until ``predicate()`` or the timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        client.executor.spin_once(timeout_sec=0.005)
    return bool(predicate())


def measure_idle_cpu(config, env, domain_id, window_s, repeats, variants=None):
    """
    Return ``{variant: [CPU s / s]}`` of the idle hand, the variants alternating round by round.

    :param variants: ``{name: extra hand arguments}`` in round order (default: the action
        servers, ``servers``, against ``--no-action-servers``, ``none``).
    """
    variants = variants or {'servers': (), 'none': ('--no-action-servers',)}
    rounds = idle_rounds(config, env, domain_id, window_s, repeats, variants)
    return {kind: [r['cpu'] for r in values] for kind, values in rounds.items()}


def idle_rounds(config, env, domain_id, window_s, repeats, variants):
    """
    Run the idle hand ``repeats`` times per variant; return ``{variant: [cpu_rates dict]}``.

    Each round starts one hand per variant in turn, in the given order in even rounds and in
    the reverse order in odd ones (so a load that rises or falls through the run falls on
    both alike), waits until it is ready, then reads its threads' CPU over ``window_s``
    (:func:`~tcp_muscle_control.bench.procs.cpu_rates`: the process, its main thread, the
    main thread's blocking waits).

    :param variants: ``{name: extra hand arguments}``.
    """
    from tcp_muscle_control.sim.sim_bus import SimBus
    out = {kind: [] for kind in variants}
    for i in range(repeats):
        for kind in (list(variants) if i % 2 == 0 else list(variants)[::-1]):
            bus = f'bench_act_{uuid.uuid4().hex[:8]}'
            proc = start_hand(config, bus, env, variants[kind])
            client = _Client(domain_id)
            try:
                assert client.hand.wait_ready(timeout_s=60.0), client.hand.not_ready()
                client.hand.destroy()
                client.node.destroy_node()
                before, t0 = thread_times(proc.pid), time.monotonic()
                time.sleep(window_s)
                after, t1 = thread_times(proc.pid), time.monotonic()
                out[kind].append(cpu_rates(before, after, proc.pid, t1 - t0))
            finally:
                client.rclpy.try_shutdown(context=client.context)
                stop(proc)
                SimBus.unlink(bus)
    return out


def run(config, trials=20, cpu_window_s=20.0, cpu_repeats=2, domain_id=None):
    """Run both measurements; return a dict of results."""
    from tcp_muscle_control.sim.sim_bus import SimBus
    domain_id = domain_id if domain_id is not None else int(os.environ.get('ROS_DOMAIN_ID',
                                                                           '42'))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_LOCALHOST_ONLY='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    channel = channel_map(config)[FINGER]
    bus_name = f'bench_act_{uuid.uuid4().hex[:8]}'
    proc = start_hand(config, bus_name, env)
    client = _Client(domain_id)
    try:
        assert client.hand.wait_ready([FINGER], timeout_s=60.0), client.hand.not_ready()
        with SimBus(bus_name) as bus:
            latency = measure_latency(client, bus, channel, trials)
    finally:
        client.close()
        stop(proc)
        SimBus.unlink(bus_name)
    cpu = measure_idle_cpu(config, env, domain_id, cpu_window_s, cpu_repeats)
    servers, none = np.mean(cpu['servers']), np.mean(cpu['none'])
    return {'goal': percentiles_ms(latency['goal']), 'topic': percentiles_ms(latency['topic']),
            'cpu': cpu, 'cpu_ratio': float(servers / none) if none else float('nan')}


def report(result):
    """Return the result as text lines."""
    lines = [f'{"path":<34}{"n":>4}{"p50 ms":>9}{"p99 ms":>9}{"max ms":>9}']
    for key, text in (('goal', 'goal accepted -> first DAC word'),
                      ('topic', 'setpoint published -> first DAC word')):
        r = result[key]
        if r['count']:
            lines.append(f'{text:<34}{r["count"]:>4}{r["p50_ms"]:>9.1f}{r["p99_ms"]:>9.1f}'
                         f'{r["max_ms"]:>9.1f}')
    cpu = result['cpu']
    lines.append('idle CPU of the hand, CPU s per s: with the servers '
                 + ', '.join(f'{v:.3f}' for v in cpu['servers']) + '; without '
                 + ', '.join(f'{v:.3f}' for v in cpu['none'])
                 + f'; ratio of the means {result["cpu_ratio"]:.3f}')
    return lines


def main(args=None):
    """Run the bench and print its table."""
    parser = argparse.ArgumentParser(prog='bench.actions', description=__doc__.split('\n')[1])
    parser.add_argument('--config', default=str(package_file('hbs2_hand.yaml')))
    parser.add_argument('--trials', type=int, default=20)
    parser.add_argument('--cpu-window-s', type=float, default=20.0)
    parser.add_argument('--cpu-repeats', type=int, default=2)
    opts = parser.parse_args(args)
    result = run(opts.config, opts.trials, opts.cpu_window_s, opts.cpu_repeats)
    for line in report(result):
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
