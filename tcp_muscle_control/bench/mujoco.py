"""
``make bench-mujoco``: the hand config's controllers on the MuJoCo plant, the object held.

Pure core and a command line. For each controller (``tsk``, the hand config's default with
Table 6's gains, and ``mpc``), the five fingers of one
:class:`~tcp_muscle_control.sim.mujoco_plant.MujocoHandPlant` close on the 3 g cylinder at 80
mN, the pedestal is lowered away (the grasp alone holds it), and every finger steps up to
100 mN, down to 70 mN and back to 80 mN, one step every ``step_s``. Each finger's law runs
at the config's period on the load cell's force; its V**2 goes to the plant as a DAC voltage
through the amplifier (the chips and DDS are not in the loop: ``demo --plant mujoco`` and
test_mujoco_hand.py run those). Reported per controller and step: the worst settling time
(+-2 mN) and overshoot over the fingers, the mean steady-state error, whether the cylinder
stayed held (fallen < 2 mm), and the real-time factor and CPU of the whole run (simulated
time over wall time and over this process's CPU time), beside the same schedule on the
thermal plant (isometric muscles, no physics) as the reference within the run.

With ``--hand`` it also runs the composed ``hand`` executable (chips, drivers, the five
controllers and the simulator in one process, over DDS on localhost) on each plant, holding
80 mN on every finger, and reports its CPU over ``HAND_WINDOW_S`` once the grasp holds: the
MuJoCo plant's cost beside the hand, as a ratio to the thermal plant's within the run.

    python -m tcp_muscle_control.bench.mujoco [--config config/hbs2_hand.yaml] [--out DIR]
        [--hand]
"""

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time
import uuid

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tcp_muscle_control.bench.mpc_targets import finger_configs
from tcp_muscle_control.bench.procs import stop
from tcp_muscle_control.hand_names import DEFAULT_NAMESPACE, FINGERS
from tcp_muscle_control.hw.tlv5628 import AmplifierCalibration
from tcp_muscle_control.offline.simulation import SETTLING_BAND_N
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.muscle_sim import NODE_NAME
from tcp_muscle_control.sim.mujoco_plant import DEFAULTS, MujocoHandPlant
from tcp_muscle_control.sim.muscle_plant import FingerPlant
from tcp_muscle_control.sim.sim_bus import SimBus
from tcp_muscle_control.sim.thermal_plant import ThermalHandPlant

REPO = Path(__file__).resolve().parents[2]
CLOSE_N = 0.080
CLOSE_S = 15.0
SUPPORT_DROP_M = 0.03
SUPPORT_S = 3.0
STEPS_N = (0.100, 0.070, 0.080)
STEP_S = 20.0
HELD_M = 0.002
CONTROLLERS = ('tsk_table6', 'mpc')
HAND = 'tcp_muscle_control.nodes.hand'
HAND_SETTLE_S = 15.0
HAND_WINDOW_S = 20.0


def finger_plants(config_path):
    """Return ``{finger: FingerPlant}`` of the hand config's muscle_sim (model, amplifier)."""
    raw = ParamFile(config_path).node_params(NODE_NAME)
    a_c, b_c = raw.get('model.a_c', -0.1837), raw.get('model.b_c', 0.004313)
    return {f: FingerPlant(i, AmplifierCalibration(4.0, 0.0),
                           raw.get(f'{f}.model.a_c', a_c), raw.get(f'{f}.model.b_c', b_c))
            for i, f in enumerate(FINGERS)}


def step_row(t, force, start_s, before_n, target_n):
    """Settling (+-2 mN, from the step), overshoot past the target, steady-state error."""
    sign = 1.0 if target_n >= before_n else -1.0
    after = t >= start_s
    t, y = t[after], force[after]
    outside = np.nonzero(np.abs(y - target_n) > SETTLING_BAND_N)[0]
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] == y.size - 1:
        settle = math.inf
    else:
        settle = float(t[outside[-1] + 1] - start_s)
    entered = np.nonzero(sign * (y - target_n) >= -SETTLING_BAND_N)[0]
    over = float(max(np.max(sign * (y[entered[0]:] - target_n)), 0.0)) if entered.size else 0.0
    tail = t >= t[-1] - 5.0
    return {'settling_time_s': settle, 'overshoot_n': over,
            'steady_state_error_n': float(np.mean(target_n - y[tail]))}


