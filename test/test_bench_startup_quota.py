"""
The quarter-core start-up benchmark: its cgroup, its parsers, its phase markers.

The cgroup test makes a real group with a quota and runs a child in it when this process may
(root, a cpu controller), and skips saying why otherwise; a real hand start shows every phase
the benchmark reads from its log lines, in order; the parsers are pure. One test checks the
install itself: every module of the hand's start in the venv has compiled bytecode beside it.
"""

import subprocess
import sys
import sysconfig
import time

import pytest

from conftest import wait_until
from tcp_muscle_control.bench import cpu_quota
from tcp_muscle_control.bench.cpu_quota import (core_share, CpuGroup, parse_cpu_stat,
                                                QUARTER_CORE, quota_text)
from tcp_muscle_control.bench.procs import stop
from tcp_muscle_control.bench.startup_quota import (_Lines, CASES, DRIVER_ENTRIES,
                                                    format_report, HAND_PHASES,
                                                    median_imports, parse_importtime)

IMPORTTIME = '''import time: self [us] | cumulative | imported package
import time:       120 |        120 |   _io
import time:      4000 |       9000 | tcp_muscle_control.nodes.hand
import time:        50 |       5000 |   rclpy
import time:      7000 |       7000 |     rclpy.impl.implementation_singleton
[INFO] [1.0] [x]: a log line between them
'''


@pytest.mark.unit
def test_importtime_parser_ranks_imports_by_their_own_time():
    top = parse_importtime(IMPORTTIME, top=2)
    assert top == [('rclpy.impl.implementation_singleton', 7.0, 7.0),
                   ('tcp_muscle_control.nodes.hand', 4.0, 9.0)]
    assert len(parse_importtime(IMPORTTIME)) == 4
    assert len(parse_importtime(IMPORTTIME, None)) == 4


@pytest.mark.unit
def test_median_imports_ranks_by_the_median_of_the_runs_that_imported_a_module():
    stalled = IMPORTTIME.replace('      4000 |       9000 |', '     90000 |      95000 |')
    top = median_imports([IMPORTTIME, IMPORTTIME, stalled], top=2)
    # One run's stall of the hand's module does not move its median.
    assert top == [('rclpy.impl.implementation_singleton', 7.0, 7.0),
                   ('tcp_muscle_control.nodes.hand', 4.0, 9.0)]
    only_once = 'import time:     30000 |      30000 | late_module\n'
    assert median_imports([IMPORTTIME, only_once], top=1) == [('late_module', 30.0, 30.0)]


@pytest.mark.unit
def test_the_report_has_a_respawn_row_per_driver_entry_and_case():
    def entry(wall_s):
        row = {'wall_s': wall_s, 'group_cpu_s': wall_s / 4, 'commanded_s': 3.0,
               'commanded_cpu_s': 0.5, 'held_max_v': 0.0}
        return dict(row, tries=[row], failed=0)
    respawn = {name: {label: entry(0.5 + i + j) for j, (label, _) in enumerate(CASES)}
               for i, (name, _) in enumerate(DRIVER_ENTRIES)}
    text = format_report({'reference_s': 0.3, 'load_average_1min': 1.0,
                          'load_average_1min_end': 1.0, 'respawn': respawn})
    for i, (name, _) in enumerate(DRIVER_ENTRIES):
        line = next(t for t in text.splitlines() if name in t and 'first word' in t)
        assert [c.strip() for c in line.split('|')[2:4]] == [f'{0.5 + i:.2f}',
                                                             f'{1.5 + i:.2f}']
    assert 'hand: exec' not in text


@pytest.mark.unit
def test_cpu_stat_quota_and_share():
    stat = parse_cpu_stat('usage_usec 2500\nnr_periods 10\nnr_throttled 3\nthrottled_usec 900\n')
    assert stat == {'usage_usec': 2500, 'nr_periods': 10, 'nr_throttled': 3,
                    'throttled_usec': 900}
    assert quota_text(QUARTER_CORE) == '2500 10000'
    assert quota_text(None) == 'max 100000'
    assert core_share(QUARTER_CORE) == 0.25
    assert core_share(None) is None


