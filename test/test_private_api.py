"""
No private API of rclpy or rosbags: the package reads no ``_name`` attribute it does not own.

A private attribute (``node._parameter_overrides``, ``writer._counts``) breaks on the next
release of the library that owns it. The package's sources are parsed, and every attribute
access ``obj._name`` (and ``getattr(obj, '_name')``) whose name the package never defines
itself (as a function, class, attribute it assigns, variable or argument) is someone else's
private attribute, reached on an rclpy or rosbags object. Dunders are not private. Imports of
private names or modules of rclpy and rosbags are refused too.
"""

import ast

import pytest

from conftest import REPO

pytestmark = pytest.mark.unit

ROOT = REPO / 'tcp_muscle_control'
LIBRARIES = ('rclpy', 'rosbags')


def _private(name):
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def _trees():
    return {path: ast.parse(path.read_text(), filename=str(path))
            for path in sorted(ROOT.rglob('*.py'))}


def _own_names(trees):
    """Every name the package defines: functions, classes, assigned attributes, variables."""
    names = set()
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
    return names


def _offences(trees):
    own = _own_names(trees)
    found = []
    for path, tree in trees.items():
        where = path.relative_to(REPO)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _private(node.attr) and node.attr not in own:
                found.append(f'{where}:{node.lineno}: {ast.unparse(node)}')
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                  and node.func.id in ('getattr', 'hasattr', 'setattr', 'delattr')
                  and len(node.args) > 1 and isinstance(node.args[1], ast.Constant)
                  and isinstance(node.args[1].value, str) and _private(node.args[1].value)
                  and node.args[1].value not in own):
                found.append(f'{where}:{node.lineno}: {ast.unparse(node)}')
            elif isinstance(node, ast.ImportFrom) and node.module \
                    and node.module.split('.')[0] in LIBRARIES:
                parts = node.module.split('.') + [a.name for a in node.names]
                if any(_private(p) for p in parts):
                    found.append(f'{where}:{node.lineno}: {ast.unparse(node)}')
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    parts = alias.name.split('.')
                    if parts[0] in LIBRARIES and any(_private(p) for p in parts):
                        found.append(f'{where}:{node.lineno}: {ast.unparse(node)}')
    return found


def test_no_private_attribute_of_rclpy_or_rosbags_is_used():
    trees = _trees()
    assert len(trees) > 50
    offences = _offences(trees)
    assert not offences, 'private API of another package:\n' + '\n'.join(offences)


def test_the_check_sees_each_kind_of_private_access():
    source = ('import rclpy._rclpy_pybind11\n'
              'from rosbags.rosbag2.writer import _private_helper\n'
              'def f(node, writer):\n'
              "    a = getattr(node, '_parameter_overrides', {})\n"
              '    b = writer._counts\n'
              '    self_owned = node._mine\n'
              '    node._mine = 1\n'
              '    return a, b, node.__class__, self_owned\n')
    trees = {ROOT / 'example.py': ast.parse(source)}
    found = {line.split(': ', 1)[1] for line in _offences(trees)}
    assert found == {'import rclpy._rclpy_pybind11',
                     'from rosbags.rosbag2.writer import _private_helper',
                     "getattr(node, '_parameter_overrides', {})",
                     'writer._counts'}
