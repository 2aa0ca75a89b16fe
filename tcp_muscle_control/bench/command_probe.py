"""
A planner that times its commands: publishes V**2 commands and prints when it sent each.

    python -m tcp_muscle_control.bench.command_probe --count 200 --period-s 0.05

For :mod:`tcp_muscle_control.bench.hosts`: a plain rclpy node on rmw's default QoS, as a
planner is, publishes ``<ns>/<finger>/voltage_squared`` (the muscle driver writes the DAC as
each arrives). It first sends until the driver's ``applied_voltage_squared`` shows one (the
driver hears it, the link is up), then sends ``--count`` commands ``--period-s`` apart,
alternating between two values, stamping each with CLOCK_MONOTONIC just before its publish,
then 0 V**2. It prints one JSON line: ``{"published_ns": [...], "warmup_s": ...}``.
"""

import argparse
import json
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64

from tcp_muscle_control import contract
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE, finger_topic


def build_parser():
    parser = argparse.ArgumentParser(prog='command_probe', description=__doc__.split('\n')[1])
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE)
    parser.add_argument('--finger', default='thumb')
    parser.add_argument('--count', type=int, default=200)
    parser.add_argument('--period-s', type=float, default=0.05)
    parser.add_argument('--values', type=float, nargs=2, default=(1.0, 2.0))
    parser.add_argument('--warmup-timeout-s', type=float, default=60.0)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    rclpy.init()
    node = Node('command_probe')
    try:
        pub = node.create_publisher(
            Float64, finger_topic(args.namespace, args.finger, 'voltage_squared'),
            QoSProfile(depth=10))
        applied = []
        node.create_subscription(
            Float64, finger_topic(args.namespace, args.finger, 'applied_voltage_squared'),
            lambda msg: applied.append(msg.data),
            profile(contract.endpoint('applied_voltage_squared').writer))
        start = time.monotonic()
        deadline = start + args.warmup_timeout_s
        while not any(v > 0.0 for v in applied):
            if time.monotonic() > deadline:
                print(json.dumps({'error': 'the driver never applied a command'}), flush=True)
                return 1
            pub.publish(Float64(data=args.values[0]))
            rclpy.spin_once(node, timeout_sec=0.1)
        warmup_s = time.monotonic() - start
        published = []
        for i in range(args.count):
            due = time.monotonic() + args.period_s
            published.append(time.monotonic_ns())
            pub.publish(Float64(data=args.values[i % 2]))
            while (left := due - time.monotonic()) > 0.0:
                rclpy.spin_once(node, timeout_sec=left)
        pub.publish(Float64(data=0.0))
        pub.wait_for_all_acked(Duration(seconds=2.0))
        print(json.dumps({'published_ns': published, 'warmup_s': warmup_s}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
