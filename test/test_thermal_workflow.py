"""
The workflow end to end on the thermal muscle (``make thermal-workflow``, marked ``slow``).

The composed sim hand runs ``muscle_sim`` with ``plant: thermal`` and the load cell's noise.
On the index finger: record an excitation (random open-loop levels) from the running hand
with ``record``, ``identify`` it, ``tune`` the TSK set on the identified model, and switch the
running controller to ``mpc`` with the identified model. Measured live on the same steps, the
MPC's Eq. 11 must be at most half of Table 6's. ``doc/thermal_workflow.md`` walks through the
same commands.
"""

import subprocess
import sys

import numpy as np
import pytest
from test_tune_live import bus_name, CONFIG, REPO, start_hand  # noqa: F401
import yaml

from tcp_muscle_control.offline.identify import load_identified_model
from tcp_muscle_control.params.controller import load_finger_config, mpc_model_values
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.tools.tune_live import LiveFinger

pytestmark = pytest.mark.system

FINGER = 'index'
EXCITATION_S = 90.0
# A staircase from rest, scored without the first sample of each level (no law can act on
# it): a step down is as fast as the muscle cools, whatever the controller, so it would only
# add the same error to both scores. The cool-down (about 4 time constants) starts both runs
# from a cold muscle.
STEPS_N = (0.0, 0.04, 0.055, 0.07, 0.085, 0.1)
HOLD_S = 6.0
COOLDOWN_S = 25.0


def _run(processes, *args, timeout_s=300.0):
    return subprocess.run([sys.executable, '-m', *args], env=processes.env, cwd=str(REPO),
                          capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_record_identify_tune_and_mpc_beat_table6_on_the_thermal_muscle(
        processes, bus_name, tmp_path, rclpy_context):  # noqa: F811
    start_hand(processes, bus_name, 1.0, 1.0, plant='thermal', noise_enabled=True)
    finger = LiveFinger('/hand', FINGER, 5.0, context=rclpy_context)
    try:
        finger.wait_ready(60.0)
        table6 = {k: v for k, v in finger.get_parameters(['controller']).items()}
        assert table6 == {'controller': 'tsk'}

        # 1. Excite: open-loop levels held 2 to 6 s, recorded from the running hand.
        bag = tmp_path / 'excitation'
        rec = subprocess.Popen([sys.executable, '-m', 'tcp_muscle_control.tools.record',
                                '-o', str(bag), '-d', str(EXCITATION_S), '--fingers', FINGER],
                               env=processes.env, cwd=str(REPO), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        finger.set_parameters({'controller': 'open_loop'})
        rng = np.random.default_rng(22)
        assert finger.spin_until(lambda: finger.last_force_s is not None, 30.0)
        while rec.poll() is None:
            finger.send_setpoint(float(rng.uniform(0.0, 0.11)))
            finger.spin_for(float(rng.uniform(2.0, 6.0)), check=False)
        assert rec.returncode == 0, rec.stderr.read()
        finger.send_setpoint(0.0)

        # 2. Identify (first order is what the MPC and the tuner take).
        model_file = tmp_path / 'index_model.yaml'
        ident = _run(processes, 'tcp_muscle_control.tools.identify', str(bag), '--finger',
                     FINGER, '--orders', '1', '--output', str(model_file))
        assert ident.returncode == 0, ident.stdout + ident.stderr
        fitted = load_identified_model(model_file, FINGER)
        assert 0.5 * 0.02348 < fitted.dc_gain < 2.0 * 0.02348

        # 3. Tune the TSK set on the identified model.
        tuned_dir = tmp_path / 'tuned'
        tune = _run(processes, 'tcp_muscle_control.tools.tune', '--finger', FINGER,
                    '--config', str(CONFIG), '--model-file', str(model_file), '--budget-s',
                    '10', '--trajectories', '8', '--output-dir', str(tuned_dir), '--quiet')
        assert tune.returncode == 0, tune.stdout + tune.stderr
        assert load_finger_config(ParamFile(tuned_dir / f'{FINGER}.yaml'), FINGER).kind == 'tsk'

        # 4. Table 6 against the MPC on the identified model, live, on the same steps.
        base, _, _ = finger.episode({'controller': 'tsk'}, STEPS_N, HOLD_S, COOLDOWN_S,
                                    skip_first=True)
        mpc_values = {'controller': 'mpc', **mpc_model_values(fitted)}
        score, samples, max_u = finger.episode(mpc_values, STEPS_N, HOLD_S, COOLDOWN_S,
                                               skip_first=True)
        assert samples >= len(STEPS_N[1:]) * HOLD_S / 0.2 * 0.9
        assert max_u <= 5.0 ** 2 + 1e-9
        assert score <= 0.5 * base, (score, base)
        (tmp_path / 'scores.yaml').write_text(yaml.safe_dump(
            {'table6_eq11_n2': base, 'mpc_identified_eq11_n2': score}))
    finally:
        finger.send_setpoint(0.0)
        finger.destroy_node()
