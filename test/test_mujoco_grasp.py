"""
Grasping in physics: the MuJoCo plant holds, lets slip and loses the 3 g cylinder.

Pure tests of the plant (no DDS): a PI loop per finger on the load cell's force stands in for
the force controllers (which test_mujoco_hand.py runs over DDS), 50 Hz, the heat and the
physics at the plant's 500 Hz. The cylinder stands on a pedestal in the palm; once the grasp
is closed the pedestal is lowered away (``support_drop_m``), so only the grasp holds it.

Why 3 g at 80 mN: an 80 mN tendon on 5 mm moment arms gives each joint 0.4 mN m, of which the
return springs (set so a free finger closes at 30 mN) take about 0.15 mN m where the fingers
meet the cylinder; the four fingers then press with 6 to 9 mN each and the thumb, opposite
them, with about 11 mN, and the palm answers, so friction 1.0 holds up to about 80 mN, and 3 g
weighs 29 mN. At 20
mN per finger the springs take most of the tendon's torque, the normal forces fall to about
1 mN and the cylinder slides out.
"""

import copy

import numpy as np
import pytest

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.sim.mujoco_plant import DEFAULTS, MujocoHandPlant
from tcp_muscle_control.sim.muscle_plant import FingerPlant

pytest.importorskip('mujoco')

pytestmark = pytest.mark.unit

SAMPLE_S = 0.02
GRASP_N = 0.080
GAIN = 4.0      # amplifier: muscle V per DAC V


class Grasp:
    """The plant and a PI loop per finger on its load cell, in DAC volts."""

    def __init__(self):
        plants = {f: FingerPlant(i, AmplifierCalibration(GAIN, 0.0), -0.1837, 0.004313)
                  for i, f in enumerate(FINGERS)}
        self.plant = MujocoHandPlant(plants, DEFAULTS['mujoco.timestep_s'])
        self.integral = dict.fromkeys(FINGERS, 0.0)
        self.volts = [0.0] * 8
        self.forces = []

    def run(self, seconds, target_n, every=None):
        """Hold ``target_n`` on every finger for ``seconds``; ``every`` sees each sample."""
        for _ in range(int(round(seconds / SAMPLE_S))):
            for i, f in enumerate(FINGERS):
                error = target_n - self.plant.true_force(f)
                self.integral[f] = min(max(self.integral[f] + 40.0 * error * SAMPLE_S, 0.0),
                                       2.5)
                self.volts[i] = min(max(self.integral[f] + 20.0 * error, 0.0), 3.0)
            self.plant.advance(SAMPLE_S, self.volts)
            if every is not None:
                every(self.plant)

    def touching(self):
        return [f for f, c in self.plant.grasp_state().fingers.items() if c.touching]

    def slips(self):
        return {f: c.slips for f, c in self.plant.grasp_state().fingers.items()}

    def friction_limit_n(self):
        """mu times the fingers' normal forces and the palm's answer to them, N."""
        normal = sum(c.normal_force_n for c in self.plant.grasp_state().fingers.values())
        return self.plant.obj.friction * 2.0 * normal


@pytest.fixture(scope='module')
def closed():
    """Closed on the cylinder at 80 mN per finger, the pedestal still under it."""
    grasp = Grasp()
    grasp.run(12.0, GRASP_N)
    return grasp


@pytest.fixture
def held(closed):
    """The closed grasp with the pedestal lowered 3 cm away: only the grasp holds it."""
    grasp = copy.deepcopy(closed)
    start = grasp.plant.object_height_m()
    grasp.plant.set_support_drop(0.03)
    grasp.run(2.0, GRASP_N)
    grasp.start_m = start
    return grasp


def weight_n(plant):
    return plant.obj.mass_kg * 9.81


def test_closing_reaches_the_cylinder_at_80_mN(closed):
    plant = closed.plant
    for f in FINGERS:
        assert plant.true_force(f) == pytest.approx(GRASP_N, abs=0.002), f
    # All five close on it: the four fingers from the fingertips' side, the thumb, in
    # opposition, from the wrist's.
    assert set(closed.touching()) == set(FINGERS)
    assert plant.grip() > 0.5


def test_a_grasp_at_80_mN_holds_the_cylinder_against_gravity(held):
    plant = held.plant
    assert plant.support_height_m() == pytest.approx(0.03, abs=1e-6)
    fallen = held.start_m - plant.object_height_m()
    assert fallen < 0.002, fallen
    assert held.friction_limit_n() > weight_n(plant)
    before = held.slips()
    held.run(2.0, GRASP_N)
    assert held.start_m - plant.object_height_m() < 0.002
    assert held.slips() == before


def test_forces_below_the_friction_limit_let_it_slip(held):
    plant = held.plant
    before = held.slips()
    limits = []
    held.run(3.0, 0.020, every=lambda p: limits.append(held.friction_limit_n()))
    assert min(limits) < weight_n(plant)
    fallen = held.start_m - plant.object_height_m()
    assert fallen > 0.02, fallen
    after = held.slips()
    assert any(after[f] > before[f] for f in FINGERS), (before, after)


def test_a_pull_shows_as_a_force_drop_and_a_slip_event(held):
    plant = held.plant
    touching = held.touching()
    assert touching
    before = held.slips()
    lowest = dict.fromkeys(FINGERS, np.inf)

    def watch(p):
        for f in FINGERS:
            lowest[f] = min(lowest[f], p.true_force(f))

    # The pedestal out of the way: the grasp still holds the cylinder.
    plant.set_support_drop(0.15)
    held.run(7.0, GRASP_N)
    assert held.start_m - plant.object_height_m() < 0.002
    assert held.touching() == touching
    plant.set_pull(0.3)
    held.run(1.0, GRASP_N, every=watch)
    assert plant.taken
    assert held.start_m - plant.object_height_m() > 0.09
    assert not held.touching()
    after = held.slips()
    slipped = [f for f in touching if after[f] > before[f]]
    assert slipped, (before, after)
    for f in FINGERS:
        # A finger the object held open closes on nothing: its tendon slackens; one that
        # touched nothing keeps its force.
        if f in touching:
            assert lowest[f] < GRASP_N - 0.005, (f, lowest[f])
        else:
            assert lowest[f] > GRASP_N - 0.002, (f, lowest[f])
