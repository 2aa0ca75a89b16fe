"""
Death to 0 V: each muscle driver SIGKILLed ``repeats`` times, its emulated chip timed.

For ``dac_driver``, ``pwm_driver`` and the composed ``hand`` (sim backend, each started by
hand: no launch file, no systemd unit): drive every finger's output above 0 over the
driver's topics, SIGKILL the process, and poll the chip's outputs on the sim bus until all
are 0. Two times per kill: from the SIGKILL being sent, and from the death (the pidfd of the
process becoming readable). ``make bench-guardian`` runs it (doc/safety.md has the figures).

Usage: ``python -m tcp_muscle_control.bench.guardian [--repeats 20] [--json out.json]``.
"""

import argparse
import json
import os
from pathlib import Path
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

from tcp_muscle_control.hand_names import (check_namespace, DEFAULT_NAMESPACE, finger_topic,
                                           FINGERS, node_name)
from tcp_muscle_control.nodes.common import COMMAND_QOS, LATCHED_QOS
from tcp_muscle_control.sim.sim_bus import SimBus

CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'hbs2_hand.yaml'
KINDS = ('dac', 'pwm', 'hand')


def _command(kind, bus_name, overlay, namespace=DEFAULT_NAMESPACE):
    if kind == 'hand':
        return [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--params-file',
                str(CONFIG), '--backend', 'sim', '--sim-bus', bus_name, '--fingers', 'index',
                '--namespace', namespace]
    module = {'dac': 'dac_driver', 'pwm': 'pwm_driver'}[kind]
    overlay.write_text(f'{node_name(namespace, module)}:\n  ros__parameters:\n'
                       f'    sim_bus: {bus_name}\n')
    return [sys.executable, '-m', f'tcp_muscle_control.nodes.{module}', '--ros-args',
            '-r', f'__ns:={namespace}', '--params-file', str(CONFIG), '--params-file',
            str(overlay)]


def _outputs(bus, kind):
    return bus.pwm_duties() if kind == 'pwm' else bus.dac_voltages()


def kill_once(node, executor, kind, workdir, timeout_s=120.0, namespace=DEFAULT_NAMESPACE):
    """
    Start, drive, SIGKILL one driver; return ``(from_signal_s, from_death_s)``.

    :param namespace: the hand namespace the driver runs in (its default).
    """
    with SimBus.for_test(f'guardian_bench_{kind}') as bus:
        command = _command(kind, bus.name, Path(workdir) / f'{kind}.yaml', namespace)
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pubs = [node.create_publisher(
                    Float64, finger_topic(namespace, f, 'voltage_squared'), COMMAND_QOS)
                for f in FINGERS if kind != 'hand' or f != 'index']
        setpoint = None
        if kind == 'hand':
            setpoint = node.create_publisher(
                Float64, finger_topic(namespace, 'index', 'force_setpoint'), LATCHED_QOS)
            setpoint.publish(Float64(data=0.1))
        try:
            deadline = time.monotonic() + timeout_s
            while sum(1 for v in _outputs(bus, kind) if v > 0.0) < len(FINGERS):
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError(f'{kind}: the outputs never came on')
                for pub in pubs:
                    pub.publish(Float64(data=4.0))
                executor.spin_once(timeout_sec=0.1)
            pidfd = os.pidfd_open(proc.pid)
            try:
                t_signal = time.monotonic()
                os.kill(proc.pid, signal.SIGKILL)
                select.select([pidfd], [], [], 10.0)
                t_dead = time.monotonic()
                limit = t_dead + 5.0
                while any(_outputs(bus, kind)) and time.monotonic() < limit:
                    pass
                t_zero = time.monotonic()
            finally:
                os.close(pidfd)
            if any(_outputs(bus, kind)):
                raise RuntimeError(f'{kind}: outputs not at 0 5 s after the death')
            return t_zero - t_signal, max(t_zero - t_dead, 0.0)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            for pub in pubs + ([setpoint] if setpoint else []):
                node.destroy_publisher(pub)


def run(repeats=20, kinds=KINDS, namespace=DEFAULT_NAMESPACE):
    """
    Return ``{kind: {'from_signal_s': [...], 'from_death_s': [...], summary...}}``.

    :param namespace: the hand namespace every driver is started in.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(context=context)
    node = Node('guardian_bench', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    result = {}
    try:
        with tempfile.TemporaryDirectory() as workdir:
            for kind in kinds:
                times = [kill_once(node, executor, kind, workdir, namespace=namespace)
                         for _ in range(repeats)]
                sig = [t[0] for t in times]
                death = [t[1] for t in times]
                result[kind] = {
                    'repeats': repeats, 'from_signal_s': sig, 'from_death_s': death,
                    'worst_from_signal_ms': 1e3 * max(sig),
                    'median_from_signal_ms': 1e3 * statistics.median(sig),
                    'worst_from_death_ms': 1e3 * max(death),
                    'median_from_death_ms': 1e3 * statistics.median(death)}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return result


def format_table(result):
    """Return the figures as a Markdown table."""
    lines = ['| driver | kills | death to 0 V, median / worst | SIGKILL sent to 0 V, '
             'median / worst |', '|---|---|---|---|']
    for kind, r in result.items():
        lines.append(f'| {kind} | {r["repeats"]} | {r["median_from_death_ms"]:.2f} / '
                     f'{r["worst_from_death_ms"]:.2f} ms | {r["median_from_signal_ms"]:.2f} / '
                     f'{r["worst_from_signal_ms"]:.2f} ms |')
    return '\n'.join(lines)


def main(argv=None):
    """Run the benchmark and print its table; exit 1 when a case missed 50 ms."""
    parser = argparse.ArgumentParser(description='SIGKILL each muscle driver; time 0 V.')
    parser.add_argument('--repeats', type=int, default=20)
    parser.add_argument('--kind', action='append', choices=KINDS)
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                        help='the hand namespace the drivers run in')
    parser.add_argument('--json', help='also write the figures here')
    opts = parser.parse_args(argv)
    result = run(opts.repeats, opts.kind or KINDS, check_namespace(opts.namespace))
    print(format_table(result))
    if opts.json:
        Path(opts.json).write_text(json.dumps(result, indent=1), encoding='utf-8')
    return 0 if all(r['worst_from_death_ms'] <= 50.0 for r in result.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
