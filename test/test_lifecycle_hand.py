"""
A bring-up holds the muscles at 0 V without killing the graph: lifecycle on the running hand.

The composed ``hand`` and the same graph as separate processes (one of each for the module),
index holding 60 mN: ``<ns>/dac_driver`` deactivated over its ``change_state`` service is at
0 V when the service answers and stays there while the controller keeps commanding; activated
again, index comes back to 60 mN with no more overshoot than the controller's own step from
0 N to 60 mN had. The controller, deactivated, commands 0 and says why on ``force_status``;
``hand --autostart false`` starts with every managed node unconfigured and no output driven.
"""

import signal
import subprocess
import sys

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64
from test_command_qos import Hand, NODES, NS, settled_at

from conftest import call_service, CONFIG, REPO, spin_until
from tcp_muscle_control import contract
from tcp_muscle_control.client import HandClient
from tcp_muscle_control.contract_ros import profile
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.sim.sim_bus import SimBus

pytestmark = pytest.mark.system

TARGET_N = 0.06
INDEX_CHANNEL = FINGERS.index('index')


@pytest.fixture(scope='module', params=('composed', 'separate'))
def hand(request, tmp_path_factory):
    h = Hand(request.param, tmp_path_factory.mktemp(f'lifecycle_{request.param}'))
    try:
        assert h.spin_until(lambda: 'index' in h.status and h.driver_diag('estop') is not None,
                            60.0), f'the hand did not come up\n{h.logs()}'
        h.sim = SimBus(h.bus)
        yield h
        h.sim.close()
    finally:
        h.close()


def change(hand, node, transition_id):
    request = ChangeState.Request(transition=Transition(id=transition_id))
    return call_service(hand.node, hand.spin_until, ChangeState, f'{NS}/{node}/change_state',
                        request).success


def state(hand, node):
    return call_service(hand.node, hand.spin_until, GetState, f'{NS}/{node}/get_state',
                        GetState.Request()).current_state.label


def step_to(hand, pub, target_n, forces):
    """Command ``target_n`` and record the forces until settled on it."""
    pub.publish(Float64(data=target_n))

    def settled():
        st = hand.status.get('index')
        if st is not None and st.force_n is not None:
            forces.append(st.force_n)
        return settled_at(hand, 'index', target_n)
    assert hand.spin_until(settled, 30.0), f'{hand.status["index"]}\n{hand.logs()}'


def test_deactivated_driver_holds_0_v_and_activation_resumes_without_windup(hand):
    pub = hand.node.create_publisher(Float64, f'{NS}/index/force_setpoint',
                                     profile(contract.DEFAULT))
    client = HandClient(hand.node, namespace=NS)
    try:
        assert hand.spin_until(lambda: pub.get_subscription_count() >= 2, 10.0)
        first = []
        step_to(hand, pub, 0.0, [])
        step_to(hand, pub, TARGET_N, first)
        own_overshoot = max(first) - TARGET_N
        assert state(hand, 'dac_driver') == 'active'
        assert change(hand, 'dac_driver', Transition.TRANSITION_DEACTIVATE)
        # Zeroed in the transition itself, before the service answered.
        assert hand.sim.dac_voltage(INDEX_CHANNEL) == 0.0
        # Held: the controller goes on commanding, nothing reaches the chip.
        held = []
        hand.spin_until(lambda: held.append(hand.sim.dac_voltage(INDEX_CHANNEL)) and False, 1.5)
        assert max(held) == 0.0
        assert hand.spin_until(
            lambda: hand.driver_diag('lifecycle_state') == 'inactive'
            and int(hand.driver_diag('ignored_inactive') or 0) > 0, 5.0), hand.diagnostics
        # A planner's wait_ready names the node that holds it.
        assert hand.spin_until(lambda: f'{NS}/dac_driver is inactive'
                               in client.not_ready(['index']), 5.0), client.not_ready(['index'])
        assert change(hand, 'dac_driver', Transition.TRANSITION_ACTIVATE)
        again = []
        step_to(hand, pub, TARGET_N, again)
        print(f'overshoot: own step {own_overshoot * 1e3:.2f} mN, after activation '
              f'{(max(again) - TARGET_N) * 1e3:.2f} mN')
        assert max(again) - TARGET_N <= max(own_overshoot, 0.0) + 0.002
        # The controller, deactivated: force_status says why it does not regulate.
        assert change(hand, 'index/force_controller', Transition.TRANSITION_DEACTIVATE)
        assert hand.spin_until(lambda: hand.status['index'].mode == 'inactive', 5.0), \
            hand.status['index']
        assert change(hand, 'index/force_controller', Transition.TRANSITION_ACTIVATE)
        assert hand.spin_until(lambda: hand.status['index'].mode != 'inactive', 5.0)
        assert hand.spin_until(lambda: client.ready(['index']), 5.0), client.not_ready(['index'])
    finally:
        client.destroy()
        hand.node.destroy_publisher(pub)


def test_autostart_false_waits_unconfigured_and_drives_nothing(tmp_path, ros_env, domain_id):
    bus = f'lc_autostart_{tmp_path.name[-6:]}'
    with SimBus.for_test(bus) as sim:
        for channel in range(8):
            sim.set_dac_voltage(channel, 0.7)
        log = open(tmp_path / 'hand.log', 'w+b')
        proc = subprocess.Popen(
            [sys.executable, '-m', f'{NODES}.hand', '--sim-bus', sim.name, '--fingers', 'index',
             '--autostart', 'false', '--params-file', str(CONFIG)],
            env=ros_env, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
        try:
            context = Context()
            rclpy.init(context=context, domain_id=domain_id)
            node = Node('autostart_probe', context=context)
            exe = SingleThreadedExecutor(context=context)
            exe.add_node(node)

            def spin(predicate, timeout_s):
                return spin_until(exe, predicate, timeout_s, 0.02)
            try:
                for name in ('dac_driver', 'load_cell_driver', 'index/force_controller'):
                    answer = call_service(node, spin, GetState, f'{NS}/{name}/get_state',
                                          GetState.Request(), timeout_s=60.0)
                    assert answer.current_state.label == 'unconfigured', name
                # Nothing was opened: the stale voltages are untouched.
                assert sim.dac_voltages() == [0.7] * 8
                request = ChangeState.Request(
                    transition=Transition(id=Transition.TRANSITION_CONFIGURE))
                assert call_service(node, spin, ChangeState, f'{NS}/dac_driver/change_state',
                                    request).success
                assert sim.dac_voltages() == [0.0] * 8
            finally:
                node.destroy_node()
                rclpy.try_shutdown(context=context)
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(20.0)
            log.close()
        assert proc.returncode == 0, (tmp_path / 'hand.log').read_text()
