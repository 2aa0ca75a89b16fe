"""Identification: recovery of Table 2 from simulated data, refusal of flat input, fitness."""

import math

import numpy as np
import pytest

from tcp_muscle_control.control.model import (MuscleModel, MuscleSimulator, PAPER_DISTURBANCE_N,
                                              PAPER_NOISE_N)
from tcp_muscle_control.offline.identify import (align_inputs, check_excitation, fitness_percent,
                                                 identify, IoData, load_bag, load_csv,
                                                 load_identified_model, NotExcitingError)
from tcp_muscle_control.params.muscle_sim import load_model
from tcp_muscle_control.tools import identify as identify_cli


pytestmark = pytest.mark.unit

PERIOD_S = 0.2


def multilevel_input(rng, samples, u_max_v2=30.0, hold=(5, 50)):
    """Random multi-level V^2 held for 1 to 10 s per level: persistently exciting."""
    levels = []
    while len(levels) < samples:
        levels += [rng.uniform(0.0, u_max_v2)] * int(rng.integers(*hold))
    return np.array(levels[:samples])


def simulate_recording(model, u, seed):
    """Measured force of the simulator with the paper's noise and disturbance."""
    sim = MuscleSimulator(model, PAPER_NOISE_N, PAPER_DISTURBANCE_N, np.random.default_rng(seed))
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = sim.output(uk)[1]
        sim.step(uk)
    return y


@pytest.fixture(scope='module')
def table2_data():
    model = MuscleModel.table2()
    u = multilevel_input(np.random.default_rng(11), 1500)
    return model, IoData(u, simulate_recording(model, u, 12), PERIOD_S, 'sim')


def test_fitness_matches_matlab_compare_by_hand():
    y = np.array([1.0, 2.0, 3.0])
    # ||y - yhat|| = 1, ||y - mean|| = sqrt(2): 100 (1 - 1/sqrt(2)).
    assert fitness_percent(y, [1.0, 2.0, 4.0]) == pytest.approx(100.0 * (1.0 - 2 ** -0.5))
    assert fitness_percent(y, y) == pytest.approx(100.0)
    assert fitness_percent(y, np.full(3, 2.0)) == pytest.approx(0.0)
    assert fitness_percent(y, [3.0, 2.0, 1.0]) < 0.0


def test_recovers_table2_within_two_percent(table2_data):
    model, data = table2_data
    result = identify(data)
    first = next(m for m in result.models if m.order == 1)
    a_true, b_true = model.a[0, 0], model.b[0, 0]
    assert -first.a_coeffs[0] == pytest.approx(a_true, rel=0.02)
    assert first.b_coeffs[0] == pytest.approx(b_true, rel=0.02)
    assert first.dc_gain == pytest.approx(model.dc_gain, rel=0.02)
    assert result.recommended.order == 1
    assert first.fitness_validation_pct > 90.0
    assert [m.order for m in result.models] == [1, 2, 3, 4, 5]
    a_c, b_c = first.continuous_first_order()
    back = MuscleModel.from_continuous(a_c, b_c, period_s=PERIOD_S)
    assert back.a[0, 0] == pytest.approx(-first.a_coeffs[0], rel=1e-9)
    assert back.b[0, 0] == pytest.approx(first.b_coeffs[0], rel=1e-9)


def test_second_order_data_recommend_a_higher_order():
    a_c = np.array([[-0.2, 0.0], [1.5, -1.5]])
    b_c = np.array([[0.0045], [0.0]])
    c_c = np.array([[0.0, 1.0]])
    model = MuscleModel.from_continuous(a_c, b_c, c_c, 0.0, PERIOD_S)
    rng = np.random.default_rng(5)
    u = multilevel_input(rng, 1200, hold=(2, 20))
    sim = MuscleSimulator(model, 0.0005, 0.0, rng)
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = sim.output(uk)[1]
        sim.step(uk)
    result = identify(IoData(u, y, PERIOD_S))
    assert result.recommended.order >= 2
    fits = {m.order: m.fitness_validation_pct for m in result.models}
    assert fits[2] > fits[1] + 1.0
    second = next(m for m in result.models if m.order == 2)
    assert np.sort(np.abs(second.poles)) == pytest.approx(np.sort(np.abs(model.poles)),
                                                          rel=0.02)


def test_constant_input_is_refused(table2_data):
    model, _ = table2_data
    u = np.full(600, 9.0)
    data = IoData(u, simulate_recording(model, u, 3), PERIOD_S)
    with pytest.raises(NotExcitingError, match='does not excite'):
        identify(data)
    with pytest.raises(NotExcitingError):
        check_excitation(np.full(10, 0.0))


