"""The sim bus: create-or-attach across processes, layout checks, no leaked segments."""

import os
import subprocess
import sys
import time

import pytest

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.sim import sim_bus
from tcp_muscle_control.sim.sim_bus import ADC_FAULTS, bus_path, N_CHANNELS, SimBus, SimBusError

CHILD = '''
import sys
from tcp_muscle_control.sim.sim_bus import SimBus
bus = SimBus(sys.argv[1])
print(bus.created, bus.force('little'), flush=True)
bus.set_dac_voltage(7, 2.25)
bus.beat()
bus.close()
'''


@pytest.mark.system
def test_two_processes_share_one_segment():
    with SimBus.for_test('share') as bus:
        bus.set_force('little', 0.125)
        out = subprocess.run([sys.executable, '-c', CHILD, bus.name], capture_output=True,
                             text=True, timeout=30, check=True).stdout.split()
        assert out == ['False', '0.125']  # the child attached, it did not create
        assert bus.dac_voltage(7) == 2.25 and bus.dac_writes(7) == 1
        assert bus.sim_seq == 1 and bus.sim_alive(max_age_s=30.0)
        path = bus.path
    assert not os.path.exists(path)


@pytest.mark.unit
def test_first_opener_creates_and_the_rest_attach():
    name = f'attach_{os.getpid()}'
    SimBus.unlink(name)
    first = SimBus(name)
    try:
        second = SimBus(name)
        assert first.created and not second.created
        with pytest.raises(FileExistsError):
            SimBus(name, create=True)
        second.close()
    finally:
        first.close()
        SimBus.unlink(name)
    assert not os.path.exists(bus_path(name))


@pytest.mark.unit
def test_fresh_bus_is_at_rest():
    with SimBus.for_test('rest') as bus:
        assert all(bus.force(f) == 0.0 and bus.true_force(f) == 0.0 for f in FINGERS)
        assert all(bus.adc_fault(f)[0] == 'none' for f in FINGERS)
        assert bus.dac_voltages() == [0.0] * N_CHANNELS
        assert bus.sim_seq == 0 and not bus.sim_alive()


@pytest.mark.unit
def test_fields_are_independent():
    with SimBus.for_test('fields') as bus:
        for i, finger in enumerate(FINGERS):
            bus.set_force(finger, 0.01 * (i + 1), true_force_n=0.02 * (i + 1))
            bus.set_adc_fault(i, ADC_FAULTS[i], every=i + 1, value_n=float(i))
        for ch in range(N_CHANNELS):
            bus.set_dac_voltage(ch, ch / 10.0)
        for i, finger in enumerate(FINGERS):
            assert bus.force(i) == pytest.approx(0.01 * (i + 1))
            assert bus.true_force(finger) == pytest.approx(0.02 * (i + 1))
            assert bus.adc_fault(finger) == (ADC_FAULTS[i], i + 1, float(i))
        assert bus.dac_voltages() == pytest.approx([ch / 10.0 for ch in range(N_CHANNELS)])


class Probe:
    """A value that reads its field while the store converts it, then converts to ``value``."""

    def __init__(self, value, read):
        self.value, self.read, self.seen = value, read, []

    def __float__(self):
        self.seen.append(self.read())
        return float(self.value)

    def __index__(self):
        self.seen.append(self.read())
        return int(self.value)


@pytest.mark.unit
@pytest.mark.parametrize('kind, offset, read', [
    ('d', SimBus._finger_offset('index', sim_bus._F_TRUE), lambda bus: bus.true_force('index')),
    ('Q', sim_bus._SEQ, lambda bus: bus.sim_seq),
    ('I', SimBus._channel_offset(3, sim_bus._C_FAULT), lambda bus: bus.dac_fault(3))])
def test_a_field_holds_its_old_value_until_its_store(kind, offset, read):
    # A reader in another process can look at any moment of a write. The store converts
    # the value first and writes it in one access: in between, the field is the old value
    # (struct.pack_into zero-filled it first: a held 60 mN read as 0 N over DDS).
    with SimBus.for_test('store') as bus:
        bus._put(kind, offset, 7)
        probe = Probe(9, lambda: read(bus))
        bus._put(kind, offset, probe)
        assert probe.seen == [7] and read(bus) == 9


WRITER = '''
import sys
from tcp_muscle_control.sim.sim_bus import SimBus
bus = SimBus(sys.argv[1])
forces = (0.060, 0.061)
bus.set_force('index', forces[0])
bus.set_dac_voltage(0, 1.0)
i = 0
while bus.sim_seq == 0:
    i += 1
    bus.set_force('index', forces[i % 2])
bus.close()
'''


@pytest.mark.system
def test_a_reader_sees_only_forces_written_while_another_process_writes():
    # Until the reader has seen the force change CHANGES times under its eyes: the old
    # stores made about one read in forty of a field being written read 0.
    changes = 2000
    with SimBus.for_test('race') as bus:
        writer = subprocess.Popen([sys.executable, '-c', WRITER, bus.name])
        try:
            seen, last, changed = set(), None, 0
            deadline = time.monotonic() + 120.0
            while changed < changes and time.monotonic() < deadline:
                if bus.dac_writes(0) == 0:
                    assert writer.poll() is None, 'the writer ended before it wrote'
                    continue
                for _ in range(1000):
                    force = bus.true_force('index')
                    seen.add(force)
                    changed += force != last
                    last = force
            assert changed >= changes, f'the force changed only {changed} times'
            assert seen == {0.060, 0.061}, f'read values never written: {seen - {0.060, 0.061}}'
        finally:
            bus.beat()
            writer.wait(timeout=60)

    with pytest.raises(SimBusError):
        SimBus('../etc')
    with SimBus.for_test('bad') as bus:
        with pytest.raises(ValueError):
            bus.set_adc_fault('index', 'melt')
        with pytest.raises(ValueError):
            bus.set_adc_fault('index', 'spike', every=0)
        with pytest.raises(IndexError):
            bus.set_dac_voltage(8, 1.0)
        with pytest.raises(ValueError):
            bus.force('pinky')


@pytest.mark.unit
def test_stale_layout_is_refused():
    with SimBus.for_test('stale') as bus:
        path = bus.path
        with open(path, 'r+b') as stream:
            stream.seek(4)
            stream.write(b'\x63\x00')  # another version
        with pytest.raises(SimBusError, match='version'):
            SimBus(bus.name)


@pytest.mark.unit
def test_docs_list_every_parameter():
    from conftest import REPO
    from tcp_muscle_control.params.load_cell import CELL_PARAMS, LOAD_CELL_PARAMS
    from tcp_muscle_control.params.muscle_sim import MUSCLE_SIM_PARAMS
    driver_doc = (REPO / 'doc' / 'load_cell_driver.md').read_text()
    sim_doc = (REPO / 'doc' / 'simulation.md').read_text()
    for spec in LOAD_CELL_PARAMS:
        assert f'`{spec.name}`' in driver_doc, spec.name
    for spec in CELL_PARAMS:
        assert f'`<finger>.{spec.name}`' in driver_doc, spec.name
    for spec in MUSCLE_SIM_PARAMS:
        assert f'`{spec.name}`' in sim_doc, spec.name
    for name in ('model.a_c', 'model.b_c', 'channel', 'amplifier_gain', 'amplifier_offset_v'):
        assert f'`<finger>.{name}`' in sim_doc, name
