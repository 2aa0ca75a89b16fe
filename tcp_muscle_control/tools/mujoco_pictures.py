"""
``mujoco_pictures``: offscreen pictures of the MuJoCo hand in the poses a planner saw.

    python -m tcp_muscle_control.tools.mujoco_pictures STATES.json --out DIR

``STATES.json`` maps a picture's name to ``{"positions": {joint: rad}, "object_xyz_m":
[x, y, z], "object_quat": [w, x, y, z]}``: what ``<ns>/joint_states`` and
``<ns>/object_pose`` carried (``demo --plant mujoco`` writes it). Each pose is drawn from the
scene's ``grasp`` camera into ``DIR/grasp_<name>.png`` with MuJoCo's renderer, headless:
``MUJOCO_GL`` must name an offscreen backend (``osmesa``, Debian's ``libosmesa6``, or
``egl``) before mujoco is imported, so the demo runs this in a child process with it set.
Where no GL context can be made it prints one line saying so and exits with status 3.
"""

import argparse
import json
import os
from pathlib import Path
import sys

from tcp_muscle_control.sim import mujoco_plant
from tcp_muscle_control.tools import extras

EXIT_NO_GL = 3
CAMERA = 'grasp'


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='mujoco_pictures', description=__doc__.split('\n\n')[0])
    parser.add_argument('states', type=Path, help='the poses, as JSON (see the module doc)')
    parser.add_argument('--out', type=Path, required=True, help='directory for the PNGs')
    parser.add_argument('--width', type=int, default=640)
    parser.add_argument('--height', type=int, default=480)
    return parser.parse_args(argv)


def render(states, out_dir, width=640, height=480):
    """
    Draw every pose of ``states``; return the paths written.

    :raises RuntimeError: from MuJoCo when no GL context can be made.
    """
    from matplotlib import image
    mj = mujoco_plant.require_mujoco()
    model = mujoco_plant.build_model(mujoco_plant.object_spec(mujoco_plant.DEFAULTS),
                                     mujoco_plant.DEFAULTS['mujoco.timestep_s'])
    data = mj.MjData(model)
    renderer = mj.Renderer(model, height, width)
    paths = []
    try:
        for name, state in states.items():
            mujoco_plant.pose_scene(model, data, state['positions'],
                                    state.get('object_xyz_m'), state.get('object_quat'))
            renderer.update_scene(data, camera=CAMERA)
            path = out_dir / f'grasp_{name}.png'
            image.imsave(path, renderer.render())
            paths.append(path)
    finally:
        renderer.close()
    return paths


def main(args=None):
    opts = parse_args(sys.argv[1:] if args is None else args)
    try:
        extras.require('mujoco_pictures', 'mujoco', 'matplotlib')
    except extras.MissingPackage as missing:
        return extras.report(missing)
    except Exception as exc:  # a GL backend that fails to load fails mujoco's import
        print(f'mujoco_pictures: no OpenGL for offscreen pictures (MUJOCO_GL='
              f'{os.environ.get("MUJOCO_GL", "")}): {exc}', file=sys.stderr)
        return EXIT_NO_GL
    states = json.loads(opts.states.read_text())
    opts.out.mkdir(parents=True, exist_ok=True)
    try:
        paths = render(states, opts.out, opts.width, opts.height)
    except Exception as exc:  # MuJoCo raises plain exceptions when no GL context is made
        print(f'mujoco_pictures: no OpenGL for offscreen pictures (MUJOCO_GL='
              f'{os.environ.get("MUJOCO_GL", "")}): {exc}', file=sys.stderr)
        return EXIT_NO_GL
    for path in paths:
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
