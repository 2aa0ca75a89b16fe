"""
Launch the HBS 2.0 hand as separate processes: the same graph as the ``hand`` executable.

One process per node, in the hand namespace ``<ns>`` given by the ``namespace`` argument
(default ``hand``, relative, so an including launch file's ``PushRosNamespace`` goes in
front of it): ``<ns>/dac_driver``, ``<ns>/muscle_sim`` (backend sim only),
``<ns>/load_cell_driver`` and ``<ns>/<finger>/force_controller`` for the five fingers, all
given the same parameter file, whose sections match any namespace. See ``doc/bringup.md``.

    ros2 launch tcp_muscle_control hand.launch.py
    ros2 launch tcp_muscle_control hand.launch.py backend:=spidev params_file:=/path/x.yaml
    ros2 launch tcp_muscle_control hand.launch.py namespace:=left_hand frame_prefix:=left_

Two hands: include this file twice, with ``namespace:=left_hand`` and
``namespace:=right_hand``; each gets its own topics, parameters and (sim) bus.
    ros2 launch tcp_muscle_control hand.launch.py muscle_driver:=pwm

``muscle_driver`` chooses the muscle driver: ``dac`` (``dac_driver``, default) or ``pwm``
(``pwm_driver``, a PCA9685; its backend is ``i2c`` when ``backend`` is ``spidev``).
"""

import os
import sys

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import EqualsSubstitution, LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = 'tcp_muscle_control'
FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')
CONFIG_FILE = os.path.join('config', 'hbs2_hand.yaml')


def check_namespace(context):
    """Refuse an invalid ``namespace`` argument before any process starts: exit status 2."""
    from tcp_muscle_control.core.names import check_namespace as check, NamespaceError
    value = LaunchConfiguration('namespace').perform(context)
    try:
        check(value)
    except NamespaceError as exc:
        print(f'hand.launch.py: argument namespace: {exc}', file=sys.stderr)
        # SystemExit passes through the launch service, which has started nothing yet.
        raise SystemExit(2) from None
    return []


def generate_launch_description():
    default_config = os.path.join(get_package_share_directory(PACKAGE), CONFIG_FILE)
    config = LaunchConfiguration('params_file')
    backend = LaunchConfiguration('backend')
    sim_bus = LaunchConfiguration('sim_bus')
    namespace = LaunchConfiguration('namespace')
    muscle_driver = LaunchConfiguration('muscle_driver')
    # A dict after the file is written under the node's full name, so it overrides the
    # file's own section for that node (a -p argument would not: it applies to /**).
    wiring = {'backend': backend, 'sim_bus': sim_bus}
    actions = [
        DeclareLaunchArgument('namespace', default_value='hand',
                              description='Namespace of the hand, relative so that an '
                                          'including PushRosNamespace goes in front of it; '
                                          'the drivers run in it, each controller in '
                                          '<namespace>/<finger>.'),
        DeclareLaunchArgument('backend', default_value='sim', choices=['sim', 'spidev'],
                              description='Hardware backend of the drivers; sim adds the '
                                          'muscle simulator.'),
        DeclareLaunchArgument('params_file', default_value=default_config,
                              description='rcl parameter file for every node.'),
        DeclareLaunchArgument('sim_bus', default_value='',
                              description='Name of the shared-memory sim bus (sim backend); '
                                          'empty: the one of the namespace.'),
        DeclareLaunchArgument('frame_prefix', default_value='',
                              description='Prefix of the frame ids of the load cells (e.g. '
                                          'left_), so that the frames of two hands differ.'),
        DeclareLaunchArgument('muscle_driver', default_value='dac', choices=['dac', 'pwm'],
                              description='Muscle driver: dac (TLV5628) or pwm (PCA9685).'),
        OpaqueFunction(function=check_namespace),
        # The muscle driver first: it writes 0 to every output before anything else runs.
        Node(package=PACKAGE, executable='dac_driver', name='dac_driver', namespace=namespace,
             parameters=[config, wiring], output='screen',
             condition=IfCondition(EqualsSubstitution(muscle_driver, 'dac'))),
        Node(package=PACKAGE, executable='pwm_driver', name='pwm_driver', namespace=namespace,
             parameters=[config, {'sim_bus': sim_bus, 'backend': PythonExpression(
                 ["'i2c' if '", backend, "' == 'spidev' else '", backend, "'"])}],
             output='screen', condition=IfCondition(EqualsSubstitution(muscle_driver, 'pwm'))),
        Node(package=PACKAGE, executable='muscle_sim', name='muscle_sim', namespace=namespace,
             parameters=[config, {'sim_bus': sim_bus, 'muscle_driver': muscle_driver}],
             output='screen', condition=IfCondition(EqualsSubstitution(backend, 'sim'))),
        Node(package=PACKAGE, executable='load_cell_driver', name='load_cell_driver',
             namespace=namespace,
             parameters=[config, wiring, {'frame_prefix': LaunchConfiguration('frame_prefix')}],
             output='screen'),
    ]
    for finger in FINGERS:
        actions.append(Node(package=PACKAGE, executable='force_controller',
                            name='force_controller', namespace=[namespace, '/' + finger],
                            parameters=[config, {'finger': finger}], output='screen'))
    return LaunchDescription(actions)
