"""
Load and validate rcl ``--params-file`` YAML (node-name keys, ``ros__parameters``).

The same file a node receives through ``--ros-args --params-file`` is read here without ROS,
so tools, tests and the tuner build exactly the controllers the nodes would. Node-name keys
may be fully qualified (``/hand/index/force_controller``), nested
(``hand: {index: {force_controller: {ros__parameters: ...}}}``) or use rcl's wildcards
(``/**`` for any namespace, ``*`` for one name). Sections apply in file order, a later match
overriding an earlier one, as rclpy applies them. With several ``--params-file`` arguments
rcl merges the files first: a node-name key keeps the place where it first appeared and a
later file only updates its values, so a wildcard section repeated in a second file still
applies before an exact-name section of the first. ``-p name:=value`` is filed under
``/**`` and so loses to any section naming the node. Numbers are typed as rcl types them
(``3e-06`` is a float, :func:`~tcp_muscle_control.params.yaml_text.load`). Parameters nested under
``ros__parameters`` become dotted names (``tsk: {kp: 375}`` is ``tsk.kp``).
"""

import re

import yaml

from tcp_muscle_control.params.yaml_text import load


class ConfigError(ValueError):
    """A parameter file is unreadable or invalid; the message names the file and the key."""


def _flatten_params(tree, prefix=''):
    out = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(_flatten_params(value, name + '.'))
        else:
            out[name] = value
    return out


def _node_sections(tree, path=''):
    """Yield ``(node_pattern, params)`` in file order."""
    for key, value in tree.items():
        if key == 'ros__parameters':
            if not isinstance(value, dict):
                raise ConfigError(f'{path or "/"}: ros__parameters must be a mapping')
            yield path or '/**', _flatten_params(value)
        elif isinstance(value, dict):
            key = str(key)
            sub = key if key.startswith('/') else f'{path}/{key}'
            yield from _node_sections(value, sub)
        else:
            raise ConfigError(f'{path}/{key}: expected a node name mapping with '
                              'ros__parameters, got a value')


def pattern_matches(pattern, node_name):
    """Match rcl's node-name wildcards: ``/**`` any namespaces, ``*`` one token."""
    if pattern in ('/**', '**'):
        return True
    regex = ''
    for part in re.split(r'(/\*\*|\*)', pattern):
        if part == '/**':
            regex += '(/[^/]+)*'
        elif part == '*':
            regex += '[^/]+'
        else:
            regex += re.escape(part)
    return re.fullmatch(regex, node_name) is not None


def _merge(files):
    """Merge the sections of several files as rcl does: a key keeps its first place."""
    merged = {}
    for sections in files:
        for pattern, params in sections:
            merged.setdefault(pattern, {}).update(params)
    return list(merged.items())


class ParamFile:
    """
    Parsed ``--params-file`` argument(s): the parameters each node would receive.

    :param path: a file to read, or a sequence of files given in that order (``--params-file
        a.yaml --params-file b.yaml``), merged as rcl merges them: a node-name key keeps the
        place where it first appeared and a later file only updates its values.
    :raises ConfigError: when a file cannot be read or is not a params file.
    """

    def __init__(self, path):
        paths = [str(p) for p in path] if isinstance(path, (list, tuple)) else [str(path)]
        if not paths:
            raise ConfigError('no parameter file given')
        self.path = ', '.join(paths)
        self.sections = _merge(self._read(one) for one in paths)

    @classmethod
    def from_text(cls, text, path):
        """
        Parse params-file ``text`` as the file ``path`` would be, before it is written.

        :raises ConfigError: when the text is not a params file.
        """
        pfile = cls.__new__(cls)
        pfile.path = str(path)
        try:
            tree = load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f'{path}: not valid YAML: {exc}') from None
        pfile.sections = _merge([cls._sections(tree, path)])
        return pfile

    @classmethod
    def _read(cls, path):
        try:
            with open(path, encoding='utf-8') as stream:
                tree = load(stream)
        except OSError as exc:
            raise ConfigError(f'{path}: cannot read: {exc.strerror}') from None
        except yaml.YAMLError as exc:
            raise ConfigError(f'{path}: not valid YAML: {exc}') from None
        return cls._sections(tree, path)

    @staticmethod
    def _sections(tree, path):
        if not isinstance(tree, dict):
            raise ConfigError(f'{path}: expected a mapping of node names')
        try:
            return list(_node_sections(tree))
        except ConfigError as exc:
            raise ConfigError(f'{path}: {exc}') from None

    def node_params(self, node_name):
        """Return the parameters that apply to ``node_name`` (fully qualified)."""
        out = {}
        for pattern, params in self.sections:
            if pattern_matches(pattern, node_name):
                out.update(params)
        return out
