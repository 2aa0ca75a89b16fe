"""
The composed hand's control loop thread (nodes/control_loop.py) with real nodes in-process.

* With the executor blocked for 1 s in a service callback, samples keep being read, stepped
  and answered by DAC words, and no finger goes stale.
* A parameter change, an e-stop and a setpoint arriving from another thread while the loop
  steps are applied between two steps, never during one (1000 repetitions).
* A 50 ms stall of the loop at 80 samples/s is counted as an overrun, reported on
  /diagnostics, and no sample read before the stall is published after it.
* Tare works under the default executor; a parameter change the loop cannot take is refused
  whole.
* /diagnostics comes from a thread of its own, with no node of the hand spun, and reports a
  loop that has died at ERROR after writing 0 to every channel.
"""

from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger
import yaml

from conftest import call_service, CONFIG, spin_until, wait_until
from tcp_muscle_control.bench.pipeline import overlay_params, PipelineCase
from tcp_muscle_control.bench.spinner import ThreadSpinner
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.hand import Hand

INDEX_CHANNEL = FINGERS.index('index')


@pytest.fixture
def context_80sps(domain_id, tmp_path, bus):
    """An rclpy context whose nodes get the hand config at 80 samples/s."""
    overlay = Path(tmp_path) / 'rate80.yaml'
    overlay.write_text(yaml.safe_dump(overlay_params(
        PipelineCase('hand', FINGERS, 80), bus.name)), encoding='utf-8')
    context = Context()
    rclpy.init(context=context, domain_id=domain_id, args=[
        'test', '--ros-args', '--params-file', str(CONFIG), '--params-file', str(overlay)])
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def client(rclpy_context):
    """A node of its own executor, to call the hand's services from the test thread."""
    node = rclpy.create_node('loop_test_client', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    node.spin = lambda predicate, timeout_s: spin_until(executor, predicate, timeout_s)
    yield node
    executor.shutdown()
    node.destroy_node()


@pytest.mark.dds
def test_samples_are_answered_while_the_executor_is_blocked(rclpy_context, bus, client):
    hand = Hand('sim', bus.name, context=rclpy_context, fingers=('index',))
    seen = {}

    def stall(request, response):
        seen['start'] = (bus.conversions('index'), bus.dac_writes(INDEX_CHANNEL))
        time.sleep(1.0)
        seen['end'] = (bus.conversions('index'), bus.dac_writes(INDEX_CHANNEL))
        response.success = True
        return response

    staller = rclpy.create_node('staller', context=rclpy_context)
    staller.create_service(Trigger, 'stall', stall)
    spinner = ThreadSpinner(rclpy_context, hand.nodes + [staller])
    try:
        assert wait_until(lambda: hand.loop.rounds >= 3)
        assert call_service(client, client.spin, Trigger, '/stall', Trigger.Request()).success
        conversions = seen['end'][0] - seen['start'][0]
        writes = seen['end'][1] - seen['start'][1]
        # 1 s at T = 0.2 s: five rounds; the index finger's every sample is answered.
        assert conversions >= 3, seen
        assert writes >= conversions - 1, seen
        loop = hand.controllers['index'].loop
        assert loop.counts['stale_events'] == 0
        assert not loop.stale
    finally:
        spinner.close()
        staller.destroy_node()
        hand.shutdown()
    assert bus.dac_voltages() == [0.0] * 8


@pytest.mark.dds
def test_commands_are_applied_between_steps_never_during_one(context_80sps, bus):
    hand = Hand('sim', bus.name, context=context_80sps, fingers=('index',))
    node = hand.controllers['index']
    loop = node.loop
    state = {'in_step': False, 'steps': 0, 'overlaps': 0, 'calls': 0}
    on_sample = loop.on_sample

    def slow_step(*args, **kwargs):
        # Held for 1 ms, so a change that did not wait for the step would land inside it.
        state['in_step'] = True
        try:
            time.sleep(0.001)
            u = on_sample(*args, **kwargs)
            after_apply = (loop.estopped, loop.setpoint_n, loop.controller)
            time.sleep(0.0005)
            if (loop.estopped, loop.setpoint_n, loop.controller) != after_apply:
                state['overlaps'] += 1
            state['steps'] += 1
            return u
        finally:
            state['in_step'] = False

    def checked(method):
        def call(*args, **kwargs):
            state['calls'] += 1
            if state['in_step']:
                state['overlaps'] += 1
            return method(*args, **kwargs)
        return call

    loop.on_sample = slow_step
    # What the callbacks change: a parameter change is installed (validated before), then
    # taken at the next sample.
    for name in ('set_estop', 'set_setpoint', 'reconfigure', 'install'):
        setattr(loop, name, checked(getattr(loop, name)))
    # The handlers the command inputs call for each message taken (the executor's thread).
    estop, setpoint = node._on_estop, node._on_setpoint
    spinner = ThreadSpinner(context_80sps, hand.nodes)
    try:
        assert wait_until(lambda: state['steps'] >= 3)
        for i in range(1000):
            result = node.set_parameters([Parameter('tsk.kp', value=300.0 + i % 2)])[0]
            assert result.successful, result.reason
            estop(Bool(data=i % 2 == 0))
            setpoint(Float64(data=0.05))
        assert state['calls'] >= 3000
        assert state['overlaps'] == 0
        assert state['steps'] >= 3
        assert hand.loop.errors == 0, hand.loop.last_error
    finally:
        spinner.close()
        hand.shutdown()


@pytest.mark.dds
def test_a_stall_is_an_overrun_and_no_stale_sample_is_published(context_80sps, bus):
    hand = Hand('sim', bus.name, context=context_80sps, fingers=('index',))
    probe = rclpy.create_node('loop_probe', context=context_80sps)
    forces, reports = [], []
    probe.create_subscription(
        WrenchStamped, '/hand/index/force',
        lambda msg: forces.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9),
        qos_profile_sensor_data)

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name == '/hand/control_loop':
                reports.append({kv.key: kv.value for kv in status.values})
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    stall = {}
    start_round = hand.load_cell.start_round

    def stalled_round():
        if 'end' not in stall and hand.loop.rounds >= 20:
            stall['start'] = probe.get_clock().now().nanoseconds * 1e-9
            time.sleep(0.05)
            stall['end'] = probe.get_clock().now().nanoseconds * 1e-9
        return start_round()

    hand.load_cell.start_round = stalled_round
    spinner = ThreadSpinner(context_80sps, hand.nodes + [probe])
    try:
        assert wait_until(lambda: 'end' in stall and hand.loop.overruns >= 1)
        assert wait_until(lambda: any(int(r['overruns']) >= 1 for r in reports), 5.0)
        assert wait_until(lambda: any(t > stall['end'] for t in forces), 5.0)
        # Nothing read during the stall; the first sample after it was read after it.
        assert not [t for t in forces if stall['start'] < t < stall['end']]
        assert hand.controllers['index'].loop.counts['missed_samples'] >= 2
    finally:
        spinner.close()
        probe.destroy_node()
        hand.shutdown()


