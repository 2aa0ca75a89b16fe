"""
The hand's public ROS interface, as data: every topic and service, its type, QoS and direction.

One table, :data:`ENDPOINTS`, that the nodes, :class:`~tcp_muscle_control.client.HandClient`,
``record``/``replay``/``regress``, the README's tables and their test all take names and QoS
from. Pure: it never imports rclpy; :mod:`tcp_muscle_control.contract_ros` turns a :class:`Qos`
into an ``rclpy.qos.QoSProfile``.

Names are relative to a level: ``hand`` names live in the hand's namespace ``<ns>``
(``estop`` is ``<ns>/estop``), ``finger`` names in ``<ns>/<finger>``, ``global`` names are
absolute (``/diagnostics``). A topic the hand reads has ``readers``: the QoS profiles of the
subscriptions every node that reads it creates. A *command* input (one a client may drive)
reads with :func:`any_writer`, so a publisher with the default QoS, the sensor-data QoS or
transient-local durability reaches it, and a latched one still reaches a controller that
starts later (``doc/qos.md``). A topic the hand writes has ``writer``: its publishers' QoS.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

from tcp_muscle_control.hand_names import FINGERS, join

RELIABLE = 'reliable'
BEST_EFFORT = 'best_effort'
VOLATILE = 'volatile'
TRANSIENT_LOCAL = 'transient_local'


@dataclass(frozen=True)
class Qos:
    """
    The QoS policies that decide whether a publisher and a subscription match.

    :param reliability: ``'reliable'`` or ``'best_effort'``.
    :param durability: ``'volatile'`` or ``'transient_local'``.
    :param depth: KEEP_LAST history depth.
    """

    reliability: str = RELIABLE
    durability: str = VOLATILE
    depth: int = 10

    def describe(self):
        """Return the profile in words, as the docs write it ('reliable, volatile, 10')."""
        return f'{self.reliability.replace("_", " ")}, {self.durability.replace("_", " ")}, ' \
            f'{self.depth}'


#: Force samples (rclpy's ``qos_profile_sensor_data``).
SENSOR_DATA = Qos(BEST_EFFORT, VOLATILE, 5)
#: The default profile of ``ros2 topic pub``, rclpy and rclcpp: reliable, volatile, depth 10.
DEFAULT = Qos(RELIABLE, VOLATILE, 10)
#: V**2 commands and applied V**2, force states, diagnostics, true force.
COMMAND = DEFAULT
#: The hand's own latched writers (the driver's e-stop state, HandClient's commands): a
#: late joiner gets the last value.
LATCHED = Qos(RELIABLE, TRANSIENT_LOCAL, 1)
#: ``<ns>/force_status``: each controller keeps its last few statuses for late joiners.
STATUS = Qos(RELIABLE, TRANSIENT_LOCAL, 5)
#: ``<ns>/force_status`` readers: one history shared by five writers.
STATUS_READER = Qos(RELIABLE, TRANSIENT_LOCAL, 50)
#: ``/tf_static`` (tf2_ros's StaticBroadcasterQoS): every frame once, for late joiners.
TF_STATIC = Qos(RELIABLE, TRANSIENT_LOCAL, 1)
#: ``/tf`` (tf2_ros's DynamicBroadcasterQoS).
TF = Qos(RELIABLE, VOLATILE, 100)
#: rclpy's ``qos_profile_parameter_events``.
PARAMETER_EVENTS = Qos(RELIABLE, VOLATILE, 1000)
#: rcl's ``/rosout`` (its lifespan of 10 s is not modelled).
ROSOUT = Qos(RELIABLE, TRANSIENT_LOCAL, 1000)


def hears(reader, writer):
    """
    Return True when a subscription with ``reader`` matches a publisher with ``writer``.

    The request/offer rule of the ROS 2 QoS compatibility tables: a reliable reader needs a
    reliable writer, a transient-local reader a transient-local writer.
    """
    return ((reader.reliability == BEST_EFFORT or writer.reliability == RELIABLE)
            and (reader.durability == VOLATILE or writer.durability == TRANSIENT_LOCAL))


def any_writer(depth=10, latched=True):
    """
    Return the readers of a command input: every publisher QoS reaches one of them.

    * reliable, transient-local: a transient-local publisher's last messages reach a reader
      created after them (a controller started or respawned later);
    * reliable, volatile: the default QoS, delivered reliably;
    * best effort, volatile: the sensor-data QoS (and, as a best-effort copy, every other).

    A message from a publisher that two or three of them match arrives once per reader; the
    node applies it once (:class:`tcp_muscle_control.contract_ros.CommandInput`).

    :param depth: each reader's KEEP_LAST depth.
    :param latched: include the transient-local reader (not for V**2 commands: a respawned
        driver must not apply an old command).
    """
    readers = (Qos(RELIABLE, VOLATILE, depth), Qos(BEST_EFFORT, VOLATILE, depth))
    return ((Qos(RELIABLE, TRANSIENT_LOCAL, depth),) + readers) if latched else readers


@dataclass(frozen=True)
class Endpoint:
    """
    One public topic or service of the hand.

    :param name: relative to the level's namespace (``global``: absolute).
    :param level: ``'hand'``, ``'finger'`` or ``'global'``.
    :param kind: ``'topic'`` or ``'service'``.
    :param type: the ROS 2 type, ``pkg/msg/Name`` or ``pkg/srv/Name``.
    :param nodes: the nodes that serve it (``muscle_driver``: the DAC or the PWM driver).
    :param writer: the QoS of the hand's publishers (topics the hand writes), else None.
    :param readers: the QoS of each subscription a reading node creates (topics it reads).
    :param command: an input a client may drive (its readers are :func:`any_writer`).
    :param when: '' when always there; else the condition (``'sim'``, a parameter;
        ``'rcl'``: rcl's own, on every node).
    :param meaning: one line for the docs.
    """

    name: str
    level: str
    kind: str
    type: str
    nodes: Tuple[str, ...]
    writer: Optional[Qos] = None
    readers: Tuple[Qos, ...] = ()
    command: bool = False
    when: str = ''
    meaning: str = ''

    @property
    def direction(self):
        """``'in'``, ``'out'`` or ``'in/out'`` seen from the hand (a service: ``'in'``)."""
        if self.kind == 'service':
            return 'in'
        return '/'.join(d for d, on in (('in', self.readers), ('out', self.writer)) if on)

    @property
    def pattern(self):
        """The name as the docs write it: ``<ns>/<finger>/force``, ``<ns>/estop``."""
        if self.level == 'global':
            return self.name
        return ('<ns>/<finger>/' if self.level == 'finger' else '<ns>/') + self.name

    @property
    def own_name(self):
        """The name as its node creates it: ``~/enable`` for ``force_controller/enable``."""
        head, _, tail = self.name.rpartition('/')
        return f'~/{tail}' if head in self.nodes else self.name

    def full_name(self, namespace, finger=None):
        """Return the fully qualified name in the hand ``namespace`` (``finger`` level)."""
        if self.level == 'global':
            return self.name
        if self.level == 'finger':
            if finger not in FINGERS:
                raise ValueError(f'{self.pattern} needs a finger, got {finger!r}')
            return join(namespace, finger, self.name)
        return join(namespace, self.name)


_FC = ('force_controller',)
_MD = ('muscle_driver',)
_LC = ('load_cell_driver',)
_ALL = ('force_controller', 'muscle_driver', 'load_cell_driver', 'muscle_sim')

ENDPOINTS = (
    # ---- commands: any publisher reaches them
    Endpoint('force_setpoint', 'finger', 'topic', 'std_msgs/msg/Float64', _FC,
             readers=any_writer(), command=True,
             meaning='desired force, N; holds until replaced'),
    Endpoint('force_setpoints', 'hand', 'topic', 'sensor_msgs/msg/JointState', _FC,
             readers=any_writer(), command=True,
             meaning='all fingers at once: `name` = finger names, `effort` = N'),
    Endpoint('force_trajectory', 'hand', 'topic', 'trajectory_msgs/msg/JointTrajectory', _FC,
             readers=any_writer(), command=True,
             meaning='timed force profile: `joint_names` = fingers, `points[i].effort` = N, '
                     'linear between points, last point held; zero stamp = start now'),
    Endpoint('estop', 'hand', 'topic', 'std_msgs/msg/Bool', _FC + _MD, writer=LATCHED,
             readers=any_writer(), command=True,
             meaning='true latches every channel at 0 V until false; the muscle driver '
                     'republishes the state it was given over its service'),
    Endpoint('voltage_squared', 'finger', 'topic', 'std_msgs/msg/Float64', _FC + _MD,
             writer=COMMAND, readers=any_writer(latched=False), command=True,
             meaning='V**2 command, controller -> muscle driver (or any publisher)'),
    # ---- the hand's own data flow and outputs
    Endpoint('force', 'finger', 'topic', 'geometry_msgs/msg/WrenchStamped', _LC + _FC,
             writer=SENSOR_DATA, readers=(SENSOR_DATA,),
             meaning='measured force, `force.z` N, stamp = sample time'),
    Endpoint('applied_voltage_squared', 'finger', 'topic', 'std_msgs/msg/Float64', _MD + _FC,
             writer=COMMAND, readers=(COMMAND,),
             meaning='the V**2 actually applied after clamping and quantisation; the '
                     'controller integrates only while it matches its command'),
    Endpoint('force_states', 'hand', 'topic', 'sensor_msgs/msg/JointState', _LC,
             writer=COMMAND, when='publish_force_states',
             meaning='all five measured forces per sampling round, `effort` = N'),
    Endpoint('force_status', 'hand', 'topic', 'diagnostic_msgs/msg/DiagnosticArray', _FC,
             writer=STATUS, readers=(STATUS_READER,),
             meaning='one status per finger: target, error, settled flag, mode'),
    Endpoint('true_force', 'finger', 'topic', 'std_msgs/msg/Float64', ('muscle_sim',),
             writer=COMMAND, when='sim',
             meaning="the simulated muscle's noise-free force, N"),
    Endpoint('joint_states', 'hand', 'topic', 'sensor_msgs/msg/JointState', ('hand_state',),
             writer=DEFAULT,
             meaning='`<prefix>hand_grip` (0 open, 1 closed) and every finger joint of the '
                     'description; effort = measured force, N; >= 10 Hz'),
    Endpoint('robot_description', 'hand', 'topic', 'std_msgs/msg/String', ('hand_state',),
             writer=LATCHED, when='description',
             meaning='the expanded URDF, as robot_state_publisher publishes it'),
    Endpoint('/tf_static', 'global', 'topic', 'tf2_msgs/msg/TFMessage', ('hand_state',),
             writer=TF_STATIC, when='description',
             meaning="the description's fixed joints"),
    Endpoint('/tf', 'global', 'topic', 'tf2_msgs/msg/TFMessage', ('hand_state',),
             writer=TF, when='description',
             meaning='the grip and finger joints, with each joint_states message'),
    # ---- the MuJoCo plant's grasp (muscle_sim plant: mujoco, doc/mujoco.md)
    Endpoint('simulated_joint_states', 'hand', 'topic', 'sensor_msgs/msg/JointState',
             ('muscle_sim', 'hand_state'), writer=COMMAND, readers=(COMMAND,), when='mujoco',
             meaning="the simulated finger joints under the URDF's names, and `hand_grip` "
                     'derived from them, rad; hand_state publishes them on joint_states'),
    Endpoint('object_pose', 'hand', 'topic', 'geometry_msgs/msg/PoseStamped', ('muscle_sim',),
             writer=COMMAND, when='mujoco',
             meaning='the simulated object in the palm frame'),
    Endpoint('contact', 'finger', 'topic', 'std_msgs/msg/Bool', ('muscle_sim',),
             writer=LATCHED, when='mujoco',
             meaning='true while the finger touches the object; on each change'),
    Endpoint('slip', 'finger', 'topic', 'std_msgs/msg/Bool', ('muscle_sim',),
             writer=COMMAND, when='mujoco',
             meaning='true when the object starts to slide along the finger (a slip event), '
                     'false when it stops'),
    Endpoint('/diagnostics', 'global', 'topic', 'diagnostic_msgs/msg/DiagnosticArray', _ALL,
             writer=COMMAND, meaning='per finger and per driver, 1 Hz'),
    Endpoint('/parameter_events', 'global', 'topic', 'rcl_interfaces/msg/ParameterEvent',
             _ALL, writer=PARAMETER_EVENTS, when='rcl', meaning="rcl's parameter changes"),
    Endpoint('/rosout', 'global', 'topic', 'rcl_interfaces/msg/Log', _ALL, writer=ROSOUT,
             when='rcl', meaning="rcl's log"),
    # ---- services
    Endpoint('estop', 'hand', 'service', 'std_srvs/srv/SetBool', _MD,
             meaning='latch (true) or release the e-stop'),
    Endpoint('tare', 'finger', 'service', 'std_srvs/srv/Trigger', _LC,
             meaning='zero a load cell'),
    Endpoint('calibrate_scale', 'finger', 'service', 'std_srvs/srv/Trigger', _LC,
             meaning="set a load cell's scale from a known weight"),
    Endpoint('load_cell_driver/save_calibration', 'hand', 'service', 'std_srvs/srv/Trigger',
             _LC, meaning="write every cell's offset and scale to `calibration_file`"),
    Endpoint('force_controller/enable', 'finger', 'service', 'std_srvs/srv/SetBool', _FC,
             meaning='enable or disable one controller'),
    Endpoint('force_controller/reset_integral', 'finger', 'service', 'std_srvs/srv/Trigger',
             _FC, meaning="reset one controller's integral"),
    Endpoint('force_controller/save_estimate', 'finger', 'service', 'std_srvs/srv/Trigger',
             _FC, meaning="write the adaptive MPC's model to `estimate_dir`"),
)


def endpoint(name, kind='topic'):
    """Return the :class:`Endpoint` of ``name`` (as in :data:`ENDPOINTS`) and ``kind``."""
    for ep in ENDPOINTS:
        if ep.name == name and ep.kind == kind:
            return ep
    raise KeyError(f'no {kind} {name!r} in the hand contract')


def commands():
    """Return the command inputs, the topics any client may drive."""
    return tuple(ep for ep in ENDPOINTS if ep.command)


def full_names(namespace, kind='topic', fingers=FINGERS, include=lambda ep: True):
    """
    Return ``{fully qualified name: Endpoint}`` of every ``kind`` endpoint of a hand.

    :param namespace: the hand's namespace.
    :param fingers: the fingers whose per-finger names to include.
    :param include: a filter on the endpoints.
    """
    out = {}
    for ep in ENDPOINTS:
        if ep.kind != kind or not include(ep):
            continue
        for finger in (fingers if ep.level == 'finger' else (None,)):
            out[ep.full_name(namespace, finger)] = ep
    return out
