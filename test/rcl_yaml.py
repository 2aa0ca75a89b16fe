"""
Read a params file with rcl's own parser (``rcl_parse_yaml_file``), as a node's process does.

``librcl_yaml_param_parser`` (installed with rclpy) is called through ctypes, with its
structs of ``rcl_yaml_param_parser/types.h``; no context, node or DDS participant is made.
:func:`rcl_params` returns ``{node name: {parameter name: value}}`` with rcl's types: a
double is a float, an integer an int, a string a str, arrays lists of them.
"""

import ctypes
from pathlib import Path

import rclpy

_LIB = Path(rclpy.__file__).resolve().parents[3]  # <venv>/lib/python3.x/site-packages/rclpy


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


def _array(kind):
    class Array(ctypes.Structure):
        _fields_ = [('values', ctypes.POINTER(kind)), ('size', ctypes.c_size_t)]
    return Array


_BoolArray, _IntArray, _DoubleArray, _ByteArray = (
    _array(ctypes.c_bool), _array(ctypes.c_int64), _array(ctypes.c_double),
    _array(ctypes.c_uint8))


class _StringArray(ctypes.Structure):
    _fields_ = [('size', ctypes.c_size_t), ('data', ctypes.POINTER(ctypes.c_char_p)),
                ('allocator', _Allocator)]


class _Variant(ctypes.Structure):
    _fields_ = [('bool_value', ctypes.POINTER(ctypes.c_bool)),
                ('integer_value', ctypes.POINTER(ctypes.c_int64)),
                ('double_value', ctypes.POINTER(ctypes.c_double)),
                ('string_value', ctypes.c_char_p),
                ('byte_array_value', ctypes.POINTER(_ByteArray)),
                ('bool_array_value', ctypes.POINTER(_BoolArray)),
                ('integer_array_value', ctypes.POINTER(_IntArray)),
                ('double_array_value', ctypes.POINTER(_DoubleArray)),
                ('string_array_value', ctypes.POINTER(_StringArray))]


class _NodeParams(ctypes.Structure):
    _fields_ = [('parameter_names', ctypes.POINTER(ctypes.c_char_p)),
                ('parameter_values', ctypes.POINTER(_Variant)),
                ('num_params', ctypes.c_size_t), ('capacity_params', ctypes.c_size_t)]


class _Params(ctypes.Structure):
    _fields_ = [('node_names', ctypes.POINTER(ctypes.c_char_p)),
                ('params', ctypes.POINTER(_NodeParams)),
                ('num_nodes', ctypes.c_size_t), ('capacity_nodes', ctypes.c_size_t),
                ('allocator', _Allocator)]


def _libraries():
    rcutils = ctypes.CDLL(str(_LIB / 'librcutils.so'))
    rcutils.rcutils_get_default_allocator.restype = _Allocator
    parser = ctypes.CDLL(str(_LIB / 'librcl_yaml_param_parser.so'))
    parser.rcl_yaml_node_struct_init.restype = ctypes.POINTER(_Params)
    parser.rcl_yaml_node_struct_init.argtypes = [_Allocator]
    parser.rcl_parse_yaml_file.restype = ctypes.c_bool
    parser.rcl_parse_yaml_file.argtypes = [ctypes.c_char_p, ctypes.POINTER(_Params)]
    parser.rcl_yaml_node_struct_fini.argtypes = [ctypes.POINTER(_Params)]
    return rcutils, parser


def _value(variant):
    if variant.bool_value:
        return bool(variant.bool_value[0])
    if variant.integer_value:
        return int(variant.integer_value[0])
    if variant.double_value:
        return float(variant.double_value[0])
    if variant.string_value is not None:
        return variant.string_value.decode()
    for name, kind in (('bool_array_value', bool), ('integer_array_value', int),
                       ('double_array_value', float), ('byte_array_value', int)):
        array = getattr(variant, name)
        if array:
            return [kind(array[0].values[i]) for i in range(array[0].size)]
    if variant.string_array_value:
        array = variant.string_array_value[0]
        return [array.data[i].decode() for i in range(array.size)]
    return None


def rcl_params(path):
    """
    Return ``{node name: {name: value}}`` as rcl parses the params file ``path``.

    :raises ValueError: when rcl refuses the file.
    """
    rcutils, parser = _libraries()
    params = parser.rcl_yaml_node_struct_init(rcutils.rcutils_get_default_allocator())
    try:
        if not parser.rcl_parse_yaml_file(str(path).encode(), params):
            raise ValueError(f'{path}: rcl cannot parse it')
        out = {}
        for n in range(params[0].num_nodes):
            node = params[0].params[n]
            out[params[0].node_names[n].decode()] = {
                node.parameter_names[i].decode(): _value(node.parameter_values[i])
                for i in range(node.num_params)}
        return out
    finally:
        parser.rcl_yaml_node_struct_fini(params)
