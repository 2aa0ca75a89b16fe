"""
A flood on a command topic, for the pipeline benchmark's ``flood`` cases.

One publisher with the default QoS (``QoSProfile(depth=10)``, as ``ros2 topic pub`` uses)
sends ``std_msgs/Float64`` on a topic at a fixed rate for a fixed time, paced by the clock
(every due message is sent, in bursts when the process falls behind), and prints the count it
sent::

    python -m tcp_muscle_control.bench.flood /hand/index/force_setpoint 10000 10 0.05
"""

import sys
import time

import rclpy
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64

#: Printed once the publisher has matched a reader: the flood starts.
READY = 'flooding'


def flood(publisher, msg, rate_hz, seconds, clock=time.monotonic, pause=time.sleep):
    """Publish ``msg`` at ``rate_hz`` for ``seconds``; return how many were sent."""
    sent = 0
    start = clock()
    while True:
        elapsed = clock() - start
        if elapsed >= seconds:
            return sent
        due = min(int(elapsed * rate_hz) + 1, int(seconds * rate_hz))
        while sent < due:
            publisher.publish(msg)
            sent += 1
        pause(min(1.0 / rate_hz, 0.001))


def main(argv=None):
    """Flood ``topic`` at ``rate_hz`` for ``seconds`` with ``value``."""
    topic, rate_hz, seconds, value = (argv or sys.argv)[1:5]
    rclpy.init()
    node = rclpy.create_node('bench_flood')
    pub = node.create_publisher(Float64, topic, QoSProfile(depth=10))
    try:
        while pub.get_subscription_count() < 1:
            time.sleep(0.01)
        print(READY, flush=True)
        sent = flood(pub, Float64(data=float(value)), float(rate_hz), float(seconds))
        print(f'sent {sent} in {float(seconds):g} s', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
