"""The phase report of ``make demo`` and ``make test`` (tcp_muscle_control.tools.phases)."""

import os
import sys

import pytest

from tcp_muscle_control.tools import phases

pytestmark = pytest.mark.unit


def _write(path, mtime_s):
    path.write_text('uv\t0.1\tuv 0.13.15\nvenv\t0.4\tuv venv\npackages\t12.5\t174 pinned\n'
                    'control_msgs\t0.6\tfrom the cache (abc)\n')
    os.utime(path, (mtime_s, mtime_s))


def test_an_install_of_this_run_lists_each_phase_and_adds_it_up(tmp_path):
    path = tmp_path / '.phases'
    _write(path, 1000.0)
    lines = phases.report(path, 999.0, 'demo', 20.0, 'exit status 0')
    assert lines[0] == 'phase report (wall time)'
    rows = {line.split()[0]: line for line in lines[1:]}
    assert list(rows) == ['uv', 'venv', 'packages', 'control_msgs', 'demo', 'total']
    assert 'from the cache (abc)' in rows['control_msgs'] and '0.6 s' in rows['control_msgs']
    assert rows['total'].split()[1] == '33.6'


def test_an_older_install_is_not_counted_in_this_run(tmp_path):
    path = tmp_path / '.phases'
    _write(path, 1000.0)
    lines = phases.report(path, 2000.0, 'suite', 300.0)
    assert 'up to date' in lines[1] and 'packages 12.5 s' in lines[1]
    assert lines[-1].split()[1] == '300.0'
    assert 'no phase record' in phases.report(tmp_path / 'none', 0.0, 'suite', 1.0)[1]


def test_the_command_runs_and_its_status_is_kept(tmp_path, capsys):
    path = tmp_path / '.phases'
    _write(path, 1000.0)
    code = phases.main(['--phases', str(path), '--since', '0', '--name', 'demo', '--',
                        sys.executable, '-c', 'raise SystemExit(3)'])
    assert code == 3
    out = capsys.readouterr().out
    assert 'exit status 3' in out and 'CPU' in out
