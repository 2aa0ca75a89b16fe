"""
``moveit_config``: write the hand's MoveIt and RViz files from its description.

    moveit_config                              # config/moveit/ and config/hand.rviz
    moveit_config --prefix left_ --namespace left_hand --out my_robot_config/

Writes ``hbs2_hand.srdf`` (group ``<prefix>hand``, states ``open`` and ``close``, the end
effector, the disabled collision pairs that
:func:`~tcp_muscle_control.description.moveit.disabled_pairs` computes),
``moveit_controllers.yaml`` and ``joint_limits.yaml`` into ``<out>/moveit/``, and
``hand.rviz`` (RobotModel, TF, the five forces as WrenchStamped in their load-cell frames)
into ``<out>``. The package's own files are this command's output for the default prefix and
namespace; test_moveit_config checks that they are.
"""

import argparse
from pathlib import Path
import sys

import yaml

from tcp_muscle_control.description import moveit
from tcp_muscle_control.description.files import expand
from tcp_muscle_control.description.model import HandModel
from tcp_muscle_control.hand_names import check_namespace, finger_topic, FINGERS, hand_topic

COLOURS = {'thumb': '239; 41; 41', 'index': '252; 175; 62', 'middle': '138; 226; 52',
           'ring': '114; 159; 207', 'little': '173; 127; 168'}


def rviz(model, namespace):
    """Return the RViz configuration of the hand in ``namespace`` as YAML text."""
    latched = {'Depth': 1, 'Durability Policy': 'Transient Local', 'History Policy':
               'Keep Last', 'Reliability Policy': 'Reliable'}
    displays = [
        {'Class': 'rviz_default_plugins/RobotModel', 'Name': 'RobotModel', 'Enabled': True,
         'Description Source': 'Topic',
         'Description Topic': dict(latched, Value=hand_topic(namespace, 'robot_description')),
         'Visual Enabled': True, 'Collision Enabled': False},
        {'Class': 'rviz_default_plugins/TF', 'Name': 'TF', 'Enabled': True,
         'Show Names': False, 'Marker Scale': 0.05},
    ]
    for finger in FINGERS:
        displays.append({
            'Class': 'rviz_default_plugins/Wrench', 'Name': f'{finger} force',
            'Enabled': True, 'Color': COLOURS[finger], 'Force Arrow Scale': 0.5,
            'Torque Arrow Scale': 0.5, 'Arrow Width': 0.3, 'History Length': 1,
            'Topic': {'Value': finger_topic(namespace, finger, 'force'), 'Depth': 5,
                      'Durability Policy': 'Volatile', 'History Policy': 'Keep Last',
                      'Reliability Policy': 'Best Effort'}})
    config = {
        'Panels': [{'Class': 'rviz_common/Displays', 'Name': 'Displays'}],
        'Visualization Manager': {
            'Class': '', 'Displays': displays, 'Enabled': True,
            'Global Options': {'Fixed Frame': model.robot.get_root(), 'Frame Rate': 30,
                               'Background Color': '48; 48; 48'},
            'Name': 'root',
            'Tools': [{'Class': 'rviz_default_plugins/MoveCamera'}],
            'Views': {'Current': {'Class': 'rviz_default_plugins/Orbit', 'Distance': 0.45,
                                  'Focal Point': {'X': 0.0, 'Y': 0.0, 'Z': 0.08},
                                  'Pitch': 0.5, 'Yaw': 0.8, 'Name': 'Current View'}}},
        'Window Geometry': {'Height': 800, 'Width': 1200},
    }
    header = ('# RViz: the HBS 2.0 hand (written by tools/moveit_config; doc/description.md).\n'
              '# Start the hand with its description: hand --description (pip path), or\n'
              '# hand.launch.py description:=true; then: rviz2 -d hand.rviz\n')
    return header + yaml.safe_dump(config, sort_keys=False)


def files(prefix='', namespace='hand'):
    """Return ``{relative path: text}`` of every file this command writes."""
    model = HandModel(expand(prefix), prefix)
    ns = check_namespace(namespace)
    return {
        'moveit/hbs2_hand.srdf': moveit.srdf(model),
        'moveit/moveit_controllers.yaml': moveit.controllers_yaml(model, ns.strip('/')),
        'moveit/joint_limits.yaml': moveit.joint_limits_yaml(model),
        'hand.rviz': rviz(model, ns),
    }


def main(args=None):
    """Write the files; return the exit status."""
    parser = argparse.ArgumentParser(prog='moveit_config',
                                     description=__doc__.split('\n')[1].strip())
    parser.add_argument('--prefix', default='', help="the description's prefix")
    parser.add_argument('--namespace', default='hand', help='the hand namespace')
    parser.add_argument('--out', type=Path, default=Path('config'),
                        help='the directory (default config/)')
    opts = parser.parse_args(sys.argv[1:] if args is None else args)
    for name, text in files(opts.prefix, opts.namespace).items():
        path = opts.out / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
