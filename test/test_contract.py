"""The topic contract: its command inputs hear any publisher; the README says what it says."""

from dataclasses import astuple
import re

import pytest

from conftest import REPO
from tcp_muscle_control import contract
from tcp_muscle_control.bag.topics import hand_topics, NOT_RECORDED

pytestmark = pytest.mark.unit

WRITERS = {
    'default': contract.DEFAULT,
    'sensor_data': contract.Qos('best_effort', 'volatile', 5),
    'transient_local': contract.Qos('reliable', 'transient_local', 1),
}
ANY = 'any ([doc/qos.md](doc/qos.md))'


@pytest.mark.parametrize('ep', contract.commands(), ids=lambda ep: ep.pattern)
def test_every_command_input_hears_every_publisher(ep):
    for name, writer in WRITERS.items():
        assert any(contract.hears(r, writer) for r in ep.readers), (ep.pattern, name)
    latched = [r for r in ep.readers if r.durability == contract.TRANSIENT_LOCAL]
    if ep.name == 'voltage_squared':
        # A restarted driver must not apply an old V**2 command.
        assert not latched
    else:
        # A controller started later still gets a latched publisher's last message.
        assert latched and contract.hears(latched[0], WRITERS['transient_local'])


def test_the_hand_hears_its_own_writers():
    for ep in contract.ENDPOINTS:
        if ep.writer and ep.readers:
            assert any(contract.hears(r, ep.writer) for r in ep.readers), ep.pattern


def test_hears_follows_the_compatibility_tables():
    be_v, r_v = WRITERS['sensor_data'], contract.DEFAULT
    r_tl = WRITERS['transient_local']
    assert contract.hears(be_v, r_tl) and contract.hears(be_v, r_v)
    assert not contract.hears(r_v, be_v) and not contract.hears(r_tl, r_v)
    assert contract.hears(r_tl, r_tl) and contract.hears(r_v, r_tl)


def readme_table(header):
    text = (REPO / 'README.md').read_text()
    start = text.index(header)
    rows = {}
    for line in text[start:].splitlines()[2:]:
        if not line.startswith('|'):
            break
        cells = [c.strip() for c in line.strip('|').split('|')]
        rows[cells[0].strip('`')] = cells
    return rows


def short(type_name):
    return type_name.replace('/msg/', '/').replace('/srv/', '/')


def test_readme_topic_table_is_the_contract_both_ways():
    rows = readme_table('| topic | type | direction | QoS | meaning |')
    want = {ep.pattern: ep for ep in contract.ENDPOINTS
            if ep.kind == 'topic' and ep.when != 'rcl'}
    assert set(rows) == set(want)
    for name, ep in want.items():
        _, type_name, direction, qos, _ = rows[name]
        assert type_name == short(ep.type), name
        assert direction == ep.direction, name
        assert qos == (ANY if ep.command else ep.writer.describe()), name


def test_readme_service_table_is_the_contract_both_ways():
    rows = readme_table('| service | type | meaning |')
    want = {ep.pattern: ep for ep in contract.ENDPOINTS if ep.kind == 'service'}
    assert set(rows) == set(want)
    for name, ep in want.items():
        assert rows[name][1] == short(ep.type), name


def test_record_takes_every_topic_the_hand_writes_or_reads():
    recorded = {spec.name: spec for spec in hand_topics(namespace='/left')}
    want = contract.full_names('/left', include=lambda ep: ep.name not in NOT_RECORDED)
    assert set(recorded) == set(want)
    assert {'/left/force_states', '/left/force_status'} <= set(recorded)
    for name, spec in recorded.items():
        ep = want[name]
        assert spec.msgtype == ep.type
        if ep.command:
            assert [astuple(q) for q in spec.subscriptions] == \
                [astuple(q) for q in ep.readers], name


def test_names_resolve_in_a_namespace():
    ep = contract.endpoint('force_controller/enable', 'service')
    assert ep.full_name('/robot/hand', 'ring') == '/robot/hand/ring/force_controller/enable'
    assert ep.own_name == '~/enable'
    assert contract.endpoint('estop').full_name('/') == '/estop'
    assert contract.endpoint('/diagnostics').full_name('/hand') == '/diagnostics'
    with pytest.raises(ValueError, match='finger'):
        contract.endpoint('force').full_name('/hand', 'pinky')
    with pytest.raises(KeyError):
        contract.endpoint('force', 'service')
    assert re.fullmatch(r'<ns>/<finger>/force', contract.endpoint('force').pattern)
