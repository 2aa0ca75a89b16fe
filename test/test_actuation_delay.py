"""
A command reaches the muscle some time after its sample: the MPC plans for the measured delay.

The plant here is Table 2's muscle in continuous time; each command is applied ``DELAY_S``
after its sample and reported back a little later, as the DAC driver does between processes.
"""

import numpy as np
import pytest

from conftest import CONFIG
from tcp_muscle_control.control.finger_loop import FingerLoop, LOST_STEPS
from tcp_muscle_control.control.model import MuscleModel, zoh_discretize
from tcp_muscle_control.params.controller import FingerConfig, load_finger_config

pytestmark = pytest.mark.unit

SETPOINT_N = 0.07
DELAY_S = 0.04
REPORT_S = 0.005


def make_loop(kind='mpc'):
    cfg = load_finger_config(CONFIG, 'middle')
    return FingerLoop(FingerConfig('middle', dict(cfg.values, controller=kind)))


class DelayedMuscle:
    """Table 2's muscle, continuous; a command takes effect ``delay_s`` after its sample."""

    def __init__(self, period_s, gain=1.0):
        model = MuscleModel.table2(period_s).perturbed(dc_gain_factor=gain)
        self.a_c, self.b_c = model.continuous()
        self.c = float(np.asarray(model.c).reshape(-1)[0])
        self.x = np.zeros(self.a_c.shape[0])
        self.t = 0.0
        self.u = 0.0
        self.peak = 0.0

    def run_to(self, t):
        if t > self.t:
            a, b = zoh_discretize(self.a_c, self.b_c, t - self.t)
            self.x = a @ self.x + b[:, 0] * self.u
            self.t = t
            self.peak = max(self.peak, self.force())

    def force(self):
        return self.c * float(self.x[0])


def run(loop, muscle, samples, t0=0.0, applied=True, report_times=True):
    """
    Sample, step, apply after DELAY_S, report; return the commands.

    ``applied=False``: the driver is dead or not listening yet; its guardian holds 0 V.
    """
    period = loop.config.period_s
    commands = []
    for k in range(samples):
        t = t0 + k * period
        muscle.run_to(t)
        if not applied:
            muscle.u = 0.0
        u = loop.on_sample(muscle.force(), t)
        commands.append(u)
        muscle.run_to(t + DELAY_S)
        if applied:
            muscle.u = u
            loop.on_applied(u, t + DELAY_S + REPORT_S if report_times else None)
    return commands


@pytest.mark.parametrize('gain', [0.8, 1.0, 1.25])
def test_a_step_lands_within_1_mn_when_the_delay_is_measured(gain):
    period = make_loop().config.period_s
    overshoots = {}
    for timed in (False, True):
        loop = make_loop()
        loop.set_setpoint(SETPOINT_N, 0.0)
        muscle = DelayedMuscle(period, gain)
        run(loop, muscle, int(10.0 / period), report_times=timed)
        overshoots[timed] = muscle.peak - SETPOINT_N
        assert abs(muscle.force() - SETPOINT_N) < 2e-4, (timed, muscle.force())
        if timed:
            assert loop.controller.expected_delay_s == pytest.approx(DELAY_S + REPORT_S)
    print(f'gain {gain}: overshoot {overshoots[False] * 1e3:.2f} mN with the delay unknown, '
          f'{overshoots[True] * 1e3:.2f} mN with it measured')
    # Planned for, the delay costs nothing; not known, a fifth of a period overshoots.
    assert overshoots[True] <= 0.001, overshoots
    assert overshoots[False] > 0.003, overshoots


def test_while_the_actuator_is_lost_the_loop_commands_zero_and_resumes_on_a_report():
    loop = make_loop('pi')
    period = loop.config.period_s
    muscle = DelayedMuscle(period)
    loop.set_setpoint(SETPOINT_N, 0.0)
    run(loop, muscle, int(20.0 / period))
    # The driver dies: nothing is applied or reported.
    lost = run(loop, muscle, 10, t0=20.0, applied=False)
    assert all(u > 0.0 for u in lost[:LOST_STEPS - 1]), lost
    assert all(u == 0.0 for u in lost[LOST_STEPS:]), lost
    assert loop.actuator_lost
    # It comes back: its first report (of the 0 it got) ends the loss.
    loop.on_applied(0.0, 22.0)
    back = run(loop, muscle, 1, t0=22.0)
    assert back[0] > 0.0 and not loop.actuator_lost


def test_an_unconfirmed_command_is_not_read_as_a_muscle_without_gain():
    # A restarting driver reports its start-up zero before it hears any command: the
    # first move after the outage is not applied although a report arrived.
    loop = make_loop()
    period = loop.config.period_s
    muscle = DelayedMuscle(period)
    loop.set_setpoint(SETPOINT_N, 0.0)
    run(loop, muscle, int(20.0 / period))
    run(loop, muscle, 10, t0=20.0, applied=False)
    gain = loop.controller.gain_factor
    loop.on_applied(0.0, 22.0)
    moves = run(loop, muscle, 2, t0=22.0, applied=False)
    assert moves[0] > 0.0
    # Taken as applied, the unheard move read as a far weaker muscle (live: 0.25, the floor).
    # The actuator is back with the report: the MPC started afresh (the model's gain, its
    # prior), and the unheard move did not lower it.
    assert loop.controller.gain_factor >= 0.98 * min(gain, 1.0)
    muscle.peak = 0.0
    run(loop, muscle, int(10.0 / period), t0=22.4)
    assert muscle.peak - SETPOINT_N <= 0.001
