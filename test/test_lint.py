"""Linters as ament runs them: flake8 (setup.cfg: 99 columns, quotes, import order), pep257."""

import subprocess
import sys

import pytest

from conftest import REPO


pytestmark = pytest.mark.system

SOURCES = ['tcp_muscle_control', 'test', 'launch', 'setup.py']


def _run(*args):
    return subprocess.run([sys.executable, '-m', *args], cwd=REPO, capture_output=True,
                          text=True, timeout=240)


def test_flake8():
    result = _run('flake8', *SOURCES)
    assert result.returncode == 0, result.stdout + result.stderr


def test_pep257():
    result = _run('pydocstyle', 'tcp_muscle_control', 'launch')
    assert result.returncode == 0, result.stdout + result.stderr
