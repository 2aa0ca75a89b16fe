"""The DAC driver's pure logic: parameters, ceiling, guard, watchdog, e-stop, diagnostics."""

import math

import pytest

from conftest import CONFIG
from tcp_muscle_control.control.output_supervisor import DacSupervisor, ERROR, OK, WARN
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.spi import SpiError
from tcp_muscle_control.hw.tlv5628 import CHANNELS, Tlv5628
from tcp_muscle_control.params.dac import (all_specs, build_config, dac_values, load_dac_config,
                                           quantisation_table)
from tcp_muscle_control.params.files import ConfigError
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.sim.tlv5628_emulator import Tlv5628Emulator


pytestmark = pytest.mark.unit


def _rig(**overrides):
    config = build_config(dac_values(overrides))
    emu = Tlv5628Emulator(None, config.values['ref1_v'], config.values['ref2_v'])
    dev = Tlv5628(emu)
    sup = DacSupervisor(config, lambda codes: dev.write(codes, config.rng), 0.0)
    return config, emu, sup


def _muscle_v(config, emu, finger):
    return config.muscle_volts(finger, emu.dac_volts[config.fingers[finger].channel])


def _status(sup, finger, now_s):
    return next(s for s in sup.status(now_s) if s.finger == finger)


def test_defaults_map_finger_i_to_channel_i():
    config = build_config(dac_values({}))
    assert [config.fingers[f].channel for f in FINGERS] == list(range(len(FINGERS)))


def test_hand_config_section_is_valid_and_complete():
    config = load_dac_config(CONFIG)
    names = {s.name for s in all_specs()}
    assert set(config.values) == names
    # Table 6's largest V_max (6.5 V) is inside the range and below every ceiling.
    for finger, fd in config.fingers.items():
        assert fd.output.full_scale_v > 6.5
        assert fd.ceiling_v >= 6.5


def test_config_errors_name_the_parameter(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('/hand/dac_driver:\n  ros__parameters:\n    ring: {v_ceiling_v: -1.0}\n')
    with pytest.raises(ConfigError, match=r'ring\.v_ceiling_v.*\[0, 30\]'):
        load_dac_config(path)


@pytest.mark.parametrize('overrides, match', [
    ({'index.channel': 0}, 'thumb.channel and index.channel'),
    ({'spi_bits_per_word': 10}, 'spi_bits_per_word'),
    ({'backend': 'spidev', 'load_mode': 'gpio'}, 'load_gpio'),
    ({'backend': 'spidev', 'update_mode': 'simultaneous'}, 'ldac_gpio'),
    ({'ref1_v': 3.0}, 'ref1_v'),
])
def test_inconsistent_values_are_refused(overrides, match):
    with pytest.raises(ParameterError, match=match):
        build_config(dac_values(overrides))


def test_quantisation_step_grows_with_voltage():
    config = build_config(dac_values({}))
    rows = quantisation_table(config, 'index')
    lsb = config.fingers['index'].output.muscle_volts(1)
    for v, lsb_v, lsb_v2 in rows:
        assert lsb_v == pytest.approx(lsb)
        assert lsb_v2 == pytest.approx(2 * v * lsb, rel=0.05)


def test_command_is_quantised_and_written():
    config, emu, sup = _rig()
    u = 12.3
    result = sup.command('middle', u, 0.1)
    expected = config.fingers['middle'].output.quantise(u, 8.0)
    assert result.applied == expected
    assert _muscle_v(config, emu, 'middle') == pytest.approx(expected.volts)
    assert abs(result.applied.voltage_squared - u) < 0.4


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, -0.5, 'x'])
def test_bad_commands_are_rejected_and_never_applied(bad):
    config, emu, sup = _rig()
    sup.command('ring', 9.0, 0.0)
    before = list(emu.dac_volts)
    result = sup.command('ring', bad, 0.1)
    assert result.rejected and result.applied is None
    assert emu.dac_volts == before
    st = _status(sup, 'ring', 0.2)
    assert st.level == WARN and 'rejected' in st.message
    assert st.values['rejected'] == '1'


def test_ceiling_is_enforced_whatever_is_asked():
    config, emu, sup = _rig(**{'index.v_ceiling_v': 5.0})
    result = sup.command('index', 1e6, 0.0)
    assert result.applied.volts <= 5.0
    assert _muscle_v(config, emu, 'index') <= 5.0
    assert result.applied.clamped
    assert 'clamped' in _status(sup, 'index', 0.1).message


