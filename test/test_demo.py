"""``make demo`` end to end, on a shortened schedule: it runs, reports, plots and exits 0."""

import subprocess
import sys

import pytest

from tcp_muscle_control.hand_names import FINGERS


pytestmark = pytest.mark.system


@pytest.mark.timeout(120)
def test_demo_runs_and_reports(ros_env, tmp_path):
    out = tmp_path / 'demo_out'
    proc = subprocess.run(
        [sys.executable, '-m', 'tcp_muscle_control.tools.demo', '--out', str(out),
         '--time-scale', '0.4'], env=ros_env, capture_output=True, text=True, timeout=110)
    text = proc.stdout
    assert proc.returncode == 0, text + proc.stderr[-3000:]
    progress = [line for line in text.splitlines() if line.startswith('t=')]
    assert len(progress) >= 8
    assert all(f[:5] in progress[-1] for f in FINGERS)
    rows = {line.split()[0]: line.split() for line in text.splitlines()
            if line.split() and line.split()[0] in FINGERS}
    assert set(rows) == set(FINGERS)
    for finger, cols in rows.items():
        # step mN, rise s, settle s, overshoot mN, ss error mN, peak V
        assert len(cols) == 7, cols
        assert float(cols[6]) > 0.0, finger
        assert cols[2] != 'n/a', finger
    for name in (*FINGERS, 'hand'):
        png = out / f'{name}.png'
        assert png.is_file() and png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    assert 'DAC channels at 0 V: yes' in text