@pytest.mark.dds
def test_tare_and_a_refused_change_with_the_loop_thread(rclpy_context, bus, client):
    hand = Hand('sim', bus.name, context=rclpy_context, fingers=('index',))
    spinner = ThreadSpinner(rclpy_context, hand.nodes)
    driver = hand.load_cell
    try:
        bus.set_force('index', 0.0)
        answer = call_service(client, client.spin, Trigger, '/hand/index/tare',
                              Trigger.Request())
        assert answer.success, answer.message
        assert driver.get_parameter('index.offset_counts').value == pytest.approx(0.0, abs=2)
        # Both or neither: a period shorter than the data-ready wait is refused whole.
        result = driver.set_parameters_atomically([
            Parameter('sample_period_s', value=0.1), Parameter('tare_samples', value=5)])
        assert not result.successful
        assert hand.loop.sample_period_s == 0.2
        assert driver.get_parameter('tare_samples').value == 10
        result = driver.set_parameters_atomically([
            Parameter('sample_period_s', value=0.1),
            Parameter('data_ready_timeout_s', value=0.08)])
        assert result.successful, result.reason
        rounds = hand.loop.rounds
        assert wait_until(lambda: hand.loop.rounds >= rounds + 5, 5.0)
        assert hand.loop.sample_period_s == 0.1
    finally:
        spinner.close()
        hand.shutdown()


@pytest.mark.dds
def test_diagnostics_need_no_executor_and_report_a_dead_loop(rclpy_context, bus, client):
    hand = Hand('sim', bus.name, context=rclpy_context, fingers=('index',))
    reports = []
    client.create_subscription(DiagnosticArray, '/diagnostics', lambda msg: reports.extend(
        s for s in msg.status if s.name == '/hand/control_loop'), 10)
    try:
        # None of the hand's nodes is spun: the statuses come from the diagnostics thread.
        assert client.spin(lambda: len(reports) >= 2, 10.0), reports
        assert reports[-1].level == DiagnosticStatus.OK, reports[-1].message
        # The loop dies (not stopped by the hand) with a channel driven.
        assert hand.loop.stop()
        hand.dac.direct_command('index', Float64(data=1.0))
        assert bus.dac_voltage(INDEX_CHANNEL) > 0.0
        count = len(reports)
        assert client.spin(lambda: len(reports) > count, 10.0)
        assert reports[-1].level == DiagnosticStatus.ERROR
        assert reports[-1].message == 'control loop stopped: outputs at 0'
        assert bus.dac_voltages() == [0.0] * 8
    finally:
        hand.shutdown()
    assert not hand._diagnostics.alive
