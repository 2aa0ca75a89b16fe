"""
The cache of built interface packages (interfaces/build_into_venv.sh runs it).

An entry is one package's install tree, as ``cmake --install`` wrote it under the venv, kept
in ``$XDG_CACHE_HOME/tcp_muscle_control/interfaces/<package>-<key>/`` (``~/.cache`` without
XDG_CACHE_HOME): ``tree/`` holds the files by their path under the venv, and ``MANIFEST``
the size, SHA-256 and mode of each one. The key is a content hash of everything the build
reads: the package's folder (definitions, CMakeLists.txt, package.xml), the files of
interfaces/ every build reads (the build script, the generator stand-in, the CMake helpers
and this file), the installed ROS distributions of the venv (the pinned
generators and the message packages the interfaces depend on, name and version), the
Python version and platform, and the versions of cmake and the C compiler. A second clone
with the same inputs then installs the entry and builds nothing.

An entry is written in a temporary folder beside its place and renamed into it whole, so a
build or copy killed half-way never leaves a folder under the entry's name. Before an entry
is installed, every file is checked against its manifest (no file missing, none more, each
of its size and hash); an entry that fails is removed and the package is built again,
never installed from it.

The venv's own path, which CMake writes into a few text files (the package's CMake exports
and its setup scripts), is kept in the entry as a placeholder and written back as the
installing venv's path.

    python cache.py key PACKAGE_DIR
    python cache.py install PACKAGE KEY VENV      (exit 3: no valid entry)
    python cache.py store PACKAGE KEY VENV STAGED_VENV

Standard library only; ``key`` runs in the venv's Python, so that it sees the venv's
distributions.
"""

import hashlib
import importlib.metadata
import json
import os
from pathlib import Path
import platform
import shutil
import subprocess
import sys
import tempfile

FORMAT = 'tcp_muscle_control interface cache 1'
PLACEHOLDER = b'@TCP_MUSCLE_CONTROL_VENV@'
HERE = Path(__file__).resolve().parent
MISSING = 3


class CorruptEntry(Exception):
    """A cache entry that does not match its manifest."""


def cache_root(environ=None):
    """Return the folder of the interface cache (XDG_CACHE_HOME, or ~/.cache)."""
    environ = os.environ if environ is None else environ
    base = environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'tcp_muscle_control' / 'interfaces'


def _tool_version(*command):
    try:
        out = subprocess.run(command, capture_output=True, text=True, timeout=30).stdout
    except OSError:
        return 'absent'
    return out.splitlines()[0] if out else 'absent'


def ros_distributions():
    """Return the sorted ``name==version`` of the ROS distributions this Python sees."""
    names = set()
    for dist in importlib.metadata.distributions():
        name = dist.metadata['Name'] or ''
        if name.lower().startswith('ros-'):
            names.add(f'{name.lower()}=={dist.version}')
    return sorted(names)


def shared_inputs(here=HERE):
    """
    Return the files of interfaces/ that every package's build reads, sorted.

    All files there outside the package folders (those with a package.xml): the build
    script, this file, the generator stand-in under cmake/, the CMake helpers the packages
    include; not the prose (``*.md``).
    """
    packages = [p.parent for p in here.glob('*/package.xml')]
    return sorted(p for p in here.rglob('*')
                  if p.is_file() and p.suffix != '.md' and '__pycache__' not in p.parts
                  and not any(pkg in p.parents for pkg in packages))


def key(package_dir, extra=()):
    """
    Return the content hash of a package's build inputs (hex).

    :param package_dir: the package's folder in interfaces/.
    :param extra: more lines to hash (the tests' stand-ins for the tool versions).
    """
    digest = hashlib.sha256(FORMAT.encode())
    package_dir = Path(package_dir)
    inputs = [(f'package/{p.relative_to(package_dir)}', p)
              for p in sorted(package_dir.rglob('*')) if p.is_file()]
    inputs += [(f'interfaces/{p.relative_to(HERE)}', p) for p in shared_inputs()]
    for name, path in inputs:
        data = path.read_bytes()
        digest.update(f'{name}\0{len(data)}\0'.encode())
        digest.update(data)
    lines = [*ros_distributions(), sys.version, platform.machine(),
             _tool_version('cmake', '--version'), _tool_version('cc', '--version'), *extra]
    digest.update('\n'.join(lines).encode())
    return digest.hexdigest()


