"""
Lowering a grip at the shipped defaults: the composed sim hand, every finger 90 -> 30 mN.

A plain rclpy planner (``step_planner``: one JointState publisher with the default QoS, one
``force_status`` reader) steps the five fingers of the composed ``hand``
(config/hbs2_hand.yaml, sim backend) to 90 mN, waits until they report settled, and lowers
them to 30 mN. An object held at 30 mN must not slip on the way: no finger's force, read
noise-free on the sim bus as a probe on the muscle would, goes below 29 mN, and every finger
settles at 30 mN. Then back up to 90 mN, and settled there; its overshoot is printed (with
``pipeline_watch``'s word when the machine stalled the finger's pipeline): the MPC lands in
one move, and on this loaded machine a landing held a few ms longer than planned passed
90 mN by 1-1.5 mN with the pipeline on schedule (the bench has the price of a missed
sample). Once on the linear muscle of the
config, once on the thermal plant (``plant: thermal``), which is not the law's model. How
long it takes against the cooling bound belongs to the bench (``make bench``,
doc/performance.md); the times are printed here, not asserted.
"""

import pytest
from step_planner import planned_hand
import yaml

from tcp_muscle_control.hand_names import FINGERS

pytestmark = pytest.mark.system

HIGH_N = 0.090
LOW_N = 0.030
FLOOR_N = 0.029
BAND_N = 0.002


@pytest.fixture(scope='module', params=('linear', 'thermal'))
def planner(request, tmp_path_factory):
    directory = tmp_path_factory.mktemp(f'step_down_{request.param}')
    plant = directory / 'plant.yaml'
    plant.write_text(yaml.safe_dump(
        {'/**/muscle_sim': {'ros__parameters': {'plant': request.param}}}))
    with planned_hand(directory, ('--params-file', str(plant))) as p:
        p.plant = request.param
        yield p


def test_every_finger_lowered_90_to_30_mn_stays_above_29_mn_and_rises_again(planner):
    planner.command(HIGH_N)
    assert planner.spin_until(lambda: planner.settled_at(HIGH_N), 60.0), \
        f'not settled at 90 mN: {planner.status}\n{planner.log_path.read_text()[-3000:]}'
    start = planner.command(LOW_N)
    assert planner.spin_until(lambda: planner.settled_at(LOW_N), 40.0), \
        f'not settled at 30 mN: {planner.status}'
    after = [(t - start, f) for t, f in planner.trace if t >= start]
    for finger in FINGERS:
        lowest = min(f[finger] for _, f in after)
        outside = [t for t, f in after if abs(f[finger] - LOW_N) > BAND_N]
        print(f'{planner.plant} {finger}: lowest {1000 * lowest:.2f} mN, within 2 mN of '
              f'30 mN after {outside[-1] if outside else 0.0:.2f} s')
        assert lowest >= FLOOR_N, f'{finger} fell to {1000 * lowest:.2f} mN'
    start = planner.command(HIGH_N)
    assert planner.spin_until(lambda: planner.settled_at(HIGH_N), 40.0), \
        f'not settled at 90 mN again: {planner.status}'
    done = planner.trace[-1][0]
    after = [(t - start, f) for t, f in planner.trace if t >= start]
    for finger in FINGERS:
        over = max(f[finger] for _, f in after) - HIGH_N
        outside = [t for t, f in after if abs(f[finger] - HIGH_N) > BAND_N]
        stall = planner.watch.stall(finger, start, done)
        print(f'{planner.plant} {finger}: 30 -> 90 mN {1000 * over:+.2f} mN over, within 2 mN '
              f'after {outside[-1] if outside else 0.0:.2f} s'
              + (f' (stalled: {stall})' if stall else ''))