def run(plant, configs, period_s):
    """
    Run the schedule on ``plant`` with ``{finger: FingerConfig}``; return the traces and costs.

    :return: ``{'t', 'force': {finger: array}, 'steps': [...], 'sim_s', 'wall_s', 'cpu_s',
        'fallen_m'}``.
    """
    laws = {f: cfg.make_controller() for f, cfg in configs.items()}
    gain = {f: p.amplifier.gain for f, p in plant.fingers.items()}
    schedule = [(0.0, CLOSE_N)]
    t_next = CLOSE_S + SUPPORT_S
    for target in STEPS_N:
        schedule.append((t_next, target))
        t_next += STEP_S
    end_s = t_next
    volts = [0.0] * 8
    times, forces, heights = [], {f: [] for f in FINGERS}, []
    held_from = None
    wall0, cpu0 = time.perf_counter(), time.process_time()
    t = 0.0
    while t < end_s - 1e-9:
        target = [s for s in schedule if s[0] <= t + 1e-9][-1][1]
        if held_from is None and t >= CLOSE_S and hasattr(plant, 'set_support_drop'):
            held_from = plant.object_height_m()
            plant.set_support_drop(SUPPORT_DROP_M)
        for i, f in enumerate(FINGERS):
            y = plant.true_force(f)
            forces[f].append(y)
            u = max(float(laws[f].step(target, y)), 0.0)
            volts[i] = math.sqrt(u) / gain[f]
        times.append(t)
        heights.append(plant.object_height_m() if held_from is not None else math.nan)
        plant.advance(period_s, volts)
        t += period_s
    wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
    t_arr = np.array(times)
    steps = []
    before = CLOSE_N
    for start, target in schedule[1:]:
        window = (t_arr >= start - 1e-9) & (t_arr < start + STEP_S - 1e-9)
        rows = {f: step_row(t_arr[window], np.array(forces[f])[window], start, before, target)
                for f in FINGERS}
        fallen = held_from - np.array(heights)[window][-1] if held_from is not None \
            else math.nan
        steps.append({'from_n': before, 'to_n': target, 'fingers': rows, 'fallen_m': fallen})
        before = target
    fallen = (held_from - plant.object_height_m()) if held_from is not None else math.nan
    return {'t': t_arr, 'force': {f: np.array(v) for f, v in forces.items()}, 'steps': steps,
            'sim_s': end_s, 'wall_s': wall_s, 'cpu_s': cpu_s, 'fallen_m': fallen}


def run_bench(config_path, controllers=CONTROLLERS):
    """Run every controller on the MuJoCo plant and the thermal plant; return the results."""
    out = {}
    plants = finger_plants(config_path)
    for label in controllers:
        configs = {f: finger_configs(config_path, f)[label] for f in FINGERS}
        period_s = next(iter(configs.values())).values['sample_period_s']
        for kind, make in (('mujoco', MujocoHandPlant), ('thermal', ThermalHandPlant)):
            plant = make(plants, DEFAULTS['mujoco.timestep_s'])
            out[(label, kind)] = run(plant, configs, period_s)
    return out


def _rounded(value, digits):
    """``value`` to ``digits`` decimals, with no minus sign on a zero."""
    return f'{round(float(value), digits) + 0.0:.{digits}f}'


def report(results):
    """Return the Markdown tables of the results."""
    lines = ['| controller | step | worst settling s | worst overshoot mN | mean ss error mN | '
             'object fallen mm |', '| --- | --- | --- | --- | --- | --- |']
    for (label, kind), res in results.items():
        if kind != 'mujoco':
            continue
        for step in res['steps']:
            rows = step['fingers'].values()
            lines.append(
                f'| {label} | {step["from_n"] * 1e3:.0f} -> {step["to_n"] * 1e3:.0f} mN | '
                f'{max(r["settling_time_s"] for r in rows):.1f} | '
                f'{max(r["overshoot_n"] for r in rows) * 1e3:.2f} | '
                f'{_rounded(np.mean([r["steady_state_error_n"] for r in rows]) * 1e3, 2)} | '
                f'{_rounded(step["fallen_m"] * 1e3, 1)} |')
    lines += ['', '| controller | plant | real-time factor | CPU s per simulated s | '
              'CPU vs thermal |', '| --- | --- | --- | --- | --- |']
    for (label, kind), res in results.items():
        ref = results[(label, 'thermal')]
        lines.append(f'| {label} | {kind} | {res["sim_s"] / res["wall_s"]:.1f} | '
                     f'{res["cpu_s"] / res["sim_s"]:.3f} | '
                     f'{res["cpu_s"] / ref["cpu_s"]:.1f} |')
    return '\n'.join(lines)