def entry_path(package, entry_key, root=None):
    """Return the folder of a package's entry for a key."""
    return (root or cache_root()) / f'{package}-{entry_key[:24]}'


def _files(tree):
    return sorted(p for p in tree.rglob('*') if p.is_file() or p.is_symlink())


def store(package, entry_key, venv, staged_venv, root=None):
    """
    Write the staged install tree of a package as its cache entry; return the entry.

    :param staged_venv: the venv's path under cmake's DESTDIR: the files the install wrote.
    """
    final = entry_path(package, entry_key, root)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{final.name}.', dir=final.parent))
    try:
        manifest = {'format': FORMAT, 'key': entry_key, 'files': {}, 'links': {}}
        staged_venv = Path(staged_venv)
        prefix = os.fsencode(os.path.abspath(venv))
        for path in _files(staged_venv):
            rel = str(path.relative_to(staged_venv))
            dest = tmp / 'tree' / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            if path.is_symlink():
                target = os.readlink(path)
                os.symlink(target, dest)
                manifest['links'][rel] = target
                continue
            data = path.read_bytes()
            if b'\0' not in data:
                data = data.replace(prefix, PLACEHOLDER)
            dest.write_bytes(data)
            mode = path.stat().st_mode & 0o777
            os.chmod(dest, mode)
            manifest['files'][rel] = [len(data), hashlib.sha256(data).hexdigest(), mode]
        (tmp / 'MANIFEST').write_text(json.dumps(manifest, indent=0, sort_keys=True))
        try:
            os.rename(tmp, final)
        except OSError:
            # Another build stored the same key meanwhile: keep the entry that is there.
            if not final.is_dir():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def read_entry(entry, entry_key):
    """
    Return ``{relative path: bytes or ('link', target)}`` of a verified entry.

    :raises CorruptEntry: a file missing, added, truncated or changed, or a bad manifest.
    """
    try:
        manifest = json.loads((entry / 'MANIFEST').read_text())
        files, links = manifest['files'], manifest['links']
        ok = manifest['format'] == FORMAT and manifest['key'] == entry_key
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise CorruptEntry(f'unreadable manifest ({error})')
    if not ok:
        raise CorruptEntry('the manifest is of another format or key')
    tree = entry / 'tree'
    found = {str(p.relative_to(tree)) for p in _files(tree)} if tree.is_dir() else set()
    if found != set(files) | set(links):
        missing = sorted((set(files) | set(links)) - found)
        extra = sorted(found - set(files) - set(links))
        raise CorruptEntry(f'files missing {missing[:3]} or not in the manifest {extra[:3]}')
    contents = {}
    for rel, target in links.items():
        if os.readlink(tree / rel) != target:
            raise CorruptEntry(f'{rel}: the link changed')
        contents[rel] = ('link', target)
    for rel, (size, sha256, _mode) in files.items():
        data = (tree / rel).read_bytes()
        if len(data) != size or hashlib.sha256(data).hexdigest() != sha256:
            raise CorruptEntry(f'{rel}: {len(data)} bytes of {size}, or another hash')
        contents[rel] = data
    return contents, files


def install(package, entry_key, venv, root=None):
    """
    Install a package's entry into ``venv``; return False when there is no valid entry.

    A corrupt entry is removed (and reported on stderr), so the caller builds it again.
    """
    entry = entry_path(package, entry_key, root)
    if not entry.is_dir():
        return False
    try:
        contents, files = read_entry(entry, entry_key)
    except CorruptEntry as error:
        print(f'{package}: cache entry {entry.name} is corrupt ({error}): removed, '
              'building again', file=sys.stderr)
        shutil.rmtree(entry, ignore_errors=True)
        return False
    venv = Path(venv)
    prefix = os.fsencode(os.path.abspath(venv))
    for rel, data in contents.items():
        dest = venv / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        if dest.is_symlink() or dest.exists():
            dest.unlink()
        if isinstance(data, tuple):
            os.symlink(data[1], dest)
            continue
        dest.write_bytes(data.replace(PLACEHOLDER, prefix) if b'\0' not in data else data)
        os.chmod(dest, files[rel][2])
    return True


def main(argv):
    """Run the command line (see the module's docstring)."""
    command, *args = argv
    if command == 'key':
        print(key(args[0]))
        return 0
    if command == 'install':
        return 0 if install(*args) else MISSING
    if command == 'store':
        print(store(*args))
        return 0
    raise SystemExit(f'unknown command {command}')


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
