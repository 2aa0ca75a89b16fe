"""
Message conversion shared by record, replay and regress; no rclpy.

Works on rclpy messages and on rosbags typestore messages alike (both carry the ROS field
names). Parameter values follow ``rcl_interfaces/msg/ParameterValue``'s type codes.
"""

import importlib
import os
from pathlib import Path
import sys

from tcp_muscle_control.params.yaml_text import dump

# rcl_interfaces/msg/ParameterType.
PARAMETER_NOT_SET = 0
PARAMETER_BOOL = 1
PARAMETER_INTEGER = 2
PARAMETER_DOUBLE = 3
PARAMETER_STRING = 4
PARAMETER_BYTE_ARRAY = 5
PARAMETER_BOOL_ARRAY = 6
PARAMETER_INTEGER_ARRAY = 7
PARAMETER_DOUBLE_ARRAY = 8
PARAMETER_STRING_ARRAY = 9

_FIELDS = {
    PARAMETER_BOOL: 'bool_value', PARAMETER_INTEGER: 'integer_value',
    PARAMETER_DOUBLE: 'double_value', PARAMETER_STRING: 'string_value',
    PARAMETER_BYTE_ARRAY: 'byte_array_value', PARAMETER_BOOL_ARRAY: 'bool_array_value',
    PARAMETER_INTEGER_ARRAY: 'integer_array_value',
    PARAMETER_DOUBLE_ARRAY: 'double_array_value',
    PARAMETER_STRING_ARRAY: 'string_array_value',
}

# The key of the recording-time parameters in a bag's metadata custom_data.
SNAPSHOT_KEY = 'tcp_muscle_control.parameters'


def stamp_ns(stamp):
    """``builtin_interfaces/Time`` -> integer ns."""
    return int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, 'nanosec', 0))


def python_value(value):
    """
    Return the Python value of a ``ParameterValue`` (None when not set).

    Arrays become lists of Python scalars.
    """
    kind = int(value.type)
    field = _FIELDS.get(kind)
    if field is None:
        return None
    out = getattr(value, field)
    if kind >= PARAMETER_BYTE_ARRAY:
        return [x if isinstance(x, (bytes, str)) else x.item() if hasattr(x, 'item') else x
                for x in out]
    if kind == PARAMETER_BOOL:
        return bool(out)
    if kind == PARAMETER_INTEGER:
        return int(out)
    if kind == PARAMETER_DOUBLE:
        return float(out)
    return str(out)


def value_fields(value):
    """
    Return ``(type_code, {field: value})`` for building a ``ParameterValue``.

    :raises TypeError: for a value no ROS parameter type holds.
    """
    if isinstance(value, bool):
        return PARAMETER_BOOL, {'bool_value': value}
    if isinstance(value, int):
        return PARAMETER_INTEGER, {'integer_value': value}
    if isinstance(value, float):
        return PARAMETER_DOUBLE, {'double_value': value}
    if isinstance(value, str):
        return PARAMETER_STRING, {'string_value': value}
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, bool) for v in value):
            return PARAMETER_BOOL_ARRAY, {'bool_array_value': list(value)}
        if all(isinstance(v, int) for v in value):
            return PARAMETER_INTEGER_ARRAY, {'integer_array_value': list(value)}
        if all(isinstance(v, (int, float)) for v in value):
            return PARAMETER_DOUBLE_ARRAY, {'double_array_value': [float(v) for v in value]}
        if all(isinstance(v, str) for v in value):
            return PARAMETER_STRING_ARRAY, {'string_array_value': list(value)}
    raise TypeError(f'no ROS parameter type holds {value!r}')


def event_changes(event):
    """
    Return ``(node, {name: value}, [deleted names])`` of a ``ParameterEvent``.

    New and changed parameters are both "values in force from now on".
    """
    values = {}
    for param in list(event.new_parameters) + list(event.changed_parameters):
        values[param.name] = python_value(param.value)
    deleted = [p.name for p in event.deleted_parameters]
    return event.node, values, deleted