def hand_cpu(plant, config_path, out_dir):
    """
    Run the composed hand on ``plant`` holding 80 mN; return its CPU and the forces held.

    :return: ``{'cpu_cores': CPU s per wall s over the window, 'forces_n': {finger: N}}``.
    """
    import psutil  # the bench extra: only --hand needs it

    fragment = out_dir / f'plant_{plant}.yaml'
    fragment.write_text(f'/**/muscle_sim:\n  ros__parameters:\n    plant: {plant}\n')
    bus = f'bench_mujoco_{os.getpid()}_{uuid.uuid4().hex[:6]}'
    log = open(out_dir / f'hand_{plant}.log', 'wb')
    proc = subprocess.Popen([sys.executable, '-m', HAND, '--sim-bus', bus, '--params-file',
                             str(config_path), '--ros-args', '--params-file', str(fragment)],
                            stdout=log, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(context=context)
    # A planner in the hand's namespace, its names relative as a user's would be.
    node = Node('bench_mujoco_planner', namespace=DEFAULT_NAMESPACE, context=context)
    forces = {}
    node.create_subscription(JointState, 'force_states',
                             lambda m: forces.update(zip(m.name, m.effort)), 10)
    pub = node.create_publisher(JointState, 'force_setpoints', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)

    try:
        deadline = time.monotonic() + 60.0
        while len(forces) < len(FINGERS) and time.monotonic() < deadline:
            spin(0.2)
        if len(forces) < len(FINGERS):
            raise RuntimeError(f'the hand on plant {plant} did not come up')
        spin(2.0)
        pub.publish(JointState(name=list(FINGERS), effort=[CLOSE_N] * len(FINGERS)))
        spin(HAND_SETTLE_S)
        ps = psutil.Process(proc.pid)
        before, wall0 = ps.cpu_times(), time.monotonic()
        spin(HAND_WINDOW_S)
        after, wall = ps.cpu_times(), time.monotonic() - wall0
        cpu = (after.user + after.system - before.user - before.system) / wall
        return {'cpu_cores': cpu, 'forces_n': dict(forces)}
    finally:
        pub.publish(JointState(name=list(FINGERS), effort=[0.0] * len(FINGERS)))
        spin(0.5)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop(proc)
        log.close()
        SimBus.unlink(bus)


def hand_report(hands):
    """Return the Markdown table of the composed hand's CPU on each plant."""
    lines = ['| plant | hand CPU, cores | vs thermal | forces held, mN |',
             '| --- | --- | --- | --- |']
    for plant, res in hands.items():
        held = ', '.join(f'{res["forces_n"][f] * 1e3:.1f}' for f in FINGERS)
        lines.append(f'| {plant} | {res["cpu_cores"]:.3f} | '
                     f'{res["cpu_cores"] / hands["thermal"]["cpu_cores"]:.2f} | {held} |')
    return '\n'.join(lines)


def main(args=None):
    parser = argparse.ArgumentParser(prog='bench-mujoco', description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', type=Path, default=REPO / 'config' / 'hbs2_hand.yaml')
    parser.add_argument('--out', type=Path, default=Path('bench_out'))
    parser.add_argument('--hand', action='store_true',
                        help='also run the composed hand on each plant and measure its CPU')
    opts = parser.parse_args(sys.argv[1:] if args is None else args)
    results = run_bench(opts.config)
    text = report(results)
    print(text)
    opts.out.mkdir(parents=True, exist_ok=True)
    if opts.hand:
        hands = {p: hand_cpu(p, opts.config, opts.out) for p in ('thermal', 'mujoco')}
        print()
        print(hand_report(hands))
    summary = {f'{label} {kind}': {'sim_s': r['sim_s'], 'wall_s': r['wall_s'],
                                   'cpu_s': r['cpu_s'], 'fallen_m': r['fallen_m'],
                                   'steps': r['steps']}
               for (label, kind), r in results.items()}
    path = opts.out / 'mujoco.json'
    path.write_text(json.dumps(summary, indent=1, default=float))
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