def test_align_inputs_uses_the_input_acting_until_the_next_sample():
    force_t = [100, 200, 300, 400]
    input_t = [150, 250, 260, 390]
    first, u = align_inputs(force_t, input_t, [1.0, 2.0, 3.0, 4.0])
    # Sample 0 (t=100) has no earlier input but 150 acts until 200: kept.
    assert first == 0
    assert u.tolist() == [1.0, 3.0, 4.0, 4.0]
    first, u = align_inputs([100, 200, 300], [250], [7.0])
    assert first == 1 and u.tolist() == [7.0, 7.0]


def write_csv(path, u, y):
    lines = ['t_s,voltage_squared,force_n']
    lines += [f'{k * PERIOD_S:.3f},{uk:.6f},{yk:.9f}' for k, (uk, yk) in enumerate(zip(u, y))]
    path.write_text('\n'.join(lines) + '\n')


def test_cli_on_csv_writes_a_loadable_model(tmp_path, table2_data, capsys):
    model, data = table2_data
    csv_path = tmp_path / 'rec.csv'
    write_csv(csv_path, data.u_v2, data.y_n)
    loaded = load_csv(csv_path)
    assert loaded.period_s == pytest.approx(PERIOD_S)
    out = tmp_path / 'ring_model.yaml'
    assert identify_cli.main([str(csv_path), '--finger', 'ring', '--orders', '1-2',
                              '--output', str(out)]) == 0
    assert 'recommended' in capsys.readouterr().out
    sim_model = load_model(out, finger='ring')
    assert sim_model.a[0, 0] == pytest.approx(model.a[0, 0], rel=0.02)
    assert sim_model.b[0, 0] == pytest.approx(model.b[0, 0], rel=0.02)
    ident = load_identified_model(out, 'ring')
    assert ident.order == 1 and ident.dc_gain == pytest.approx(model.dc_gain, rel=0.02)


def test_cli_refuses_flat_csv_with_its_exit_code(tmp_path, capsys):
    csv_path = tmp_path / 'flat.csv'
    u = np.full(300, 4.0)
    write_csv(csv_path, u, simulate_recording(MuscleModel.table2(), u, 9))
    assert identify_cli.main([str(csv_path)]) == identify_cli.EXIT_NOT_EXCITING
    assert 'does not excite' in capsys.readouterr().err


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_round_trip(tmp_path, table2_data, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    model, data = table2_data
    n = 800
    store = get_typestore(Stores.ROS2_JAZZY)
    wrench_t = store.types['geometry_msgs/msg/WrenchStamped']
    header_t = store.types['std_msgs/msg/Header']
    time_t = store.types['builtin_interfaces/msg/Time']
    float_t = store.types['std_msgs/msg/Float64']
    vec_t = store.types['geometry_msgs/msg/Vector3']
    wr_t = store.types['geometry_msgs/msg/Wrench']
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    bag = tmp_path / 'bag'
    period_ns = int(PERIOD_S * 1e9)
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        force_c = writer.add_connection('/hand/thumb/force', wrench_t.__msgtype__,
                                        typestore=store)
        in_c = writer.add_connection('/hand/thumb/applied_voltage_squared',
                                     float_t.__msgtype__, typestore=store)
        for k in range(n):
            t = 10 ** 9 + k * period_ns
            stamp = time_t(sec=t // 10 ** 9, nanosec=t % 10 ** 9)
            msg = wrench_t(header=header_t(stamp=stamp, frame_id='thumb_load_cell'),
                           wrench=wr_t(force=vec_t(x=0.0, y=0.0, z=float(data.y_n[k])),
                                       torque=vec_t(x=0.0, y=0.0, z=0.0)))
            writer.write(force_c, t, store.serialize_cdr(msg, wrench_t.__msgtype__))
            # The DAC applies the command a few ms after the sample it answers.
            writer.write(in_c, t + 5_000_000, store.serialize_cdr(
                float_t(data=float(data.u_v2[k])), float_t.__msgtype__))
    loaded = load_bag(bag, 'thumb')
    assert loaded.period_s == pytest.approx(PERIOD_S)
    assert np.allclose(loaded.u_v2, data.u_v2[:n]) and np.allclose(loaded.y_n, data.y_n[:n])
    result = identify(loaded, orders=[1])
    assert -result.models[0].a_coeffs[0] == pytest.approx(model.a[0, 0], rel=0.02)
    assert math.isfinite(result.models[0].fitness_validation_pct)