def snapshot_yaml(node_values):
    """
    Render ``{node: {name: value}}`` as an rcl ``--params-file`` YAML text.

    Dotted names nest (``tsk.kp`` -> ``tsk: {kp: ...}``), as a hand-written file would.
    """
    tree = {}
    for node, values in sorted(node_values.items()):
        params = {}
        for name, value in sorted(values.items()):
            if value is None:
                continue
            where = params
            parts = name.split('.')
            for part in parts[:-1]:
                where = where.setdefault(part, {})
                if not isinstance(where, dict):
                    break
            else:
                where[parts[-1]] = value
        tree[node] = {'ros__parameters': params}
    return dump(tree)


def import_message(msgtype):
    """
    Return the rclpy message class of ``pkg/msg/Name``.

    :raises ValueError: for a malformed or unknown type name.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError(f'not a message type name: {msgtype!r}')
    try:
        module = importlib.import_module(f'{parts[0]}.msg')
        return getattr(module, parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f'message type {msgtype} is not installed') from None


def parameter_event(node, values, stamp_ns):
    """
    Build a typestore ``rcl_interfaces/msg/ParameterEvent`` announcing ``values`` as new.

    Serialised with the typestore (not rclpy, whose buffers carry trailing bytes that strict
    CDR readers refuse), this is the recorder's parameter snapshot.

    :param node: fully qualified node name.
    :param values: ``{name: value}``; None values (not set) are left out.
    :param stamp_ns: the event's stamp, ns since the epoch.
    """
    import numpy as np

    from tcp_muscle_control.bag.storage import typestore
    types = typestore().types
    empty = {'bool_value': False, 'integer_value': 0, 'double_value': 0.0, 'string_value': '',
             'byte_array_value': np.zeros(0, np.uint8), 'bool_array_value': np.zeros(0, bool),
             'integer_array_value': np.zeros(0, np.int64),
             'double_array_value': np.zeros(0, np.float64), 'string_array_value': []}
    dtypes = {'bool_array_value': bool, 'integer_array_value': np.int64,
              'double_array_value': np.float64}
    params = []
    for name, value in sorted(values.items()):
        if value is None:
            continue
        kind, fields = value_fields(value)
        fields = {k: np.asarray(v, dtypes[k]) if k in dtypes else v for k, v in fields.items()}
        params.append(types['rcl_interfaces/msg/Parameter'](
            name=name, value=types['rcl_interfaces/msg/ParameterValue'](
                type=kind, **dict(empty, **fields))))
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return types['rcl_interfaces/msg/ParameterEvent'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), node=node,
        new_parameters=params, changed_parameters=[], deleted_parameters=[])


def _share_dirs():
    """``share/`` directories of the ament prefixes, then of this Python environment."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes]


def installed_definition(msgtype):
    """
    Return the ``.msg`` definition of an installed message type, with its dependencies.

    For a type outside the Jazzy typestore that is installed (``share/<pkg>/msg/<Name>.msg``
    under ``AMENT_PREFIX_PATH`` or this environment), so the recorder can store it with its
    topic. Types the typestore has are not repeated. The text is in rosbag2's layout: the
    type's own fields, then each dependency after a ``====`` line and ``MSG: pkg/msg/Name``.

    :raises ValueError: when the type or one of its dependencies has no ``.msg`` file.
    """
    from tcp_muscle_control.bag.storage import msg_references, typestore
    known = typestore().fielddefs
    sections = {}
    pending = [msgtype]
    while pending:
        name = pending.pop()
        if name in sections or (name in known and name != msgtype):
            continue
        pkg, _, short = name.partition('/msg/')
        path = next((d / pkg / 'msg' / f'{short}.msg' for d in _share_dirs()
                     if (d / pkg / 'msg' / f'{short}.msg').is_file()), None)
        if path is None:
            raise ValueError(f'no message definition of {name} installed '
                             f'(share/{pkg}/msg/{short}.msg)')
        sections[name] = path.read_text(encoding='utf-8')
        pending.extend(msg_references(sections[name], name))
    own = sections.pop(msgtype)
    rule = '=' * 80
    return own + ''.join(f'\n{rule}\nMSG: {name}\n{text}' for name, text in sections.items())
