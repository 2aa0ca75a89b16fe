"""
``mjcf``: write the MuJoCo hand's files as the plant generates them, for MuJoCo's own tools.

    python -m tcp_muscle_control.tools.mjcf --out DIR

Writes ``DIR/hbs2_hand.xml`` and ``DIR/scene.xml`` (mujoco_menagerie's layout: the scene
includes the hand) from ``urdf/hbs2_hand_dimensions.yaml`` and muscle_sim's default object,
so ``python -m mujoco.viewer --mjcf=DIR/scene.xml`` (from the full ``mujoco`` package) shows
the hand the simulation runs. The plant itself generates the same text at start-up; nothing
is committed, so no copy of a dimension can drift from the dimensions file (doc/mujoco.md).
"""

import argparse
from pathlib import Path
import sys

from tcp_muscle_control.sim.mujoco_model import HAND_FILE, hand_mjcf, SCENE_FILE, scene_mjcf
from tcp_muscle_control.sim.mujoco_plant import DEFAULTS, object_spec


def write(out_dir):
    """Write the hand and the scene into ``out_dir``; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    hand, scene = out_dir / HAND_FILE, out_dir / SCENE_FILE
    hand.write_text(hand_mjcf())
    scene.write_text(scene_mjcf(object_spec(DEFAULTS), timestep_s=DEFAULTS['mujoco.timestep_s']))
    return hand, scene


def main(args=None):
    parser = argparse.ArgumentParser(prog='mjcf', description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, required=True, help='directory for the two files')
    opts = parser.parse_args(sys.argv[1:] if args is None else args)
    for path in write(opts.out):
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
