"""
A plain rclpy planner on a composed sim hand whose pipeline is watched from the start.

No part of the package's client: one JointState publisher with the default QoS and one
``<ns>/force_status`` reader, as a new user's planner would have; the forces are read
noise-free on the sim bus, as a probe on the muscle would read them.
"""

from contextlib import contextmanager
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from module_hand import composed_hand, domain_context, hand_environment
from pipeline_watch import PipelineWatch
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from conftest import CONFIG, spin_until
from tcp_muscle_control.client import FingerStatus
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import STATUS_SUB_QOS
from tcp_muscle_control.params.controller import load_finger_config
from tcp_muscle_control.sim.sim_bus import SimBus


class Planner:
    """A planner with nothing of the package's client: a publisher and a status reader."""

    def __init__(self, context, bus, watch):
        self.node = Node('step_down_planner', context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(self.node)
        self.bus = bus
        self.watch = watch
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
        now = time.monotonic()
        self.trace.append((now, {f: self.bus.true_force(f) for f in FINGERS}))
        self.watch.look(self.bus, now)
        return True

    def spin_until(self, predicate, timeout_s):
        return spin_until(self.exe, lambda: self._spin_once() and predicate(), timeout_s,
                          0.0)

    def settled_at(self, target_n):
        return self.targets(target_n) and all(self.status[f].settled for f in FINGERS)

    def targets(self, target_n):
        return all(f in self.status and self.status[f].target_n is not None
                   and abs(self.status[f].target_n - target_n) < 1e-9 for f in FINGERS)

    def command(self, target_n, timeout_s=30.0):
        """
        Send ``target_n`` to every finger until each reports it; return when first sent.

        A volatile message reaches only the readers matched when it is sent, and the
        controllers' readers match one by one: it is sent again each second until every
        finger's status names the target (the same setpoint again changes nothing else).
        """
        assert self.spin_until(lambda: self.pub.get_subscription_count() > 0, 60.0), \
            'no controller reads /hand/force_setpoints'
        msg = JointState(name=list(FINGERS), effort=[target_n] * len(FINGERS))
        msg.header.stamp = self.node.get_clock().now().to_msg()
        first = time.monotonic()
        while not self.targets(target_n):
            assert time.monotonic() - first < timeout_s, f'not every finger took {target_n}'
            self.pub.publish(msg)
            self.spin_until(lambda: self.targets(target_n), 1.0)
        return first


@contextmanager
def planned_hand(directory, ros_args=()):
    """Yield a :class:`Planner` on a composed hand (logs in ``directory``), watched."""
    name = f'test_step_down_{uuid.uuid4().hex[:8]}'
    # Before the hand: the emulators stamp their conversions and updates from their start.
    watch = PipelineWatch(name, FINGERS, load_finger_config(CONFIG, 'index').period_s)
    try:
        with hand_environment() as env, \
                composed_hand(env, directory, '', ros_args, bus=name) as proc, \
                domain_context(env) as context:
            bus = SimBus(proc.bus)
            assert spin_until(SingleThreadedExecutor(context=context),
                              lambda: bus.sim_seq > 0, 60.0), 'the simulator did not start'
            p = Planner(context, bus, watch)
            p.log_path = proc.log_path
            yield p
            p.node.destroy_node()
            bus.close()
    finally:
        watch.close()
