"""
Recovery after a node dies, over DDS with every node in its own process (sim backend).

* A SIGKILL of the DAC driver: its guardian zeroes the TLV5628 (the chip itself keeps its
  last code); the second line, the zeroing step (``zero_outputs``, what the launch file's
  OnProcessExit handler and the systemd unit's ExecStopPost run), brings every channel to 0
  too, and a respawned driver writes 0 first and
  applies the controllers' commands again only once a fresh force sample produced them.
* A restarted load-cell driver: the controller resumes from stale with the integral it held
  through the outage (test_outage_recovery.py checks the overshoot).

The launch file's own handler is exercised in ``test_launch_recovery.py`` (needs launch_ros).
"""

from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from test_fault_injection import (ERROR, finger_config_from, recorded_writes, regulating,
                                  SETPOINT_N, start, start_recorded, values_of)
from test_fault_injection import probe_fixture  # noqa: F401 (the probe fixture)

from conftest import CONFIG, REPO
from tcp_muscle_control.hw.tlv5628 import CHANNELS


pytestmark = pytest.mark.system

ZERO = 'tcp_muscle_control.nodes.zero_outputs'


def run_zero_outputs(env, *args, timeout_s=60.0):
    """Run the zeroing step as the launch file and the unit do; return the CompletedProcess."""
    return subprocess.run([sys.executable, '-m', ZERO, *args], env=env, cwd=str(REPO),
                          capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.timeout(240)
def test_dac_sigkill_is_zeroed_and_the_respawned_driver_starts_at_0_then_resumes(
        processes, bus, probe, tmp_path, ros_env):
    record = tmp_path / 'writes_first.txt'
    chain, hw = start(processes, bus, probe, tmp_path, record=record)
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')

    chain.dac.kill()
    killed = time.monotonic()
    chain.dac.wait(10.0)
    # The first line, the driver's guardian, zeroed the chip (test_guardian.py times it);
    # the second, zero_outputs, must work too: the channels are driven again as if both had
    # died.
    assert probe.spin_until(hw.all_zero, 5.0), bus.dac_voltages()
    for channel in range(CHANNELS):
        bus.set_dac_voltage(channel, 0.5)
    files = ('--params-file', str(CONFIG), '--params-file', chain.overlay)
    result = run_zero_outputs(ros_env, *files)
    assert result.returncode == 0, result.stderr
    assert hw.all_zero(), bus.dac_voltages()
    bound_s = time.monotonic() - killed
    assert f'all {CHANNELS} channels at code 0' in result.stderr
    print(f'SIGKILL of the DAC driver -> zero_outputs done {bound_s:.2f} s after the kill')

    # Freeze the samples: the controller goes stale and commands 0 only.
    bus.set_adc_fault('index', 'no_data_ready')
    st = probe.wait_status('/hand/index/force_controller', lambda s: s.level == ERROR, 20.0)
    assert st is not None and values_of(st)['stale'] == 'true', chain.logs()

    # The respawn: its first write is 0 on all eight channels, and with no fresh sample
    # nothing but 0 is applied, though the controller is alive and commanding.
    second = tmp_path / 'writes_respawned.txt'
    chain.dac = start_recorded(processes, second, 'tcp_muscle_control.nodes.dac_driver',
                               '--ros-args', *files, name='dac_driver_respawned')
    applied_from = len(probe.applied['index'])
    assert probe.spin_until(lambda: len(probe.applied['index']) > applied_from + 3, 30.0), \
        'the respawned driver applied nothing\n' + chain.logs()
    writes = recorded_writes(second)
    assert writes[:CHANNELS] == [(c, 0.0) for c in range(CHANNELS)], writes[:CHANNELS]
    probe.spin_for(1.0)
    assert probe.applied['index'][applied_from:] and \
        set(probe.applied['index'][applied_from:]) == {0.0}
    assert all(v == 0.0 for _, v in recorded_writes(second)), recorded_writes(second)
    assert hw.all_zero()

    # Fresh samples: the controller's commands apply again.
    conversions = bus.conversions('index')
    bus.set_adc_fault('index', 'none')
    regulating(probe, hw, 'index', 30.0)
    assert bus.conversions('index') > conversions
    first_driven = next(i for i, v in enumerate(probe.applied['index'][applied_from:]) if v)
    assert first_driven > 0


@pytest.mark.timeout(180)
def test_load_cell_restart_resumes_from_the_held_integral(
        processes, bus, probe, tmp_path):
    chain, hw = start(processes, bus, probe, tmp_path, index={'controller': 'pi'})
    probe.send_setpoint('index', SETPOINT_N)
    regulating(probe, hw, 'index')
    probe.spin_for(1.0)

    chain.load_cells.kill()
    chain.load_cells.wait(10.0)
    assert probe.spin_until(lambda: hw.muscle_v('index') == 0.0, 10.0), chain.logs()
    st = probe.wait_status('/hand/index/force_controller', lambda s: s.level == ERROR, 20.0)
    assert st is not None and values_of(st)['stale'] == 'true'
    commands = list(probe.commands['index'])
    # The stale zeros follow the last command of the regulated run.
    last_driven = max(i for i, v in enumerate(commands) if v > 0.0)
    u_before = commands[last_driven]
    assert set(commands[last_driven + 1:]) == {0.0}
    resumed_from = len(commands)
    y_before = probe.forces['index'][-1][1]

    restarted_s = time.time()
    chain.start_load_cells()
    assert probe.spin_until(
        lambda: any(v > 0.0 for v in probe.commands['index'][resumed_from:])
        and any(t > restarted_s for t, _ in probe.forces['index']), 30.0), chain.logs()
    after = probe.commands['index'][resumed_from:]
    u_first = next(v for v in after if v > 0.0)
    y_first = next(y for t, y in probe.forces['index'] if t > restarted_s)
    # The integral was held through the outage (the driver reported the 0 V it applied).
    # PI's command less its proportional part is the integral's share: the first command
    # after the outage still has it, grown while the force was below the setpoint (a reset
    # integral would leave K_p e alone), and it is not the old command itself (a preset).
    # Whether the muscle lost or gained force meanwhile (it held the last command until the
    # DAC's timeout, then had 0 V) does not count: that is the outage's timing.
    kp = finger_config_from(chain.overlay, 'index').controller_gains()['pi_kp']
    held_before = u_before - kp * (SETPOINT_N - y_before)
    held_after = u_first - kp * (SETPOINT_N - y_first)
    print(f'integral share of the command: {held_before:.2f} V**2 before the outage, '
          f'{held_after:.2f} V**2 after it')
    assert held_after > 0.5 * held_before > 0.0, (u_before, y_before, u_first, y_first)
    assert u_first != pytest.approx(u_before, abs=1e-9), (u_before, after[:10])
    st = regulating(probe, hw, 'index', 30.0)
    assert values_of(st)['stale'] == 'false'


@pytest.mark.parametrize('driver', ['dac', 'pwm'])
def test_zero_outputs_zeroes_either_muscle_driver_and_refuses_clearly(driver, bus, ros_env):
    marks = (bus.set_dac_voltage, bus.dac_voltages) if driver == 'dac' else (
        bus.set_pwm_duty, bus.pwm_duties)
    for channel in range(len(marks[1]())):
        marks[0](channel, 0.5)
    result = run_zero_outputs(ros_env, '--driver', driver, '--params-file', str(CONFIG),
                              '--backend', 'sim', '--sim-bus', bus.name)
    assert result.returncode == 0, result.stderr
    assert set(marks[1]()) == {0.0}
    # The hardware backend where the device does not exist: exit 1, the device named.
    if any(Path(dev).exists() for dev in ('/dev/spidev0.0', '/dev/i2c-1')):
        return
    result = run_zero_outputs(ros_env, '--driver', driver, '--params-file', str(CONFIG),
                              '--backend', 'spidev')
    assert result.returncode == 1
    assert ('/dev/spidev' if driver == 'dac' else '/dev/i2c-') in result.stderr
    assert 'cannot zero the outputs' in result.stderr


HUNG_AFTER_SIGNAL = '''
import sys, time
from tcp_muscle_control.nodes.common import StopSignals
stop = StopSignals(deadline_s=float(sys.argv[1]))
print('ready', flush=True)
def stuck_in_teardown():
    while True:  # a teardown that never returns, whatever the signals say
        time.sleep(0.05)
while stop.received is None:
    time.sleep(0.01)
stuck_in_teardown()
'''


def test_a_process_hung_after_its_stop_signal_prints_its_stacks_and_exits():
    proc = subprocess.Popen([sys.executable, '-c', HUNG_AFTER_SIGNAL, '0.5'], cwd=str(REPO),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ready'
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30.0)
    assert proc.returncode == 1, err
    assert 'stuck_in_teardown' in err and 'Timeout' in err, err
