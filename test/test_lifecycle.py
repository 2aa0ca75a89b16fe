"""
The drivers and controllers as managed nodes, driven over the lifecycle services a CLI calls.

Every node kind (the DAC and PWM drivers, the load-cell driver, a force controller) in this
process on a fresh Context, started with ``autostart`` false: it waits unconfigured with
nothing opened or driven, then walks configure, activate, deactivate, activate, deactivate,
cleanup, configure and shutdown through ``<node>/change_state`` (what ``ros2 lifecycle set``
calls), with ``<node>/get_state`` after each; a transition the state does not allow is
refused. A configure that fails on a bad parameter leaves the node unconfigured with the
reason on ``/diagnostics``.
"""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64

from conftest import call_service, spin_until
from tcp_muscle_control.hw.tlv5628 import CHANNELS
from tcp_muscle_control.nodes.common import COMMAND_QOS
from tcp_muscle_control.sim.sim_bus import SimBus

pytestmark = pytest.mark.dds

NS = '/lc'
STALE_V = 0.7


@pytest.fixture
def bus(domain_id):
    with SimBus.for_test(f'lifecycle{domain_id}') as handle:
        for channel in range(CHANNELS):
            handle.set_dac_voltage(channel, STALE_V)
        yield handle


class Rig:
    """The node under test and a client node, spun by one executor."""

    def __init__(self, context, node):
        self.node = node
        self.client = Node('lifecycle_client', namespace=NS, context=context)
        self.exe = SingleThreadedExecutor(context=context)
        self.exe.add_node(node)
        self.exe.add_node(self.client)
        self.diagnostics = {}
        self.client.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg):
        for st in msg.status:
            self.diagnostics[st.name] = (st.message, {kv.key: kv.value for kv in st.values})

    def spin(self, predicate, timeout_s=10.0):
        return spin_until(self.exe, predicate, timeout_s, 0.02)

    def state(self):
        name = self.node.get_fully_qualified_name()
        return call_service(self.client, self.spin, GetState, f'{name}/get_state',
                            GetState.Request()).current_state.label

    def change(self, transition_id):
        name = self.node.get_fully_qualified_name()
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return call_service(self.client, self.spin, ChangeState, f'{name}/change_state',
                            request).success

    def close(self):
        self.exe.remove_node(self.node)
        self.exe.remove_node(self.client)
        self.node.destroy_node()
        self.client.destroy_node()


def _dac(context, bus):
    from tcp_muscle_control.nodes.dac_driver import DacDriverNode
    return DacDriverNode(context=context, namespace=NS, parameter_overrides=[
        Parameter('sim_bus', value=bus.name), Parameter('autostart', value=False)])


def _pwm(context, bus):
    from tcp_muscle_control.nodes.pwm_driver import PwmDriverNode
    return PwmDriverNode(context=context, namespace=NS, parameter_overrides=[
        Parameter('sim_bus', value=bus.name), Parameter('autostart', value=False)])


def _load_cell(context, bus):
    from tcp_muscle_control.nodes.load_cell_driver import LoadCellDriver
    return LoadCellDriver(context=context, namespace=NS, parameter_overrides=[
        Parameter('sim_bus', value=bus.name), Parameter('autostart', value=False)])


def _controller(context, bus, **params):
    from tcp_muscle_control.nodes.force_controller import ForceControllerNode
    return ForceControllerNode(context=context, namespace=f'{NS}/index', parameter_overrides=[
        Parameter('autostart', value=False)] + [Parameter(k, value=v)
                                                for k, v in params.items()])


class Probe:
    """What a node kind does in each state, seen from outside."""

    def __init__(self, rig, kind, bus):
        self.rig, self.kind, self.bus = rig, kind, bus
        self.seen = []
        client = rig.client
        if kind in ('dac', 'pwm'):
            self.pub = client.create_publisher(Float64, f'{NS}/index/voltage_squared',
                                               COMMAND_QOS)
        elif kind == 'load_cell':
            client.create_subscription(WrenchStamped, f'{NS}/index/force',
                                       lambda m: self.seen.append(m), qos_profile_sensor_data)
        else:
            client.create_subscription(Float64, f'{NS}/index/voltage_squared',
                                       lambda m: self.seen.append(m.data), COMMAND_QOS)
            self.force = client.create_publisher(WrenchStamped, f'{NS}/index/force',
                                                 qos_profile_sensor_data)
            self.setpoint = client.create_publisher(Float64, f'{NS}/index/force_setpoint',
                                                    COMMAND_QOS)

    def output(self):
        """The index channel's output: DAC volts, PWM duty; None for the other kinds."""
        if self.kind == 'dac':
            return self.bus.dac_voltage(1)
        if self.kind == 'pwm':
            return self.bus.pwm_duty(1)
        return None

    def drives(self):
        """Send the node its input; return True when it acts on it (drives, publishes)."""
        rig = self.rig
        self.seen.clear()
        if self.kind in ('dac', 'pwm'):
            rig.spin(lambda: self.pub.get_subscription_count() > 0, 5.0)
            self.pub.publish(Float64(data=4.0))
            return rig.spin(lambda: (self.output() or 0.0) > 0.0, 2.0)
        if self.kind == 'load_cell':
            return rig.spin(lambda: len(self.seen) > 0, 2.0)
        rig.spin(lambda: self.setpoint.get_subscription_count() > 0, 5.0)
        self.setpoint.publish(Float64(data=0.05))
        rig.spin(lambda: False, 0.1)
        for _ in range(10):
            msg = WrenchStamped()
            msg.header.stamp = rig.client.get_clock().now().to_msg()
            self.force.publish(msg)
            if rig.spin(lambda: any(v > 0.0 for v in self.seen), 0.2):
                return True
        return False


