"""The one parameter binding (nodes/parameters.py): start-up checks, validate, then apply."""

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from tcp_muscle_control.nodes.parameters import declare_parameters, ParameterBinding
from tcp_muscle_control.params.spec import float_param, int_param, ParameterError, ParamSpec


pytestmark = pytest.mark.dds

SPECS = (
    float_param('gain', 2.0, 'A gain.', 0.0, 10.0),
    float_param('limit', 5.0, 'A limit.', 0.0, 10.0, positive=True),
    int_param('channel', 3, 'Wiring.', 0, 7, read_only=True),
    ParamSpec('mode', 'a', 'A mode.', choices=('a', 'b')),
)


def _gain_below_limit(candidate, changes):
    if candidate['gain'] > candidate['limit']:
        raise ParameterError(f'parameters gain and limit: need gain <= limit, got '
                             f'{candidate["gain"]!r} and {candidate["limit"]!r}')
    return ('validated', dict(changes))


class _Rig:
    def __init__(self, context, overrides=()):
        self.node = Node('binding_test', context=context, parameter_overrides=list(overrides))
        self.values = declare_parameters(self.node, SPECS, context='binding_test')
        self.applied = []
        self.checked = []
        self.binding = ParameterBinding(self.node, SPECS, self.values, check=self._check,
                                        apply=self._apply)

    def _check(self, candidate, changes):
        self.checked.append(dict(changes))
        return _gain_below_limit(candidate, changes)

    def _apply(self, changes, candidate, validated):
        self.applied.append((dict(changes), validated))


def test_start_up_takes_an_integer_for_a_float_and_declares_the_real_type(rclpy_context):
    rig = _Rig(rclpy_context, [Parameter('gain', value=4)])
    assert rig.values['gain'] == 4.0 and isinstance(rig.values['gain'], float)
    param = rig.node.get_parameter('gain')
    assert param.type_ == Parameter.Type.DOUBLE and param.value == 4.0
    desc = rig.node.describe_parameter('channel')
    assert desc.read_only and desc.type == ParameterType.PARAMETER_INTEGER
    assert desc.integer_range[0].from_value == 0 and desc.integer_range[0].to_value == 7
    rig.node.destroy_node()


@pytest.mark.parametrize('override, words', [
    (Parameter('gain', value=11.0), "parameter 'gain': got 11.0, expected [0, 10]"),
    (Parameter('limit', value=0.0), "parameter 'limit': got 0.0, expected (0, 10]"),
    (Parameter('mode', value='c'), "parameter 'mode': got 'c', expected one of a, b"),
    (Parameter('channel', value='x'), "parameter 'channel': got 'x'"),
])
def test_a_bad_start_up_value_is_refused_naming_it_and_its_range(rclpy_context, override,
                                                                 words):
    with pytest.raises(ParameterError) as info:
        _Rig(rclpy_context, [override])
    assert str(info.value).startswith('binding_test: ') and words in str(info.value)


def test_on_set_only_validates_and_post_set_applies_whole(rclpy_context):
    rig = _Rig(rclpy_context)
    # Refused by the cross-field rule: nothing applied, nothing changed.
    result = rig.node.set_parameters_atomically([Parameter('gain', value=8.0),
                                                 Parameter('limit', value=6.0)])
    assert not result.successful and 'need gain <= limit' in result.reason
    assert rig.applied == [] and rig.binding.values['gain'] == 2.0
    assert rig.node.get_parameter('gain').value == 2.0
    # Inside the descriptor's inclusive range but refused by the spec (exclusive minimum):
    # the reason names the parameter and its range.
    result = rig.node.set_parameters([Parameter('limit', value=0.0)])[0]
    assert not result.successful and "parameter 'limit': got 0.0, expected (0, 10]" in \
        result.reason
    # Read-only wiring.
    result = rig.node.set_parameters([Parameter('channel', value=4)])[0]
    assert not result.successful
    # Accepted: an integer for a float is the float; applied once with what check returned.
    result = rig.node.set_parameters_atomically([Parameter('gain', value=6),
                                                 Parameter('limit', value=7.0)])
    assert result.successful
    assert rig.applied == [({'gain': 6.0, 'limit': 7.0},
                            ('validated', {'gain': 6.0, 'limit': 7.0}))]
    assert rig.node.get_parameter('gain').type_ == Parameter.Type.DOUBLE
    assert rig.binding.values['gain'] == 6.0 and rig.binding.values['limit'] == 7.0
    # Setting a value it already has applies nothing.
    rig.node.set_parameters([Parameter('mode', value='a')])
    assert len(rig.applied) == 1
    rig.node.destroy_node()
