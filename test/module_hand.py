"""
A test module's composed simulated hand, in a child process on a ROS domain of its own.

``hand_environment``, ``composed_hand`` and ``domain_context`` are the bodies of the
module-scoped fixtures of the tests that share one ``hand`` process for all their tests.
"""

from contextlib import contextmanager
import os
import subprocess
import sys
import uuid

import rclpy
from rclpy.context import Context

from conftest import _reserve_domain_id, CONFIG, REPO
from tcp_muscle_control.bench.procs import stop
from tcp_muscle_control.sim.sim_bus import SimBus

HAND = 'tcp_muscle_control.nodes.hand'


@contextmanager
def hand_environment():
    """Yield an environment for child processes: localhost DDS on a reserved domain."""
    value, lock = _reserve_domain_id()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_LOCALHOST_ONLY='1',
               ROS_DOMAIN_ID=str(value), PYTHONUNBUFFERED='1')
    try:
        yield env
    finally:
        lock.close()


@contextmanager
def composed_hand(env, directory, bus_prefix, ros_args=(), hand_args=(), bus=None):
    """
    Run ``hand`` (sim backend, a sim bus of its own) until the block ends; yield its Popen.

    ``hand_args`` are the hand's own options (``--description``), ``ros_args`` rcl's.

    Its output goes to ``directory/hand.log`` (``proc.log_path``), its sim bus is ``bus``
    (default: ``bus_prefix`` and a random tail), named ``proc.bus``; it is stopped with SIGINT.
    """
    bus = bus or f'{bus_prefix}_{uuid.uuid4().hex[:8]}'
    log_path = directory / 'hand.log'
    extra = ['--ros-args', *ros_args] if ros_args else []
    with open(log_path, 'w+b') as log:
        proc = subprocess.Popen([sys.executable, '-m', HAND, '--sim-bus', bus,
                                 '--params-file', str(CONFIG), *hand_args, *extra], env=env,
                                stdout=log,
                                stderr=subprocess.STDOUT, cwd=str(REPO))
        proc.log_path = log_path
        proc.bus = bus
        try:
            yield proc
        finally:
            stop(proc)
            SimBus.unlink(bus)


@contextmanager
def domain_context(env):
    """Yield an initialised rclpy Context on ``env``'s domain; shut down afterwards."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
