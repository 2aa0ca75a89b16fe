"""
The cache of built interface packages (interfaces/cache.py): keyed by content, checked whole.

A small fake install tree stands in for a built package: an entry is stored and installed
byte for byte (the venv's path written back into text files), and an entry that is
truncated, changed, short of a file or with a file more, or half-written, is never
installed: the caller builds again.
"""

import importlib.util
import os
import shutil

import pytest

from conftest import REPO

pytestmark = pytest.mark.unit

_spec = importlib.util.spec_from_file_location('interface_cache',
                                               REPO / 'interfaces' / 'cache.py')
cache = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cache)

KEY = 'ab' * 32


@pytest.fixture
def staged(tmp_path):
    """A staged install tree of a built venv at ``tmp_path/built/venv`` (its DESTDIR copy)."""
    venv = tmp_path / 'built' / 'venv'
    stage = tmp_path / 'stage' / str(venv).lstrip('/')
    (stage / 'lib').mkdir(parents=True)
    (stage / 'lib' / 'libfake.so').write_bytes(b'\x7fELF\0binary ' + str(venv).encode())
    os.chmod(stage / 'lib' / 'libfake.so', 0o755)
    (stage / 'share' / 'fake' / 'cmake').mkdir(parents=True)
    (stage / 'share' / 'fake' / 'cmake' / 'export.cmake').write_text(
        f'set(_prefix "{venv}")\nset(_inc "{venv}/include")\n')
    (stage / 'share' / 'fake' / 'empty').write_text('')
    os.symlink('libfake.so', stage / 'lib' / 'libfake.so.1')
    return venv, stage


def _store(tmp_path, staged):
    venv, stage = staged
    return cache.store('fake', KEY, venv, stage, root=tmp_path / 'cache')


def test_an_entry_installs_the_tree_with_the_new_venvs_path(tmp_path, staged):
    entry = _store(tmp_path, staged)
    assert entry == cache.entry_path('fake', KEY, tmp_path / 'cache')
    assert str(staged[0]).encode() not in (
        entry / 'tree' / 'share' / 'fake' / 'cmake' / 'export.cmake').read_bytes()
    other = tmp_path / 'clone2' / '.venv'
    assert cache.install('fake', KEY, other, root=tmp_path / 'cache')
    assert (other / 'share' / 'fake' / 'cmake' / 'export.cmake').read_text() == (
        f'set(_prefix "{other}")\nset(_inc "{other}/include")\n')
    # A binary file is copied as it is, mode included.
    assert (other / 'lib' / 'libfake.so').read_bytes() == (
        staged[1] / 'lib' / 'libfake.so').read_bytes()
    assert os.stat(other / 'lib' / 'libfake.so').st_mode & 0o777 == 0o755
    assert os.readlink(other / 'lib' / 'libfake.so.1') == 'libfake.so'
    assert (other / 'share' / 'fake' / 'empty').read_text() == ''


def _truncate(entry):
    path = entry / 'tree' / 'lib' / 'libfake.so'
    path.write_bytes(path.read_bytes()[:5])


def _change(entry):
    path = entry / 'tree' / 'share' / 'fake' / 'cmake' / 'export.cmake'
    path.write_text(path.read_text().replace('include', 'exclude'))


def _remove(entry):
    (entry / 'tree' / 'share' / 'fake' / 'empty').unlink()


def _add(entry):
    (entry / 'tree' / 'lib' / 'stray.so').write_bytes(b'stray')


def _cut_manifest(entry):
    path = entry / 'MANIFEST'
    path.write_text(path.read_text()[:40])


def _retarget_link(entry):
    link = entry / 'tree' / 'lib' / 'libfake.so.1'
    link.unlink()
    os.symlink('elsewhere.so', link)


@pytest.mark.parametrize('damage', [_truncate, _change, _remove, _add, _cut_manifest,
                                    _retarget_link])
def test_a_damaged_entry_is_removed_and_never_installed(tmp_path, staged, damage):
    entry = _store(tmp_path, staged)
    damage(entry)
    target = tmp_path / 'clone2' / '.venv'
    assert not cache.install('fake', KEY, target, root=tmp_path / 'cache')
    assert not entry.exists()
    assert not target.exists()
    # The rebuild stores it again, and that entry installs.
    _store(tmp_path, staged)
    assert cache.install('fake', KEY, target, root=tmp_path / 'cache')


def test_a_half_written_entry_is_not_taken_for_one(tmp_path, staged):
    entry = _store(tmp_path, staged)
    # What a store killed before its rename leaves: a temporary folder beside the entries.
    half = entry.parent / f'.{entry.name}.xyz'
    shutil.copytree(entry, half)
    shutil.rmtree(entry)
    assert not cache.install('fake', KEY, tmp_path / 'v', root=tmp_path / 'cache')
    # An entry of another key (another build's inputs) is not this one either.
    _store(tmp_path, staged)
    other_key = 'cd' * 32
    shutil.copytree(entry, cache.entry_path('fake', other_key, tmp_path / 'cache'))
    assert not cache.install('fake', other_key, tmp_path / 'v', root=tmp_path / 'cache')


def test_the_key_follows_the_packages_content(tmp_path):
    package = tmp_path / 'fake_msgs'
    (package / 'msg').mkdir(parents=True)
    (package / 'msg' / 'A.msg').write_text('float64 x\n')
    (package / 'CMakeLists.txt').write_text('project(fake_msgs)\n')
    first = cache.key(package)
    assert cache.key(package) == first
    assert cache.key(package, extra=['another compiler']) != first
    (package / 'msg' / 'A.msg').write_text('float64 y\n')
    assert cache.key(package) != first
    (package / 'msg' / 'A.msg').write_text('float64 x\n')
    (package / 'msg' / 'B.msg').write_text('')
    assert cache.key(package) != first


def test_the_cache_lives_in_the_users_cache_directory(tmp_path):
    assert cache.cache_root({'XDG_CACHE_HOME': str(tmp_path)}) == (
        tmp_path / 'tcp_muscle_control' / 'interfaces')
    home = os.path.expanduser('~')
    assert cache.cache_root({}) == (
        cache.Path(home) / '.cache' / 'tcp_muscle_control' / 'interfaces')


def test_every_shared_file_of_interfaces_is_an_input_of_each_key(tmp_path):
    here = tmp_path / 'interfaces'
    (here / 'cmake' / 'stand_in').mkdir(parents=True)
    (here / 'a_msgs' / 'msg').mkdir(parents=True)
    for rel in ('build_into_venv.sh', 'helpers.cmake', 'cmake/stand_in/Config.cmake',
                'README.md', 'a_msgs/package.xml', 'a_msgs/msg/A.msg'):
        (here / rel).write_text(rel)
    assert [p.relative_to(here).as_posix() for p in cache.shared_inputs(here)] == [
        'build_into_venv.sh', 'cmake/stand_in/Config.cmake', 'helpers.cmake']
    # The repository's own: the CMake helper the packages include is one of them.
    assert cache.HERE / 'python_includes.cmake' in cache.shared_inputs()
