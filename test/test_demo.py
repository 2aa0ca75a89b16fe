"""``make demo`` end to end, on a shortened schedule: it runs, reports, plots and exits 0."""

import os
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
    # The one-line view repeats through the run (its length follows the fingers' settling).
    times = [float(line[2:].split('s', 1)[0]) for line in progress]
    assert len(times) >= 3 and times[0] == 0.0, progress
    assert all(b > a for a, b in zip(times, times[1:])), times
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


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_demo_on_the_mujoco_plant_draws_the_grasp(ros_env, tmp_path):
    """
    ``demo --plant mujoco``: exits 0 with the DAC at 0 V, and pictures the grasp.

    Slow (half a minute: the grasp, then the muscles cooling until the hand opens), so in
    ``make test-mujoco`` rather than ``make test``.
    """
    pytest.importorskip('mujoco')
    from matplotlib import image
    out = tmp_path / 'demo_out'
    proc = subprocess.run(
        [sys.executable, '-m', 'tcp_muscle_control.tools.demo', '--out', str(out),
         '--plant', 'mujoco', '--no-record', '--time-scale', '0.2'], env=ros_env,
        capture_output=True, text=True, timeout=140)
    text = proc.stdout
    assert proc.returncode == 0, text + proc.stderr[-3000:]
    assert 'DAC channels at 0 V: yes' in text
    skipped = [line for line in text.splitlines() if line.startswith('demo: no pictures')]
    if skipped:
        # No GL on this machine: one line says so, and only the pictures are missing.
        assert len(skipped) == 1
        pytest.skip(skipped[0])
    pictures = {name: image.imread(out / f'grasp_{name}.png')[..., :3]
                for name in ('open', 'closed', 'released')}
    for name, pixels in pictures.items():
        assert pixels.shape == (480, 640, 3), name
        # The object (its blue) fills a good part of every picture.
        blue = (pixels[..., 2] > 0.6) & (pixels[..., 0] < 0.35)
        assert blue.mean() > 0.01, name
    # The fingers moved between the pictures: closed differs from open and from released.
    assert abs(pictures['closed'] - pictures['open']).mean() > 0.01
    assert abs(pictures['closed'] - pictures['released']).mean() > 0.01


def test_without_gl_the_pictures_say_so_in_one_line(tmp_path):
    """No GL context (here: MUJOCO_GL=glfw, which mujoco-core has no module for): status 3."""
    pytest.importorskip('mujoco')
    states = tmp_path / 'poses.json'
    states.write_text('{"open": {"positions": {}, "object_xyz_m": null, "object_quat": null}}')
    env = dict(os.environ, MUJOCO_GL='glfw')
    proc = subprocess.run([sys.executable, '-m', 'tcp_muscle_control.tools.mujoco_pictures',
                           str(states), '--out', str(tmp_path / 'out')], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('mujoco_pictures: no OpenGL'), lines
    assert not list((tmp_path / 'out').glob('*.png'))