def test_watchdog_zeroes_a_silent_channel_only():
    config, emu, sup = _rig(command_timeout_s=0.5)
    sup.command('thumb', 16.0, 0.0)
    sup.command('index', 16.0, 0.0)
    for k in range(1, 6):
        sup.command('index', 16.0, 0.1 * k)
        assert sup.tick(0.1 * k) == []
    writes = sup.tick(0.55)
    assert [f for f, _ in writes] == ['thumb']
    assert _muscle_v(config, emu, 'thumb') == 0.0
    assert _muscle_v(config, emu, 'index') > 0.0
    st = _status(sup, 'thumb', 0.7)
    assert st.level == ERROR and 'timeout' in st.message
    # A new command clears it.
    sup.command('thumb', 4.0, 0.8)
    assert _status(sup, 'thumb', 0.8).level == OK


def test_a_restarted_watch_times_out_only_after_the_next_command():
    # The lifecycle deactivate: commands are dropped meanwhile, so none is late.
    config, emu, sup = _rig(command_timeout_s=0.5)
    sup.command('index', 16.0, 0.0)
    sup.zero_all(0.1)
    sup.restart_watch()
    assert sup.tick(30.0) == [] and not any(ch.timed_out for ch in sup.channels.values())
    assert _status(sup, 'index', 30.0).level == OK
    # After the activation the watch runs from the first command on, as at the start.
    sup.command('index', 16.0, 31.0)
    assert sup.tick(31.4) == []
    assert [f for f, _ in sup.tick(31.6)] == ['index']
    assert _status(sup, 'index', 31.6).level == ERROR


def test_estop_latches_every_channel_until_released():
    config, emu, sup = _rig()
    for finger in FINGERS:
        sup.command(finger, 20.0, 0.0)
    writes = sup.set_estop(True, 0.1, 'test')
    assert {f for f, q in writes} == set(FINGERS)
    assert emu.dac_volts == [0.0] * CHANNELS
    assert sup.command('index', 20.0, 0.2).ignored == 'e-stop latched'
    assert emu.dac_volts == [0.0] * CHANNELS
    assert all(s.values['estop'] == 'true' for s in sup.status(0.3))
    sup.set_estop(False, 0.4)
    assert emu.dac_volts == [0.0] * CHANNELS  # released, but nothing re-applied
    assert sup.command('index', 20.0, 0.5).applied is not None
    assert _muscle_v(config, emu, 'index') > 0.0


def test_sustained_command_is_derated_by_the_guard():
    config, emu, sup = _rig(**{'little.guard.time_constant_s': 1.0,
                               'little.guard.limit_v2': 9.0})
    t = 0.0
    seen = set()
    for _ in range(200):
        t += 0.05
        sup.command('little', 40.0, t)
        sup.tick(t)
        seen.add(_status(sup, 'little', t).values['guard_state'])
    assert 'derating' in seen or 'limited' in seen
    assert _muscle_v(config, emu, 'little') <= math.sqrt(9.0) + 1e-9
    st = _status(sup, 'little', t)
    assert st.level == WARN and 'thermal guard' in st.message
    assert float(st.values['guard_heat_v2']) <= 9.0 * 1.02


def test_reconfigure_lowers_a_held_output_at_once():
    config, emu, sup = _rig()
    sup.command('ring', 49.0, 0.0)
    lower = build_config(dac_values({'ring.v_ceiling_v': 4.0}))
    writes = sup.reconfigure(lower, 0.1)
    assert [f for f, _ in writes] == ['ring']
    assert _muscle_v(lower, emu, 'ring') <= 4.0


def test_write_failure_is_an_error_not_a_crash():
    config = build_config(dac_values({}))

    def broken(codes):
        raise SpiError('test: cable unplugged')

    sup = DacSupervisor(config, broken, 0.0)
    result = sup.command('index', 4.0, 0.0)
    assert result.applied is None and 'cable' in result.ignored
    st = _status(sup, 'index', 0.1)
    assert st.level == ERROR and 'write failed' in st.message
    assert sup.write_failures == 1


def test_status_reports_rate_and_guard():
    config, emu, sup = _rig()
    for k in range(10):
        sup.command('index', 1.0, 0.1 * k)
    st = _status(sup, 'index', 1.0)
    assert float(st.values['command_rate_hz']) == pytest.approx(10 / 2.0)
    assert st.values['guard_state'] == 'ok'
    assert st.level == OK