KINDS = {'dac': _dac, 'pwm': _pwm, 'load_cell': _load_cell, 'controller': _controller}


@pytest.mark.parametrize('kind', list(KINDS))
def test_every_transition_over_the_lifecycle_services(rclpy_context, bus, kind):
    rig = Rig(rclpy_context, KINDS[kind](rclpy_context, bus))
    probe = Probe(rig, kind, bus)
    try:
        assert rig.state() == 'unconfigured'
        # Nothing opened, nothing driven: the stale output is untouched.
        if kind == 'dac':
            assert bus.dac_voltages() == [STALE_V] * CHANNELS
        assert not rig.change(Transition.TRANSITION_ACTIVATE), 'activate from unconfigured'
        assert rig.change(Transition.TRANSITION_CONFIGURE) and rig.state() == 'inactive'
        if kind == 'dac':
            assert bus.dac_voltages() == [0.0] * CHANNELS   # opened in its safe state
        assert not probe.drives(), 'an inactive node acted on its input'
        assert rig.change(Transition.TRANSITION_ACTIVATE) and rig.state() == 'active'
        assert probe.drives(), 'an active node did not act on its input'
        assert rig.change(Transition.TRANSITION_DEACTIVATE) and rig.state() == 'inactive'
        if probe.output() is not None:
            assert probe.output() == 0.0   # at once, in the transition
        assert not probe.drives()
        assert rig.node.ignored_inactive or kind == 'load_cell'
        assert rig.change(Transition.TRANSITION_ACTIVATE) and probe.drives()
        assert rig.change(Transition.TRANSITION_DEACTIVATE)
        assert rig.change(Transition.TRANSITION_CLEANUP) and rig.state() == 'unconfigured'
        if kind in ('dac', 'pwm'):
            assert rig.node.device is None and rig.node.guardian is None
        assert not rig.change(Transition.TRANSITION_DEACTIVATE), 'deactivate unconfigured'
        assert rig.change(Transition.TRANSITION_CONFIGURE) and rig.state() == 'inactive'
        assert rig.change(Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert rig.state() == 'finalized'
        if kind in ('dac', 'pwm'):
            assert rig.node.device is None and probe.output() == 0.0
    finally:
        rig.close()


def test_a_configure_that_fails_on_a_bad_parameter_leaves_the_node_unconfigured(
        rclpy_context, bus):
    # An MPC prediction model that is not stable: a cross-field rule of configure.
    rig = Rig(rclpy_context, _controller(rclpy_context, bus, **{'mpc.model.a_d': [1.5]}))
    try:
        assert not rig.change(Transition.TRANSITION_CONFIGURE)
        assert rig.state() == 'unconfigured'
        name = rig.node.get_fully_qualified_name()
        assert rig.spin(lambda: name in rig.diagnostics, 5.0)
        message, values = rig.diagnostics[name]
        assert 'configure failed' in message and 'mpc.model' in values['configure_failure']
        assert values['lifecycle_state'] == 'unconfigured'
        good = Parameter('mpc.model.a_d', value=[0.5])
        assert rig.node.set_parameters([good])[0].successful
        assert rig.change(Transition.TRANSITION_CONFIGURE) and rig.state() == 'inactive'
    finally:
        rig.close()


def _silent_dac(context, bus):
    from tcp_muscle_control.nodes.dac_driver import DacDriverNode
    return DacDriverNode(context=context, namespace=NS, parameter_overrides=[
        Parameter('sim_bus', value=bus.name), Parameter('autostart', value=False),
        Parameter('command_timeout_s', value=0.3)])


def _silent_controller(context, bus):
    return _controller(context, bus, stale_timeout_periods=2)


@pytest.mark.parametrize('kind, make', [('dac', _silent_dac), ('controller', _silent_controller)])
def test_an_inactive_node_reports_no_timeout_of_the_inputs_it_drops(rclpy_context, bus, kind,
                                                                    make):
    # `ros2 lifecycle set ... deactivate`, then `activate` later: the inputs dropped meanwhile
    # are no command timeout (ERROR per channel) and no stale load cell (ERROR), during the
    # pause or at the activation; the watchdogs still catch silence after it.
    rig = Rig(rclpy_context, make(rclpy_context, bus))
    probe = Probe(rig, kind, bus)
    node = rig.node

    def late():
        if kind == 'dac':
            return [f for f, ch in node.supervisor.channels.items() if ch.timed_out]
        return node.loop.counts['stale_events']

    def silent_for(seconds):
        start = rig.client.get_clock().now().nanoseconds
        rig.spin(lambda: rig.client.get_clock().now().nanoseconds - start > seconds * 1e9,
                 seconds + 5.0)

    try:
        assert rig.change(Transition.TRANSITION_CONFIGURE)
        assert rig.change(Transition.TRANSITION_ACTIVATE) and probe.drives()
        timeout_s = 0.3 if kind == 'dac' else node.loop.stale_timeout_s
        assert rig.change(Transition.TRANSITION_DEACTIVATE)
        assert not late()
        # The node's own watchdog timer runs meanwhile, for three timeouts.
        silent_for(3 * timeout_s)
        assert not late(), f'{kind}: a timeout while inactive'
        assert rig.change(Transition.TRANSITION_ACTIVATE)
        silent_for(0.5 * timeout_s)
        assert not late(), f'{kind}: a timeout at the activation'
        # The watchdogs still work: input once, then silence.
        assert probe.drives()
        assert rig.spin(lambda: late(), 10 * timeout_s + 5.0), f'{kind}: no timeout'
    finally:
        rig.close()
