"""
Stale Fast DDS shared-memory files: a dead process's are removed, a live process's never.

Files of the Fast DDS forms are made in a directory of the test's own; a child process plays
a live participant, as Fast DDS's own does: it holds an exclusive flock on its segment's
``_el`` file and maps its segment and its port (the file closed after mapping).
"""

import mmap
import os
import subprocess
import sys
import time

import pytest

from tcp_muscle_control.nodes.dds_shm import remove_stale

pytestmark = pytest.mark.unit

LIVE = '''
import fcntl, mmap, os, sys
d = sys.argv[1]
lock = os.open(os.path.join(d, 'fastrtps_1111111111111111_el'), os.O_RDONLY)
fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
maps = []
for name in ('fastrtps_1111111111111111', 'fastrtps_port7411'):
    with open(os.path.join(d, name), 'r+b') as f:  # closed: only the mapping holds it
        maps.append(mmap.mmap(f.fileno(), 0))
print('ready', flush=True)
sys.stdin.read()
'''
DEAD = ['fastrtps_aaaaaaaaaaaaaaaa', 'fastrtps_aaaaaaaaaaaaaaaa_el', 'fastrtps_port7413',
        'fastrtps_port7413_el', 'sem.fastrtps_port7413_mutex', 'fastrtps_bbbbbbbbbbbbbbbb',
        'fastrtps_cccccccccccccccc_el']
ALIVE = ['fastrtps_1111111111111111', 'fastrtps_1111111111111111_el', 'fastrtps_port7411']
OTHERS = ['tcp_muscle_bus.tcp_muscle_sim', 'fastrtps_not_a_segment', 'sem.other_mutex']


def test_only_the_files_of_dead_processes_are_removed(tmp_path):
    for name in DEAD + ALIVE + OTHERS:
        (tmp_path / name).write_bytes(b'' if name.endswith('_el') else bytes(mmap.PAGESIZE))
    live = subprocess.Popen([sys.executable, '-c', LIVE, str(tmp_path)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        assert live.stdout.readline().strip() == 'ready'
        # Everything is younger than the minimum age: a process may be about to map it.
        assert remove_stale(tmp_path) == []
        later = time.time() + 120.0
        removed = remove_stale(tmp_path, now_s=later)
        assert sorted(removed) == sorted(DEAD)
        assert sorted(os.listdir(tmp_path)) == sorted(ALIVE + OTHERS)
        assert remove_stale(tmp_path, now_s=later) == []
    finally:
        live.stdin.close()
        assert live.wait(10) == 0
    # Its owner gone, the live participant's files are stale too.
    assert sorted(remove_stale(tmp_path, now_s=time.time() + 120.0)) == sorted(ALIVE)
    assert sorted(os.listdir(tmp_path)) == sorted(OTHERS)


BREAK = '''
import os, signal, sys, time
from pathlib import Path
from tcp_muscle_control.nodes import dds_shm
d = Path(sys.argv[1])
unlink = Path.unlink


def unlink_during_a_break(self, *args, **kwargs):
    # The kernel's lease-break notice to the holder: SIGIO, as when another process opens
    # the file while the lease is held.
    os.kill(os.getpid(), signal.SIGIO)
    return unlink(self, *args, **kwargs)


Path.unlink = unlink_during_a_break
removed = dds_shm.remove_stale(d, now_s=time.time() + 3600.0)
print(sorted(removed), signal.getsignal(signal.SIGIO) == signal.SIG_DFL, flush=True)
'''


def test_a_lease_break_during_the_removal_does_not_end_the_process(tmp_path):
    # SIGIO's default action ends a process: the removal ignores it while it holds leases,
    # and restores the default after.
    for name in ('fastrtps_port7415', 'fastrtps_port7415_el'):
        (tmp_path / name).write_bytes(b'\0' * 64)
    done = subprocess.run([sys.executable, '-c', BREAK, str(tmp_path)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, (done.returncode, done.stderr)
    assert done.stdout.split() == ["['fastrtps_port7415',", "'fastrtps_port7415_el']", 'True']
    assert not list(tmp_path.iterdir())
