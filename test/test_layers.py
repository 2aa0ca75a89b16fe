"""
The package's layers and the one way its imports run (doc/architecture.md).

Every module's imports are read from its source, the ones inside functions included, so a
lazy import cannot hide an edge. The test fails on an edge the design note does not allow,
on an import cycle between modules, and on ROS in a pure layer.
"""

import ast
import subprocess
import sys

import pytest

from conftest import REPO

PACKAGE = 'tcp_muscle_control'
ROOT = REPO / PACKAGE

#: layer -> the layers it may import (besides itself). Mirrors doc/architecture.md.
ALLOWED = {
    'hand_names': set(),
    'contract': {'hand_names'},
    'input_order': set(),
    'contract_ros': {'hand_names', 'contract', 'input_order'},
    'hw': {'hand_names'},
    'description': {'hand_names'},
    'control': {'hand_names'},
    'params': {'hand_names', 'control', 'hw'},
    'sim': {'hand_names', 'hw', 'control', 'params', 'description'},
    'backends': {'hand_names', 'hw', 'sim', 'params'},
    'bag': {'hand_names', 'control', 'params', 'contract', 'contract_ros'},
    'offline': {'hand_names', 'control', 'params', 'sim', 'bag'},
    'client': {'hand_names', 'control', 'params', 'contract', 'contract_ros'},
    'nodes': {'hand_names', 'hw', 'control', 'params', 'sim', 'backends', 'bag', 'contract',
              'contract_ros', 'description'},
    'bench': {'hand_names', 'hw', 'control', 'params', 'sim', 'backends', 'bag', 'offline',
              'nodes', 'client', 'contract', 'contract_ros', 'description'},
    'tools': {'hand_names', 'hw', 'control', 'params', 'sim', 'backends', 'bag', 'offline',
              'nodes', 'client', 'bench', 'contract', 'contract_ros', 'description'},
}
#: Layers that never import ROS: testable and reusable without rclpy.
PURE = ('hand_names', 'contract', 'input_order', 'hw', 'control', 'params', 'sim', 'backends',
        'offline', 'description')
ROS_ROOTS = {'rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'diagnostic_msgs', 'std_srvs',
             'rcl_interfaces', 'trajectory_msgs', 'builtin_interfaces', 'launch', 'launch_ros'}


def _module_name(path):
    rel = path.relative_to(REPO).with_suffix('')
    parts = list(rel.parts)
    if parts[-1] == '__init__':
        parts = parts[:-1]
    return '.'.join(parts)


def _layer(module):
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else None


def _imports(path):
    """Yield every module ``path`` imports, at any depth, resolved to absolute names."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path).split('.')
    is_package = path.name == '__init__.py'
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here if is_package else here[:-1]
                base = base[:len(base) - node.level + 1]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ''
            # ``from pkg import sub`` imports the submodule when there is one.
            for alias in node.names:
                candidate = f'{module}.{alias.name}'
                if (ROOT.parent / (candidate.replace('.', '/') + '.py')).exists() or \
                        (ROOT.parent / candidate.replace('.', '/')).is_dir():
                    yield candidate
                else:
                    yield module


def _graph():
    graph = {}
    for path in sorted(ROOT.rglob('*.py')):
        graph[_module_name(path)] = {m for m in _imports(path)}
    return graph


@pytest.mark.unit
def test_every_module_belongs_to_a_layer():
    unknown = sorted(m for m in _graph() if m != PACKAGE and _layer(m) not in ALLOWED)
    assert not unknown, f'modules outside any layer of doc/architecture.md: {unknown}'


@pytest.mark.unit
def test_imports_run_the_allowed_way():
    offenders = []
    for module, imports in _graph().items():
        src = _layer(module)
        for target in imports:
            if not target.startswith(PACKAGE + '.'):
                continue
            dst = _layer(target)
            if dst != src and dst not in ALLOWED.get(src, set()):
                offenders.append(f'{module} -> {target} ({src} -> {dst})')
    assert not offenders, 'edges doc/architecture.md does not allow:\n' + '\n'.join(offenders)


@pytest.mark.unit
def test_no_import_cycle_between_modules():
    graph = _graph()
    edges = {m: {t for t in imports if t in graph and t != m} for m, imports in graph.items()}
    # Tarjan's strongly connected components: a component of two or more is a cycle.
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(10000)
    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not cycles, f'import cycles: {cycles}'


@pytest.mark.unit
def test_no_ros_import_in_pure_layers():
    offenders = []
    for module, imports in _graph().items():
        if _layer(module) in PURE:
            offenders += [f'{module}: {m}' for m in imports if m.split('.')[0] in ROS_ROOTS]
    assert not offenders, offenders


@pytest.mark.system
def test_pure_layers_import_without_rclpy_loaded():
    modules = sorted(m for m in _graph() if _layer(m) in PURE)
    code = ('import importlib, sys\n'
            f'for m in {modules!r}:\n'
            '    importlib.import_module(m)\n'
            "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n")
    result = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr


@pytest.mark.unit
def test_the_design_note_lists_every_layer():
    text = (REPO / 'doc' / 'architecture.md').read_text()
    missing = [layer for layer in ALLOWED if f'`{layer}' not in text]
    assert not missing, f'doc/architecture.md does not describe: {missing}'
