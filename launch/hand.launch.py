"""
Launch the HBS 2.0 hand as separate processes: the same graph as the ``hand`` executable.

One process per node: ``/hand/dac_driver``, ``/hand/muscle_sim`` (backend sim only),
``/hand/load_cell_driver`` and ``/hand/<finger>/force_controller`` for the five fingers,
all given the same parameter file. See ``doc/bringup.md``.

    ros2 launch tcp_muscle_control hand.launch.py
    ros2 launch tcp_muscle_control hand.launch.py backend:=spidev params_file:=/path/x.yaml
    ros2 launch tcp_muscle_control hand.launch.py on_driver_exit:=shutdown respawn_delay:=1.0

Whenever the DAC driver's process exits, for any reason (SIGKILL, a crash), ``zero_outputs``
writes 0 to every channel; then the driver is respawned (``on_driver_exit:=respawn``, the
default) or the whole hand is shut down (``shutdown``). While launch itself shuts down it
starts no new process, so the zeroing then runs synchronously in the handler. The
controllers and the load-cell driver are respawned ``respawn_delay`` s after they die.
"""

import os
import subprocess

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, ExecuteProcess, LogInfo, OpaqueFunction,
                            RegisterEventHandler, Shutdown, TimerAction)
from launch.conditions import LaunchConfigurationEquals
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch.utilities import normalize_to_list_of_substitutions, perform_substitutions
from launch_ros.actions import Node
from launch_ros.substitutions import ExecutableInPackage

PACKAGE = 'tcp_muscle_control'
FINGERS = ('thumb', 'index', 'middle', 'ring', 'little')
CONFIG_FILE = os.path.join('config', 'hbs2_hand.yaml')
# Bound of the synchronous zeroing while launch shuts down, s.
ZERO_TIMEOUT_S = 20.0


def _muscle_driver(config, wiring):
    """Return the DAC driver and the handler that zeroes its outputs whenever it exits."""
    driver = Node(package=PACKAGE, executable='dac_driver', name='dac_driver',
                  namespace='/hand', parameters=[config, wiring], output='screen')
    return [driver, RegisterEventHandler(OnProcessExit(
        target_action=driver, on_exit=lambda event, context: _on_driver_exit(
            event, context, config, wiring)))]


def _on_driver_exit(event, context, config, wiring):
    zero = [ExecutableInPackage('zero_outputs', PACKAGE), '--driver', 'dac',
            '--namespace', '/hand', '--params-file', config, '--backend',
            wiring['backend'], '--sim-bus', wiring['sim_bus']]
    if context.is_shutdown:
        # launch starts no process while it shuts down: zero here, and wait for it.
        subprocess.run([perform_substitutions(context, normalize_to_list_of_substitutions(part))
                        for part in zero],
                       timeout=ZERO_TIMEOUT_S, check=False)
        return None
    step = ExecuteProcess(cmd=zero, name='zero_outputs', output='screen')
    if LaunchConfiguration('on_driver_exit').perform(context) == 'shutdown':
        reason = (f'{event.action.name} exited ({event.returncode}), outputs zeroed: '
                  'shutting the hand down (on_driver_exit:=shutdown)')
        then = [LogInfo(msg=reason), Shutdown(reason=reason)]
    else:
        then = [TimerAction(period=LaunchConfiguration('respawn_delay'),
                            actions=_muscle_driver(config, wiring))]
    return [RegisterEventHandler(OnProcessExit(target_action=step, on_exit=then)), step]


def _respawned_nodes(context, config, wiring):
    """Return the load-cell driver and the controllers, respawned after ``respawn_delay``."""
    again = {'respawn': True,
             'respawn_delay': float(LaunchConfiguration('respawn_delay').perform(context))}
    nodes = [Node(package=PACKAGE, executable='load_cell_driver', name='load_cell_driver',
                  namespace='/hand', parameters=[config, wiring], output='screen', **again)]
    for finger in FINGERS:
        nodes.append(Node(package=PACKAGE, executable='force_controller',
                          name='force_controller', namespace=f'/hand/{finger}',
                          parameters=[config, {'finger': finger}], output='screen', **again))
    return nodes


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
        DeclareLaunchArgument('on_driver_exit', default_value='respawn',
                              choices=['respawn', 'shutdown'],
                              description='After the DAC driver exits and its outputs are '
                                          'zeroed: respawn it, or shut the hand down.'),
        DeclareLaunchArgument('respawn_delay', default_value='2.0',
                              description='Seconds before a dead node is respawned.'),
        # The DAC first: it writes 0 to every channel before anything else runs.
        *_muscle_driver(config, wiring),
        Node(package=PACKAGE, executable='muscle_sim', name='muscle_sim', namespace='/hand',
             parameters=[config, {'sim_bus': sim_bus}], output='screen',
             condition=LaunchConfigurationEquals('backend', 'sim')),
        OpaqueFunction(function=_respawned_nodes, args=[config, wiring]),
    ]
    return LaunchDescription(actions)
