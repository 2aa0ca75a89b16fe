"""
Simulated step response of the five HBS 2.0 fingers on the pure core, printed as a table.

No ROS involved: each finger's controller is built from the params file exactly as its node
would build it, and run against the configured muscle model. Usage::

    step_table [--params-file config/hbs2_hand.yaml] [--setpoint-n 0.1] [--controller pi]
"""

import argparse
from pathlib import Path
import sys

import numpy as np

from tcp_muscle_control.control.factory import CONTROLLER_TYPES
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.offline.simulation import (minimum_settling_time_s, ramped_step, simulate,
                                                   step_metrics)
from tcp_muscle_control.params.controller import load_hand_config
from tcp_muscle_control.params.files import ConfigError
from tcp_muscle_control.params.muscle_sim import load_model

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'hbs2_hand.yaml'


def finger_rows(params_file, setpoint_n, duration_s=30.0, kind=None, noise_n=0.0,
                disturbance_n=0.0, seed=0):
    """
    Simulate a 1 s-ramped step for each finger and return one metrics dict per finger.

    :param kind: override every finger's controller type (default: as configured).
    """
    hand = load_hand_config(params_file)
    rows = []
    for finger in FINGERS:
        cfg = hand[finger]
        model = load_model(params_file, finger=finger)
        ctrl = cfg.make_controller(kind)
        ref = ramped_step(setpoint_n, duration_s, model.period_s)
        res = simulate(model, ctrl, ref, noise_n=noise_n, disturbance_n=disturbance_n,
                       rng=np.random.default_rng(seed))
        metrics = step_metrics(res.t_s[0], res.force_n[0], setpoint_n, res.u_v2[0])
        v_max = ctrl.v_max_v if ctrl.v_max_v is not None else np.sqrt(np.max(res.u_v2))
        metrics['bound_s'] = minimum_settling_time_s(model, setpoint_n, v_max)
        metrics.update(finger=finger, controller=ctrl.kind)
        rows.append(metrics)
    return rows


def format_table(rows):
    """Format :func:`finger_rows` output as a fixed-width table."""
    head = (f'{"finger":<8}{"law":<10}{"rise s":>8}{"settle s":>10}{"bound s":>9}'
            f'{"overshoot mN":>14}{"ss err mN":>11}{"peak V":>8}')
    lines = [head, '-' * len(head)]
    for r in rows:
        lines.append(
            f'{r["finger"]:<8}{r["controller"]:<10}{r["rise_time_s"]:>8.2f}'
            f'{r["settling_time_s"]:>10.2f}{r["bound_s"]:>9.2f}{1e3 * r["overshoot_n"]:>14.2f}'
            f'{1e3 * r["steady_state_error_n"]:>11.2f}{r["max_voltage_v"]:>8.2f}')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--params-file', default=str(DEFAULT_CONFIG))
    parser.add_argument('--setpoint-n', type=float, default=0.1)
    parser.add_argument('--duration-s', type=float, default=30.0)
    parser.add_argument('--controller', choices=CONTROLLER_TYPES)
    parser.add_argument('--noise-n', type=float, default=0.0)
    parser.add_argument('--disturbance-n', type=float, default=0.0)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    try:
        rows = finger_rows(args.params_file, args.setpoint_n, args.duration_s, args.controller,
                           args.noise_n, args.disturbance_n, args.seed)
    except ConfigError as exc:
        print(f'step_table: {exc}', file=sys.stderr)
        return 2
    print(f'Step to {1e3 * args.setpoint_n:.0f} mN (1 s ramp), settling band +-2 mN; '
          "bound = minimum-time settling at the law's V_max")
    print(format_table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
