"""The muscle simulator: the pure plant, the node alone, and the node closing the sim loop."""

import math
import signal
import time

from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64
import yaml

from conftest import CONFIG, spin_until
from tcp_muscle_control.control.model import TABLE2_A_C, TABLE2_B_C
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.nodes.muscle_sim import MuscleSim
from tcp_muscle_control.params.load_cell import DEFAULT_SCALE_N_PER_COUNT
from tcp_muscle_control.sim.muscle_plant import FingerPlant, HandPlant
from tcp_muscle_control.sim.thermal_plant import ThermalHandPlant

SIM = 'tcp_muscle_control.nodes.muscle_sim'
DRIVER = 'tcp_muscle_control.nodes.load_cell_driver'
# A fast muscle for the process tests (time constant 0.2 s) so they settle in a second.
FAST_A_C, FAST_B_C = -5.0, 0.1


def plant(step_s=0.01, gain=4.0, offset_v=0.0, **kwargs):
    fingers = {f: FingerPlant(i, AmplifierCalibration(gain, offset_v), TABLE2_A_C, TABLE2_B_C)
               for i, f in enumerate(FINGERS)}
    return HandPlant(fingers, step_s, **kwargs)


def step_response(a_c, b_c, u, t_s):
    """The continuous first-order step response, N."""
    return -b_c / a_c * u * (1.0 - math.exp(a_c * t_s))


@pytest.mark.unit
def test_plant_matches_the_continuous_model_at_every_step():
    hand = plant(step_s=0.01)
    volts = [0.5, 1.0, 1.5, 2.0, 2.5, 0.0, 0.0, 0.0]
    for n in range(1, 501):
        hand.step(volts)
        if n % 50 == 0:
            for i, finger in enumerate(FINGERS):
                u = (4.0 * volts[i]) ** 2
                assert hand.true_force(finger) == pytest.approx(
                    step_response(TABLE2_A_C, TABLE2_B_C, u, n * 0.01), rel=1e-9, abs=1e-12)
                assert hand.muscle_v[finger] == pytest.approx(4.0 * volts[i])


@pytest.mark.unit
def test_amplifier_offset_floor_and_supply_rail():
    hand = plant(gain=4.0, offset_v=-0.7, supply_v=9.0)
    assert hand.muscle_volts('thumb', 0.1) == 0.0  # below the Darlington drop
    assert hand.muscle_volts('thumb', 1.0) == pytest.approx(3.3)
    assert hand.muscle_volts('thumb', 2.49) == 9.0  # clipped at the rail
    assert hand.muscle_volts('thumb', float('nan')) == 0.0


@pytest.mark.unit
def test_disturbance_shifts_the_mean_force_by_half_its_magnitude():
    dist = 0.05
    hand = plant(step_s=0.2, disturbance_n=dist, disturbance_hold_s=0.2,
                 rng=np.random.default_rng(1))
    clean = plant(step_s=0.2)
    volts = [1.0] * 8
    shifts = []
    for n in range(6000):
        hand.step(volts)
        clean.step(volts)
        if n > 200:  # past the transient (time constant 5.4 s)
            shifts.append(hand.true_force('index') - clean.true_force('index'))
    # Uniform on [-d, 0] has mean -d/2; a constant d shifts the steady state by exactly d.
    assert np.mean(shifts) == pytest.approx(-dist / 2.0, abs=0.1 * dist)
    assert max(shifts) < 0.0


@pytest.mark.unit
def test_noise_is_on_the_measurement_only():
    hand = plant(noise_n=0.004, rng=np.random.default_rng(2))
    clean = plant()
    volts = [1.0] * 8
    errors = []
    for _ in range(2000):
        hand.step(volts)
        clean.step(volts)
        assert hand.true_force('ring') == clean.true_force('ring')
        errors.append(hand.measured_force('ring') - hand.true_force('ring'))
    assert max(errors) <= 0.002 and min(errors) >= -0.002
    assert np.std(errors) == pytest.approx(0.004 / math.sqrt(12.0), rel=0.1)


