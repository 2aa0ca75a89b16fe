"""
launch/hand.launch.py for real: zeroing on any exit of the DAC driver, respawns, shutdown.

Needs ``launch`` and ``launch_ros`` (not on PyPI, so not in the pip environment: the tests
skip there). They run the launch file in a LaunchService of its own process, with an ament
prefix made in the test's directory whose executables run this source tree, on the sim
backend and a sim bus of the test's own.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from test_fault_injection import Hand, SETPOINT_N
from test_fault_injection import probe_fixture  # noqa: F401 (the probe fixture)

from conftest import CONFIG, REPO
from tcp_muscle_control.bench.launch_prefix import LAUNCH_FILE, make_prefix, RUNNER
from tcp_muscle_control.params.dac import build_config, DAC_NODE_NAME, dac_values
from tcp_muscle_control.params.files import ParamFile


pytestmark = pytest.mark.system

pytest.importorskip('launch_ros', reason='launch_ros is not installed (it is not on PyPI)')
psutil = pytest.importorskip('psutil')


def start_launch(processes, tmp_path, bus, *args):
    prefix = make_prefix(tmp_path / 'prefix', CONFIG)
    runner = tmp_path / 'run_launch.py'
    runner.write_text(RUNNER)
    env = dict(processes.env, AMENT_PREFIX_PATH=str(prefix),
               PYTHONPATH=os.pathsep.join([str(REPO), processes.env.get('PYTHONPATH', '')]))
    log = open(tmp_path / 'launch.log', 'w+b')
    proc = subprocess.Popen([sys.executable, str(runner), str(LAUNCH_FILE), 'backend:=sim',
                             f'sim_bus:={bus.name}', f'params_file:={CONFIG}', *args],
                            env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(tmp_path),
                            start_new_session=True)
    proc.log = log
    proc.name = 'launch'
    processes.procs.append(proc)
    return proc


def pids_of(proc, executable):
    """Pids of the launch's children running ``executable``."""
    out = []
    for child in psutil.Process(proc.pid).children(recursive=True):
        try:
            cmd = child.cmdline()
        except psutil.Error:
            continue
        if any(Path(part).name == executable for part in cmd[:2]):
            out.append(child.pid)
    return out


def hand_hw(bus):
    return Hand(bus, build_config(dac_values(ParamFile(CONFIG).node_params(DAC_NODE_NAME))))


def driven(probe, hw, launch, processes, timeout_s=60.0):
    def check():
        assert launch.poll() is None, processes.output(launch)[-4000:]
        return hw.muscle_v('index') > 0.0
    return probe.spin_until(check, timeout_s)


def wait_new_pid(probe, launch, executable, old, timeout_s=60.0):
    found = []

    def check():
        pids = [p for p in pids_of(launch, executable) if p not in old]
        found.extend(pids)
        return bool(pids)
    assert probe.spin_until(check, timeout_s), f'{executable} was not respawned'
    return found[0]


@pytest.mark.timeout(300)
def test_launch_zeroes_a_killed_dac_driver_and_respawns_every_node(
        processes, bus, probe, tmp_path):
    hw = hand_hw(bus)
    launch = start_launch(processes, tmp_path, bus, 'respawn_delay:=0.5')
    probe.send_setpoint('index', SETPOINT_N)
    assert probe.spin_until(lambda: probe.setpoint_pubs['index'].get_subscription_count() > 0,
                            60.0), processes.output(launch)[-4000:]
    probe.send_setpoint('index', SETPOINT_N)
    assert driven(probe, hw, launch, processes), processes.output(launch)[-4000:]

    (dac,) = pids_of(launch, 'dac_driver')
    os.kill(dac, signal.SIGKILL)
    killed = time.monotonic()
    assert probe.spin_until(hw.all_zero, 60.0), bus.dac_voltages()
    print(f'launch: SIGKILL of the DAC driver -> every channel at 0 V in '
          f'{time.monotonic() - killed:.2f} s')
    wait_new_pid(probe, launch, 'dac_driver', {dac})
    assert driven(probe, hw, launch, processes), processes.output(launch)[-4000:]
    assert 'zero_outputs' in processes.output(launch)

    (controller,) = [p for p in pids_of(launch, 'force_controller')
                     if '__ns:=/hand/index' in ' '.join(psutil.Process(p).cmdline())]
    os.kill(controller, signal.SIGKILL)
    wait_new_pid(probe, launch, 'force_controller', {controller})
    (cells,) = pids_of(launch, 'load_cell_driver')
    os.kill(cells, signal.SIGKILL)
    wait_new_pid(probe, launch, 'load_cell_driver', {cells})
    assert driven(probe, hw, launch, processes), processes.output(launch)[-4000:]

    # As a terminal's Ctrl-C: the whole group (launch does not forward a SIGINT).
    os.killpg(launch.pid, signal.SIGINT)
    assert launch.wait(60.0) == 0, processes.output(launch)[-4000:]
    assert hw.all_zero(), bus.dac_voltages()


@pytest.mark.timeout(240)
def test_launch_shuts_the_hand_down_after_the_driver_exits_when_asked(
        processes, bus, probe, tmp_path):
    hw = hand_hw(bus)
    launch = start_launch(processes, tmp_path, bus, 'on_driver_exit:=shutdown')
    assert probe.spin_until(lambda: probe.setpoint_pubs['index'].get_subscription_count() > 0,
                            60.0), processes.output(launch)[-4000:]
    probe.send_setpoint('index', SETPOINT_N)
    assert driven(probe, hw, launch, processes), processes.output(launch)[-4000:]
    (dac,) = pids_of(launch, 'dac_driver')
    os.kill(dac, signal.SIGKILL)
    launch.wait(60.0)
    assert hw.all_zero(), bus.dac_voltages()
    assert 'outputs zeroed: shutting the hand down' in processes.output(launch)


@pytest.mark.timeout(240)
def test_launch_zeroes_and_respawns_the_pwm_driver(processes, bus, probe, tmp_path):
    launch = start_launch(processes, tmp_path, bus, 'muscle_driver:=pwm', 'respawn_delay:=0.5')
    found = []
    assert probe.spin_until(lambda: found.extend(pids_of(launch, 'pwm_driver')) or found,
                            60.0), processes.output(launch)[-4000:]
    (driver,) = found[:1]
    # The hand is up once the load-cell driver samples; give the driver a moment more.
    assert probe.spin_until(lambda: 'sampling' in processes.output(launch), 60.0), \
        processes.output(launch)[-4000:]
    probe.spin_for(2.0)
    os.kill(driver, signal.SIGKILL)
    # What a killed driver leaves: only the zeroing step (or the respawn's start) clears it.
    for channel in range(len(bus.pwm_duties())):
        bus.set_pwm_duty(channel, 0.5)
    assert probe.spin_until(lambda: set(bus.pwm_duties()) == {0.0}, 60.0), bus.pwm_duties()
    wait_new_pid(probe, launch, 'pwm_driver', {driver})
    assert probe.spin_until(
        lambda: 'pwm_driver: PCA9685 on sim bus' in processes.output(launch), 30.0), \
        processes.output(launch)[-4000:]
    # Let the respawned driver come up: a SIGINT while launch spawns a process breaks launch.
    probe.spin_for(3.0)
    os.killpg(launch.pid, signal.SIGINT)
    assert launch.wait(60.0) == 0, processes.output(launch)[-4000:]
    assert set(bus.pwm_duties()) == {0.0}
