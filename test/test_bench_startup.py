"""
The start-up benchmark's CPU-to-ready figures, on real processes (their shape, never their size).

Each executable the launch file starts is started alone, once, and the CPU it used when it
printed its start-up line is read from /proc; the floor process (rclpy, the force message
and one node) likewise. The sum over the launch file's processes, and the bound it sets on
this machine's cores, come out of the same figures.
"""

import os
import subprocess
import sys

import pytest

from conftest import CONFIG
from tcp_muscle_control.bench.startup import (format_table, LAUNCH_PROCESSES, process_cpu_s,
                                              StartupBench)

pytestmark = pytest.mark.dds


@pytest.fixture
def bench(domain_id):
    bench = StartupBench(CONFIG)
    yield bench
    bench.close()


def test_process_cpu_counts_the_work_of_a_process():
    def start(work):
        proc = subprocess.Popen([sys.executable, '-c', f'import sys\n{work}\n'
                                 'print("done", flush=True)\nsys.stdin.read()'],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == 'done'
        return proc
    # /proc counts CPU in clock ticks (10 ms): a bare interpreter's start can take less, so
    # the lighter process does some work too (about a tenth of the other's).
    light, busy = start('sum(range(2_000_000))'), start('sum(range(20_000_000))')
    try:
        assert process_cpu_s(busy.pid) > process_cpu_s(light.pid) > 0.0
    finally:
        for proc in (light, busy):
            proc.communicate('')


@pytest.mark.timeout(120)
def test_cpu_to_ready_of_each_launch_process_and_their_bound(bench):
    figures, launch = bench.cpu_to_ready(1)
    assert set(figures) == {'floor'} | {name for name, _, _ in LAUNCH_PROCESSES}
    for name, figure in figures.items():
        # Each one came up: it printed its start-up line and had used CPU by then.
        assert figure['failed'] == 0, name
        assert figure['median_s'] > 0.0
    total = sum(count * figures[name]['median_s'] for name, count, _ in LAUNCH_PROCESSES)
    assert launch['launch_cpu_s'] == pytest.approx(total)
    assert launch['cores'] == os.cpu_count()
    assert launch['launch_cpu_bound_s'] == pytest.approx(total / os.cpu_count())
    table = format_table({f'cpu_{name}': figure for name, figure in figures.items()})
    assert all(f'| cpu_{name} | 1 | 0 |' in table for name in figures)