@pytest.mark.unit
def test_disturbance_draw_is_held_for_the_control_period():
    hand = plant(step_s=0.01, disturbance_n=0.05, disturbance_hold_s=0.2,
                 rng=np.random.default_rng(3))
    draws = []
    for _ in range(100):
        hand.step([0.0] * 8)
        draws.append(hand.disturbance['middle'])
    assert len(set(draws)) == 5  # 1 s of 0.01 s steps, one draw per 0.2 s


def overlay(path, node, **params):
    tree = {}
    for name, value in params.items():
        *parents, leaf = name.split('.')
        branch = tree
        for key in parents:
            branch = branch.setdefault(key, {})
        branch[leaf] = value
    path.write_text(yaml.safe_dump({node: {'ros__parameters': tree}}))
    return str(path)


def start_sim(processes, bus, tmp_path, **params):
    extra = overlay(tmp_path / 'sim.yaml', '/hand/muscle_sim', sim_bus=bus.name, **params)
    return processes.start(SIM, '--params-file', str(CONFIG), '--params-file', extra)


class Probe:
    """Subscribes to true_force and force of every finger in the test process."""

    def __init__(self, context):
        self.node = Node('muscle_sim_probe', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.true = {f: [] for f in FINGERS}
        self.force = {f: [] for f in FINGERS}
        for f in FINGERS:
            self.node.create_subscription(Float64, f'/hand/{f}/true_force',
                                          lambda m, f=f: self.true[f].append(m.data), 10)
            self.node.create_subscription(
                WrenchStamped, f'/hand/{f}/force',
                lambda m, f=f: self.force[f].append(m.wrench.force.z), qos_profile_sensor_data)

    def spin_until(self, predicate, timeout_s=20.0):
        return spin_until(self.executor, predicate, timeout_s)

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.mark.unit
def test_force_slopes_predict_the_next_step_of_both_plants():
    volts = [1.0, 0.5, 0.0, 1.2, 0.8, 0.0, 0.0, 0.0]
    linear = plant()
    linear.advance(0.3, volts)
    thermal = ThermalHandPlant(plant().fingers, 0.01)
    thermal.advance(0.3, volts)
    for hand in (linear, thermal):
        before = {f: hand.true_force(f) for f in FINGERS}
        slopes = hand.force_slopes(0.01, volts)
        hand.advance(0.01, volts)
        for finger in FINGERS:
            moved = hand.true_force(finger) - before[finger]
            assert before[finger] + slopes[finger] * 0.01 == pytest.approx(
                hand.true_force(finger), abs=1e-9 + 1e-6 * abs(moved))


@pytest.mark.unit
def test_the_bus_force_follows_its_slope_for_its_span_only(bus):
    bus.set_force('index', 0.05, slope_n_per_s=0.1, span_s=0.01, now_s=100.0)
    assert bus.force('index') == 0.05
    assert bus.force_at('index', 100.005) == pytest.approx(0.0505)
    assert bus.force_at('index', 101.0) == pytest.approx(0.051)
    assert bus.force_at('index', 99.0) == 0.05
    # A force written without a slope is read as written.
    bus.set_force('index', 0.02)
    assert bus.force_at('index') == 0.02


@pytest.mark.dds
def test_the_simulator_applies_a_dac_update_from_the_moment_it_was_written(
        bus, rclpy_context):
    sim = MuscleSim(on_demand=True, context=rclpy_context, parameter_overrides=[
        Parameter('sim_bus', value=bus.name)])
    try:
        t0 = time.monotonic()
        sim.advance(t0)
        channel = sim.plant.fingers['index'].channel
        # Written 0.3 s into a 0.5 s advance: the muscle is driven for 0.2 s of it.
        bus.set_dac_voltage(channel, 1.0, now_s=t0 + 0.3)
        sim.advance(t0 + 0.5)
        u = sim.plant.muscle_volts('index', 1.0) ** 2
        expected = step_response(TABLE2_A_C, TABLE2_B_C, u, 0.2)
        assert bus.true_force('index') == pytest.approx(expected, rel=1e-9)
        assert bus.true_force('thumb') == 0.0
    finally:
        sim.destroy_node()


@pytest.fixture
def probe(rclpy_context):
    p = Probe(rclpy_context)
    yield p
    p.close()


@pytest.mark.system
def test_sim_node_drives_forces_from_dac_voltages(processes, bus, probe, tmp_path):
    proc = start_sim(processes, bus, tmp_path, **{
        'index.model.a_c': FAST_A_C, 'index.model.b_c': FAST_B_C, 'index.channel': 6,
        'index.amplifier_gain': 3.0, 'ring.channel': 1})
    # true_force is published before the simulator's first step (zeros): wait for that
    # step too, the heartbeat, before asking whether the simulator is alive.
    assert probe.spin_until(lambda: all(probe.true[f] for f in FINGERS) and bus.sim_seq > 0), \
        processes.output(proc)
    seq = bus.sim_seq
    assert bus.sim_alive(max_age_s=5.0)
    dac_v = 1.2
    bus.set_dac_voltage(6, dac_v)
    expected = -FAST_B_C / FAST_A_C * (3.0 * dac_v) ** 2

    def settled():
        return probe.true['index'] and abs(probe.true['index'][-1] - expected) < 1e-4 * expected
    assert probe.spin_until(settled), probe.true['index'][-5:]
    rising = [f for f in probe.true['index'] if f > 0.0]
    assert all(b >= a - 1e-12 for a, b in zip(rising, rising[1:]))
    assert max(probe.true['index']) <= expected * (1 + 1e-9)
    # Noise is off: the load cell sees the true force. Other muscles are untouched (channel 1
    # is the ring finger's here, not the index finger's).
    assert bus.force('index') == bus.true_force('index') == pytest.approx(expected, rel=1e-4)
    assert all(bus.force(f) == 0.0 for f in ('thumb', 'middle', 'ring', 'little'))
    assert bus.sim_seq > seq
    assert processes.stop(proc, signal.SIGTERM) == 0, processes.output(proc)
    # The heartbeat stops with the process, so readers see the simulator is gone.
    last = bus.sim_seq
    probe.spin_until(lambda: False, timeout_s=0.2)
    assert bus.sim_seq == last


@pytest.mark.system
def test_sim_and_load_cell_driver_close_the_loop(processes, bus, probe, tmp_path):
    sim = start_sim(processes, bus, tmp_path, **{'middle.model.a_c': FAST_A_C,
                                                 'middle.model.b_c': FAST_B_C})
    drv_params = overlay(tmp_path / 'drv.yaml', '/hand/load_cell_driver', sim_bus=bus.name)
    drv = processes.start(DRIVER, '--params-file', str(CONFIG), '--params-file', drv_params)
    assert probe.spin_until(lambda: all(probe.force[f] for f in FINGERS)), \
        processes.output(drv) + processes.output(sim)
    bus.set_dac_voltage(2, 0.9)
    expected = -FAST_B_C / FAST_A_C * (4.0 * 0.9) ** 2
    assert probe.spin_until(
        lambda: probe.force['middle']
        and abs(probe.force['middle'][-1] - expected) < 2 * DEFAULT_SCALE_N_PER_COUNT + 1e-4
        * expected), probe.force['middle'][-5:]
    bus.set_dac_voltage(2, 0.0)
    assert probe.spin_until(lambda: abs(probe.force['middle'][-1]) < 1e-3)
    assert all(abs(f) <= DEFAULT_SCALE_N_PER_COUNT for f in probe.force['thumb'])


@pytest.mark.system
@pytest.mark.parametrize('params, names', [
    ({'ring.channel': 0}, ['thumb.channel', 'ring.channel']),
    ({'little.model.a_c': 0.0}, ['little.model.a_c', '< 0']),
    ({'step_period_s': 0.0}, ['step_period_s', '[0.0005, 1]']),
])
def test_sim_refuses_bad_parameters(processes, bus, tmp_path, params, names):
    proc = start_sim(processes, bus, tmp_path, **params)
    assert proc.wait(30.0) != 0
    output = processes.output(proc)
    for name in names:
        assert name in output, output


@pytest.mark.system
@pytest.mark.parametrize('params, names', [
    ({'thermal.resistance_ohm': -11.0}, ["'thermal.resistance_ohm'", '(0, 1000]']),
    ({'thermal.heat_capacity_j_per_k': 0.0}, ["'thermal.heat_capacity_j_per_k'", '(0, 100]']),
    ({'thermal.force_peak_k': 80.0},
     ["'thermal.force_peak_k'", 'thermal.max_temperature_rise_k = 100 K']),
])
def test_sim_refuses_an_impossible_thermal_muscle_with_exit_2(
        processes, bus, tmp_path, params, names):
    proc = start_sim(processes, bus, tmp_path, plant='thermal', **params)
    assert proc.wait(30.0) == 2, processes.output(proc)
    output = processes.output(proc)
    for name in names:
        assert name in output, output


@pytest.mark.system
def test_thermal_plant_node_settles_at_the_thermal_models_steady_force(
        processes, bus, probe, tmp_path):
    from tcp_muscle_control.sim.thermal_plant import ThermalMuscleParams
    proc = start_sim(processes, bus, tmp_path, plant='thermal', **{
        'index.model.a_c': FAST_A_C, 'index.model.b_c': FAST_B_C})
    assert probe.spin_until(lambda: all(probe.true[f] for f in FINGERS)), \
        processes.output(proc)
    dac_v = 0.2
    u = (4.0 * dac_v) ** 2
    expected = float(ThermalMuscleParams.calibrated(FAST_A_C, FAST_B_C).steady_force(u))
    linear = -FAST_B_C / FAST_A_C * u
    # Not the linear model's force: the thermal muscle near rest is more sensitive (only a
    # little for this fast muscle, whose large loss keeps its temperature rise small).
    assert expected > 1.01 * linear
    bus.set_dac_voltage(1, dac_v)

    def settled():
        return probe.true['index'] and abs(probe.true['index'][-1] - expected) < 1e-4 * expected
    assert probe.spin_until(settled), (probe.true['index'][-3:], expected)
    assert all(bus.force(f) == 0.0 for f in ('thumb', 'middle', 'ring', 'little'))


@pytest.mark.system
def test_v2_command_through_dac_sim_and_adc_comes_back_as_force(processes, bus, probe, tmp_path):
    # The three sim-backend nodes in their own processes with their default wiring: a V**2
    # command reaches the muscle through the DAC driver's channel map and amplifier
    # calibration, and the simulator's defaults must agree with them for the force to match.
    sim = start_sim(processes, bus, tmp_path, **{'index.model.a_c': FAST_A_C,
                                                 'index.model.b_c': FAST_B_C})
    dac = processes.start('tcp_muscle_control.nodes.dac_driver', '--params-file', str(CONFIG),
                          '-p', f'sim_bus:={bus.name}')
    drv = processes.start(DRIVER, '--params-file', str(CONFIG), '-p', f'sim_bus:={bus.name}')
    node = probe.node
    applied = []
    node.create_subscription(Float64, '/hand/index/applied_voltage_squared',
                             lambda m: applied.append(m.data), 10)
    command = node.create_publisher(Float64, '/hand/index/voltage_squared', 10)
    node.create_timer(0.1, lambda: command.publish(Float64(data=9.0)))
    assert probe.spin_until(lambda: applied and probe.force['index'], 30.0), \
        processes.output(dac) + processes.output(drv) + processes.output(sim)
    u = applied[-1]
    # Quantised to a DAC code: within one code step at the muscle (gain 4.0 x REF 1.25 V x 2
    # / 256 codes, the DAC driver's defaults).
    assert abs(math.sqrt(u) - 3.0) <= 4.0 * 1.25 * 2 / 256
    expected = -FAST_B_C / FAST_A_C * u
    tolerance = 2 * DEFAULT_SCALE_N_PER_COUNT + 1e-4 * expected
    assert probe.spin_until(lambda: abs(probe.force['index'][-1] - expected) < tolerance,
                            20.0), (probe.force['index'][-5:], expected)
    assert all(abs(f) <= DEFAULT_SCALE_N_PER_COUNT for f in probe.force['middle'])