@pytest.mark.unit
def test_cgroup_version_of_a_tree(tmp_path):
    assert cpu_quota.cgroup_version(tmp_path) is None
    assert 'no cgroup' in cpu_quota.unavailable(tmp_path)
    (tmp_path / 'cpu').mkdir()
    (tmp_path / 'cpu' / 'cpu.cfs_quota_us').write_text('-1\n')
    (tmp_path / 'cpuacct').mkdir()
    (tmp_path / 'cpuacct' / 'cpuacct.usage').write_text('0\n')
    assert cpu_quota.cgroup_version(tmp_path) == 1
    (tmp_path / 'cgroup.controllers').write_text('cpuset cpu io memory\n')
    assert cpu_quota.cgroup_version(tmp_path) == 2


@pytest.mark.system
@pytest.mark.timeout(120)
def test_a_hand_start_passes_every_phase_in_order(ros_env, bus):
    # The phases are read from the hand's own log lines: each one is printed, in order.
    command = [sys.executable, '-m', 'tcp_muscle_control.nodes.hand', '--sim-bus', bus.name,
               '--namespace', f'/phases_{ros_env["ROS_DOMAIN_ID"]}', '--no-action-servers']
    proc = subprocess.Popen(command, env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines = _Lines(proc, time.monotonic())
    try:
        assert wait_until(lambda: any(HAND_PHASES[-1][1] in line for _, _, line in lines.lines),
                          timeout_s=60.0), [line for _, _, line in lines.lines]
    finally:
        stop(proc)
        lines.join()
        proc.stdout.close()
    phases = lines.phases()
    assert [name for name, _, _ in phases] == [name for name, _, _ in HAND_PHASES]
    walls = [wall for _, wall, _ in phases]
    cpus = [cpu for _, _, cpu in phases]
    assert None not in walls and None not in cpus
    assert walls == sorted(walls) and cpus == sorted(cpus)
    assert cpus[0] > 0.0


@pytest.mark.system
def test_a_quarter_core_holds_a_child_to_a_quarter():
    reason = cpu_quota.unavailable()
    if reason is not None:
        pytest.skip(reason)
    group = CpuGroup(f'tcp_muscle_test_{id(object())}', QUARTER_CORE)
    try:
        # 0.3 CPU s of work: at least 1.2 s of periods, most of them throttled.
        proc = subprocess.run([sys.executable, '-c',
                               'import time\nt = time.process_time()\n'
                               'while time.process_time() - t < 0.3:\n    pass\n'],
                              preexec_fn=group.preexec, timeout=60)
        assert proc.returncode == 0
        assert group.cpu_s() >= 0.3
        periods, seconds = group.throttled()
        assert periods > 0 and seconds > 0.0
    finally:
        group.close()
    assert not group.dirs


@pytest.mark.unit
def test_without_root_the_quota_cases_are_skipped_saying_why(tmp_path):
    (tmp_path / 'cgroup.controllers').write_text('cpu memory\n')
    assert 'needs root' in cpu_quota.unavailable(tmp_path, euid=1000)
    assert cpu_quota.unavailable(tmp_path / 'none', euid=0).startswith('no cgroup')


@pytest.mark.system
def test_every_module_of_the_start_path_in_the_venv_has_its_bytecode():
    # The install compiles bytecode: a read-only install never compiles at a start.
    code = ('import importlib.util, os, sys, sysconfig\n'
            'import tcp_muscle_control.nodes.hand, tcp_muscle_control.nodes.dac_driver\n'
            'import tcp_muscle_control.nodes.force_controller\n'
            'import tcp_muscle_control.nodes.load_cell_driver\n'
            'import tcp_muscle_control.nodes.muscle_sim\n'
            'import tcp_muscle_control.nodes.gripper_actions\n'
            'roots = {sysconfig.get_paths()[k] for k in ("purelib", "platlib")}\n'
            'for m in list(sys.modules.values()):\n'
            '    f = getattr(m, "__file__", None) or ""\n'
            '    if f.endswith(".py") and any(f.startswith(r) for r in roots) and \\\n'
            '            not os.path.exists(importlib.util.cache_from_source(f)):\n'
            '        print(m.__name__)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert sysconfig.get_paths()['purelib']
    assert result.stdout.split() == [], 'compiled at every start: ' + result.stdout[:400]
