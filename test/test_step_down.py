"""
Lowering a grip at the shipped defaults: the composed sim hand, every finger 90 -> 30 mN.

A plain rclpy planner (one JointState publisher with the default QoS, one ``force_status``
reader) steps the five fingers of the composed ``hand`` (config/hbs2_hand.yaml, sim backend)
to 90 mN, waits until they report settled, and lowers them to 30 mN. An object held at
30 mN must not slip on the way: no finger's force, read noise-free on the sim bus as a probe
on the muscle would, goes below 29 mN, and every finger settles at 30 mN. How long it takes
against the cooling bound belongs to the bench (``make bench``, doc/performance.md); the
time is printed here, not asserted.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray
from module_hand import composed_hand, domain_context, hand_environment
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from conftest import spin_until
from tcp_muscle_control.client import FingerStatus
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import STATUS_SUB_QOS
from tcp_muscle_control.sim.sim_bus import SimBus

pytestmark = pytest.mark.system

HIGH_N = 0.090
LOW_N = 0.030
FLOOR_N = 0.029
BAND_N = 0.002


class Planner:
    """A planner with nothing of the package's client: a publisher and a status reader."""

    def __init__(self, context, bus):
        self.node = Node('step_down_planner', context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self.node)
        self.bus = bus
        self.status = {}
        self.trace = []
        self.pub = self.node.create_publisher(JointState, '/hand/force_setpoints', 10)
        self.node.create_subscription(DiagnosticArray, '/hand/force_status', self._on_status,
                                      STATUS_SUB_QOS)

    def _on_status(self, msg):
        for st in msg.status:
            status = FingerStatus.from_msg(st)
            self.status[status.finger] = status

    def _spin_once(self):
        self.exe.spin_once(timeout_sec=0.02)
        self.trace.append((time.monotonic(), {f: self.bus.true_force(f) for f in FINGERS}))
        return True

    def spin_until(self, predicate, timeout_s):
        return spin_until(self.exe, lambda: self._spin_once() and predicate(), timeout_s,
                          0.0)

    def settled_at(self, target_n):
        return all(f in self.status and self.status[f].target_n is not None
                   and abs(self.status[f].target_n - target_n) < 1e-9
                   and self.status[f].settled for f in FINGERS)

    def command(self, target_n):
        """Send ``target_n`` to every finger once they hear the planner; return when sent."""
        assert self.spin_until(lambda: self.pub.get_subscription_count() > 0, 60.0), \
            'no controller reads /hand/force_setpoints'
        msg = JointState(name=list(FINGERS), effort=[target_n] * len(FINGERS))
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
        return time.monotonic()


@pytest.fixture(scope='module')
def planner(tmp_path_factory):
    with hand_environment() as env, \
            composed_hand(env, tmp_path_factory.mktemp('step_down'), 'test_step_down') as proc, \
            domain_context(env) as context:
        bus = SimBus(proc.bus)
        assert spin_until(SingleThreadedExecutor(context=context),
                          lambda: bus.sim_seq > 0, 60.0), 'the simulator did not start'
        p = Planner(context, bus)
        p.log_path = proc.log_path
        yield p
        p.node.destroy_node()
        bus.close()


def test_every_finger_lowered_90_to_30_mn_stays_above_29_mn(planner):
    planner.command(HIGH_N)
    assert planner.spin_until(lambda: planner.settled_at(HIGH_N), 60.0), \
        f'not settled at 90 mN: {planner.status}\n{planner.log_path.read_text()[-3000:]}'
    start = planner.command(LOW_N)
    assert planner.spin_until(lambda: planner.settled_at(LOW_N), 40.0), \
        f'not settled at 30 mN: {planner.status}'
    after = [(t - start, f) for t, f in planner.trace if t >= start]
    for finger in FINGERS:
        lowest = min(f[finger] for _, f in after)
        outside = [t for t, f in after if abs(f[finger] - LOW_N) > BAND_N]
        print(f'{finger}: lowest {1000 * lowest:.2f} mN, within 2 mN of 30 mN after '
              f'{outside[-1] if outside else 0.0:.2f} s')
        assert lowest >= FLOOR_N, f'{finger} fell to {1000 * lowest:.2f} mN'
