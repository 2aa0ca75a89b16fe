"""
The parameters rcl gives one node, read from a process's command line without ROS.

A process that must act before it imports rclpy (the DAC driver writes its chip's safe state
first, :mod:`tcp_muscle_control.nodes.dac_driver_entry`) needs the values rclpy will give its
node. :func:`parse` reads the ``--ros-args`` sections as rcl does, for the rules that decide
them: ``--params-file FILE`` and ``-p``/``--param NAME:=VALUE``, merged in command-line order
into one set of node-name sections (a node-name key keeps the place where it first appeared
and a later file or ``-p``, filed under ``/**``, only updates its values: rcl's merge), and
the remaps of the node's name and namespace (``__node:=``, ``__name:=``, ``__ns:=``, global
or prefixed with the node's name). Logging and enclave options are skipped; topic remaps do
not change parameters and are skipped too.

Anything else raises :class:`UnsupportedArgs`: the caller then leaves the parameters to rcl
(and does what it meant to do once rclpy is up), rather than guess. The result is only as
good as this reading of rcl, so a caller compares it with what rclpy gives the node later.
"""

from tcp_muscle_control.hand_names import check_namespace, join, NamespaceError
from tcp_muscle_control.params.files import ConfigError, ParamFile, pattern_matches
from tcp_muscle_control.params.yaml_text import load

#: Options of rcl that take a value and do not change a node's parameters or names.
_SKIP_WITH_VALUE = frozenset(('--log-level', '--log-config-file', '--log-file-name', '-e',
                              '--enclave'))
#: Flags of rcl that do not change a node's parameters or names.
_SKIP_FLAGS = frozenset(f'--{what}-{kind}-logs' for what in ('enable', 'disable')
                        for kind in ('rosout', 'stdout', 'external-lib'))


class UnsupportedArgs(ValueError):
    """The command line holds a ROS argument this reader does not follow; it says which."""


def ros_sections(argv):
    """Return the arguments of every ``--ros-args`` section of ``argv``, in order."""
    out = []
    inside = False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
        elif inside and arg == '--':
            inside = False
        elif inside:
            out.append(arg)
    return out


class RclArgs:
    """
    The parameter sections and name remaps of a command line (see the module notes).

    :param argv: the process's arguments (the program name may be first).
    :raises UnsupportedArgs: on a ROS argument this reader does not follow.
    :raises ConfigError: when a params file cannot be read or is not a params file.
    """

    def __init__(self, argv):
        self.sections = {}
        self.remaps = []
        args = ros_sections(argv)
        i = 0
        while i < len(args):
            arg = args[i]
            if arg in _SKIP_FLAGS:
                i += 1
                continue
            if i + 1 >= len(args):
                raise UnsupportedArgs(f'{arg}: not an argument this reader follows')
            value = args[i + 1]
            if arg == '--params-file':
                self._merge(ParamFile(value).sections)
            elif arg in ('-p', '--param'):
                name, sep, text = value.partition(':=')
                if not sep or not name or ':' in name:
                    raise UnsupportedArgs(f'{arg} {value}: not a NAME:=VALUE rule')
                try:
                    parsed = load(text)
                except Exception as exc:  # noqa: B902 - any YAML failure: leave it to rcl
                    raise UnsupportedArgs(f'{arg} {value}: {exc}') from None
                if parsed is None or isinstance(parsed, dict):
                    raise UnsupportedArgs(f'{arg} {value}: no value rcl types alike')
                self._merge([('/**', {name: parsed})])
            elif arg in ('-r', '--remap'):
                source, sep, target = value.partition(':=')
                if not sep:
                    raise UnsupportedArgs(f'{arg} {value}: not a FROM:=TO rule')
                self.remaps.append((source, target))
            elif arg not in _SKIP_WITH_VALUE:
                raise UnsupportedArgs(f'{arg}: not an argument this reader follows')
            i += 2

    def _merge(self, sections):
        for pattern, params in sections:
            self.sections.setdefault(pattern, {}).update(params)

    def _remapped(self, key, name):
        """Return the first remap of ``key`` (``__ns``, ``__node``) for node ``name``, or None."""
        for source, target in self.remaps:
            node, _, rule = source.rpartition(':')
            if rule == key and node in ('', name):
                return target
        return None

    def node_name(self, name, namespace):
        """
        Return ``(namespace, name)`` of a node made as ``name`` in ``namespace``, remapped.

        :raises UnsupportedArgs: when a remap gives a name or namespace that is not valid.
        """
        new_name = self._remapped('__node', name) or self._remapped('__name', name) or name
        new_ns = self._remapped('__ns', name) or namespace
        if '/' in new_name or not new_name:
            raise UnsupportedArgs(f'__node:={new_name}: not a node name')
        try:
            return check_namespace(new_ns, relative_ok=False), new_name
        except NamespaceError as exc:
            raise UnsupportedArgs(f'__ns:={new_ns}: {exc}') from None

    def node_params(self, fqn):
        """Return ``{name: value}``: what the sections give the node ``fqn``, as given."""
        out = {}
        for pattern, params in self.sections.items():
            if pattern_matches(pattern, fqn):
                out.update(params)
        return out


def node_parameters(argv, name, namespace):
    """
    Return ``(namespace, fqn, {name: value})``: where a node is and what rcl would give it.

    :param name: the node's name before remapping.
    :param namespace: its namespace before remapping (fully qualified).
    :raises UnsupportedArgs: on a ROS argument this reader does not follow.
    :raises ConfigError: when a params file cannot be read.
    """
    args = RclArgs(argv)
    namespace, name = args.node_name(name, namespace)
    fqn = join(namespace, name)
    return namespace, fqn, args.node_params(fqn)


__all__ = ['ConfigError', 'node_parameters', 'RclArgs', 'ros_sections', 'UnsupportedArgs']
