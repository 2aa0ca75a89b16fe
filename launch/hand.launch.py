"""
Launch the HBS 2.0 hand as separate processes: the same graph as the ``hand`` executable.

One process per node: ``/hand/dac_driver``, ``/hand/muscle_sim`` (backend sim only),
``/hand/load_cell_driver`` and ``/hand/<finger>/force_controller`` for the five fingers,
all given the same parameter file. See ``doc/bringup.md``.

    ros2 launch tcp_muscle_control hand.launch.py
    ros2 launch tcp_muscle_control hand.launch.py backend:=spidev params_file:=/path/x.yaml
    ros2 launch tcp_muscle_control hand.launch.py muscle_driver:=pwm

``muscle_driver`` chooses the muscle driver: ``dac`` (``dac_driver``, default) or ``pwm``
(``pwm_driver``, a PCA9685; its backend is ``i2c`` when ``backend`` is ``spidev``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import LaunchConfigurationEquals
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

PACKAGE = 'tcp_muscle_control'
FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')
CONFIG_FILE = os.path.join('config', 'hbs2_hand.yaml')


def generate_launch_description():
    default_config = os.path.join(get_package_share_directory(PACKAGE), CONFIG_FILE)
    config = LaunchConfiguration('params_file')
    backend = LaunchConfiguration('backend')
    sim_bus = LaunchConfiguration('sim_bus')
    # A dict after the file is written under the node's full name, so it overrides the
    # file's own section for that node (a -p argument would not: it applies to /**).
    wiring = {'backend': backend, 'sim_bus': sim_bus}
    actions = [
        DeclareLaunchArgument('backend', default_value='sim', choices=['sim', 'spidev'],
                              description='Hardware backend of the drivers; sim adds the '
                                          'muscle simulator.'),
        DeclareLaunchArgument('params_file', default_value=default_config,
                              description='rcl parameter file for every node.'),
        DeclareLaunchArgument('sim_bus', default_value='tcp_muscle_sim',
                              description='Name of the shared-memory sim bus (sim backend).'),
        DeclareLaunchArgument('muscle_driver', default_value='dac', choices=['dac', 'pwm'],
                              description='Muscle driver: dac (TLV5628) or pwm (PCA9685).'),
        # The muscle driver first: it writes 0 to every output before anything else runs.
        Node(package=PACKAGE, executable='dac_driver', name='dac_driver', namespace='/hand',
             parameters=[config, wiring], output='screen',
             condition=LaunchConfigurationEquals('muscle_driver', 'dac')),
        Node(package=PACKAGE, executable='pwm_driver', name='pwm_driver', namespace='/hand',
             parameters=[config, {'sim_bus': sim_bus, 'backend': PythonExpression(
                 ["'i2c' if '", backend, "' == 'spidev' else '", backend, "'"])}],
             output='screen', condition=LaunchConfigurationEquals('muscle_driver', 'pwm')),
        Node(package=PACKAGE, executable='muscle_sim', name='muscle_sim', namespace='/hand',
             parameters=[config, {'sim_bus': sim_bus,
                                  'muscle_driver': LaunchConfiguration('muscle_driver')}],
             output='screen', condition=LaunchConfigurationEquals('backend', 'sim')),
        Node(package=PACKAGE, executable='load_cell_driver', name='load_cell_driver',
             namespace='/hand', parameters=[config, wiring], output='screen'),
    ]
    for finger in FINGERS:
        actions.append(Node(package=PACKAGE, executable='force_controller',
                            name='force_controller', namespace=f'/hand/{finger}',
                            parameters=[config, {'finger': finger}], output='screen'))
    return LaunchDescription(actions)
