"""
requirements.txt, requirements.lock and constraints.txt agree (``make lock`` writes the last two).

The lock is the install's one source of truth: ``scripts/install.sh`` installs it with its
hashes required, and constraints.txt is written from it. A change of requirements.txt
without ``make lock`` fails here.
"""

import importlib.metadata
import importlib.util
import re

import pytest

from conftest import REPO

pytestmark = pytest.mark.unit

_spec = importlib.util.spec_from_file_location(
    'constraints_from_lock', REPO / 'scripts' / 'constraints_from_lock.py')
lockfile = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lockfile)

FIX = 'run `make lock` (scripts/lock.sh) and commit requirements.lock and constraints.txt'
LOCK_TEXT = (REPO / 'requirements.lock').read_text()
LOCK = {lockfile.normalise(name): pin for name, pin in lockfile.lock_pins(LOCK_TEXT).items()}


def _requirements():
    """Return ``{normalised name: version}`` of requirements.txt's pins."""
    pins = {}
    for line in (REPO / 'requirements.txt').read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r'([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==(\S+)', line)
        assert match, f'requirements.txt pins every package exactly: {line!r}'
        pins[lockfile.normalise(match.group(1))] = match.group(3)
    return pins


def test_every_requirement_is_locked_at_its_pin():
    for name, version in _requirements().items():
        assert name in LOCK, f'{name} is in requirements.txt, not in the lock: {FIX}'
        assert LOCK[name]['version'] == version, (
            f'{name}: requirements.txt pins {version}, the lock {LOCK[name]["version"]}: {FIX}')


def test_the_lock_asks_for_nothing_requirements_txt_dropped():
    direct = {name for name, pin in LOCK.items() if '-r requirements.txt' in pin['via']}
    assert direct == set(_requirements()), FIX


def test_every_locked_package_has_its_hashes_and_a_reason():
    for name, pin in LOCK.items():
        assert pin['hashes'] and all(h.startswith('sha256:') for h in pin['hashes']), name
        assert pin['via'], f'{name}: nothing in the lock asks for it'
        for via in pin['via']:
            assert via == '-r requirements.txt' or lockfile.normalise(via) in LOCK, (name, via)


def test_constraints_txt_is_written_from_the_lock():
    assert (REPO / 'constraints.txt').read_text() == lockfile.constraints(LOCK_TEXT), FIX


def test_this_python_runs_the_locked_versions():
    installed = {lockfile.normalise(d.metadata['Name']): d.version
                 for d in importlib.metadata.distributions() if d.metadata['Name']}
    wrong = {name: (pin['version'], installed.get(name)) for name, pin in LOCK.items()
             if installed.get(name) != pin['version']}
    assert not wrong, f'(locked, installed): {wrong}; `make` installs the lock'


def test_the_lock_parser_reads_pins_hashes_and_reasons():
    text = ('# header\n'
            'foo-bar[x]==1.2 \\\n'
            '    --hash=sha256:aa \\\n'
            '    --hash=sha256:bb\n'
            '    # via\n'
            '    #   -r requirements.txt\n'
            '    #   baz\n'
            'baz==3.0 \\\n'
            '    --hash=sha256:cc\n'
            '    # via -r requirements.txt\n')
    pins = lockfile.lock_pins(text)
    assert pins == {
        'foo-bar': {'version': '1.2', 'hashes': ['sha256:aa', 'sha256:bb'],
                    'via': ['-r requirements.txt', 'baz']},
        'baz': {'version': '3.0', 'hashes': ['sha256:cc'], 'via': ['-r requirements.txt']}}
    assert lockfile.constraints(text).endswith('baz==3.0\nfoo-bar==1.2\n')
