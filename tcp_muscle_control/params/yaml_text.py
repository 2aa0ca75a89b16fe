"""
The package's one YAML writer: text that PyYAML and rcl read back with the same types.

The two readers type plain scalars differently. PyYAML follows YAML 1.1, whose float needs a
dot in the mantissa and a signed exponent: ``3e-06`` and ``1e5`` are strings to it, and so
are ``inf`` and ``nan`` (its infinities are ``.inf``, ``.nan``). rcl's parser
(``rcl_yaml_param_parser``) types a plain scalar itself: a boolean word, else what ``strtol``
reads whole, else what ``strtod`` reads whole, so ``3e-06``, ``inf`` and ``1e5`` are doubles
to it, and a string such as ``3e-06`` that PyYAML writes plain is read back as a double.

Every params file, fragment and parameter dump the package writes is made of what this module
returns: :func:`scalar` for one value written into a line (the fragments of ``identify``,
``tune`` and the load-cell calibration), :func:`dump` for a whole tree (parameter snapshots
and dumps, the benchmarks' overlays). A float is always written with a dot and a signed
exponent (``3.0e-06``, ``1.0e+20``), or as ``.inf``, ``-.inf``, ``.nan``; an integer as an
integer; a string that either reader would take for a number or a boolean is quoted.
``test/test_yaml_text.py`` reads tiny and huge values back through both parsers.

:func:`load` is the reading side, for the package's own readers of params files: PyYAML's
safe loader that also types what rcl reads as a double (``3e-06``, ``1e5``, ``inf``), so a
tool reads a hand-written file with the types its nodes get.
"""

import math
import numbers
import re
import sys

import yaml

# The plain words rcl's parser reads as booleans (rcl_yaml_param_parser, parse.c).
_RCL_BOOLS = frozenset(w for word in ('true', 'false', 'yes', 'no', 'on', 'off')
                       for w in (word, word.capitalize(), word.upper()))


def float_text(value, digits=None):
    """
    Return the text of a float both readers read back as a float.

    :param digits: significant digits (``:.<digits>g``), or None for the shortest text that
        reads back exactly (``repr``, also used when rounding would leave the normal range).
    :raises ValueError: for a number that is subnormal as written (not 0, below about
        2.2e-308 in magnitude), which rcl's parser reads as a string (``strtod`` reports it
        out of range).
    """
    value = float(value)
    if math.isnan(value):
        return '.nan'
    if math.isinf(value):
        return '.inf' if value > 0 else '-.inf'
    for text in ([] if digits is None else [f'{value:.{digits}g}']) + [repr(value)]:
        mantissa, e, exponent = text.partition('e')
        if '.' not in mantissa:
            mantissa += '.0'
        if e and exponent[:1] not in ('+', '-'):
            exponent = '+' + exponent
        text = mantissa + e + exponent
        # Rounded past the largest or below the smallest normal double: the exact text.
        if float(text) == 0.0 or sys.float_info.min <= abs(float(text)) <= sys.float_info.max:
            return text
    raise ValueError(f'{text} is subnormal: rcl reads it as a string, not a double')


def _needs_quotes(text):
    """Say whether plain ``text`` would not read back as this str in both readers."""
    if text in _RCL_BOOLS:
        return True
    try:
        if yaml.safe_load(f'k: {text}') != {'k': text}:
            return True
    except yaml.YAMLError:
        return True
    for number in (lambda t: int(t, 0), float):
        try:
            number(text)
        except ValueError:
            continue
        return True
    return False


def scalar(value, digits=None):
    """
    Return the YAML text of one scalar: bool, integer, float or string.

    :param digits: significant digits of a float (see :func:`float_text`).
    """
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return float_text(value, digits)
    text = str(value)
    return "'" + text.replace("'", "''") + "'" if _needs_quotes(text) else text


def scalar_list(values, digits=None):
    """Return ``[a, b, ...]``: a flow sequence of scalars."""
    return '[' + ', '.join(scalar(v, digits) for v in values) + ']'


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper with the floats and strings of :func:`scalar`."""


def _represent_float(dumper, value):
    return dumper.represent_scalar('tag:yaml.org,2002:float', float_text(value))


def _represent_str(dumper, value):
    style = "'" if _needs_quotes(value) else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', value, style=style)


_Dumper.add_multi_representer(float, _represent_float)
_Dumper.add_representer(float, _represent_float)
_Dumper.add_representer(str, _represent_str)


def dump(tree, stream=None):
    """
    Write ``tree`` (mappings, lists, scalars) as YAML, keys in their order.

    :param stream: a text stream to write to, or None to return the text.
    """
    return yaml.dump(_plain(tree), stream, Dumper=_Dumper, sort_keys=False, allow_unicode=True)


def _plain(value):
    """Turn numpy's (and any other) numbers into Python's, in mappings and lists too."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, bool) or not isinstance(value, numbers.Number):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    return float(value)


class _Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):
    """
    PyYAML's safe loader that types a plain scalar as rcl does when it reads as a double.

    Its libyaml parser where PyYAML has it (the types are the resolver's, the same in both):
    a params file read at a node's start costs a sixth of the CPU of the Python parser.
    """


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'''^(?:[-+]?(?:[0-9][0-9]*(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?
                |[-+]?(?:inf|Inf|INF|infinity|Infinity|INFINITY|nan|NaN|NAN))$''', re.X),
    list('-+0123456789.iInN'))


def load(stream):
    """Read YAML text or a stream, numbers typed as rcl types them (see the module notes)."""
    return yaml.load(stream, Loader=_Loader)
