"""
Print constraints.txt from requirements.lock: the lock's pins, one ``name==version`` a line.

    python3 scripts/constraints_from_lock.py requirements.lock > constraints.txt

``scripts/lock.sh`` (``make lock``) runs it after each lock; ``test/test_lock.py`` checks
that constraints.txt is what it prints. Standard library only: it runs before any venv.
"""

import re
import sys

HEADER = ('# Generated from requirements.lock by `make lock` (scripts/lock.sh): do not edit.\n'
          '# The full pinned set as plain pins, for pip -c; the lock holds the hashes.\n')
# A requirement line of a uv / pip-compile lock: name[extras]==version, then hashes.
_PIN = re.compile(r'^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;\\]+)')


def normalise(name):
    """Return a package name as PEP 503 compares it."""
    return re.sub(r'[-_.]+', '-', name).lower()


def lock_pins(text):
    """
    Return ``{name: {'version', 'hashes', 'via'}}`` of a lock's text, names as written.

    :param text: the lock, as ``uv pip compile --generate-hashes`` writes it; ``via`` is
        what the lock says asks for the package (``-r requirements.txt``, or other names).
    """
    pins = {}
    pin = None
    for line in text.splitlines():
        match = _PIN.match(line)
        stripped = line.strip()
        if match:
            pin = pins[match.group(1)] = {'version': match.group(3), 'hashes': [], 'via': []}
        elif pin is None or not line.startswith(' '):
            pin = None
        elif stripped.startswith('--hash='):
            pin['hashes'].append(stripped.split('=', 1)[1].rstrip(' \\'))
        elif stripped.startswith('# via'):
            pin['via'] += [stripped[len('# via'):].strip()] if stripped != '# via' else []
        elif stripped.startswith('#'):
            pin['via'].append(stripped.lstrip('# ').strip())
    return pins


def constraints(text):
    """Return constraints.txt's text for the lock's text."""
    pins = lock_pins(text)
    lines = [f'{name}=={pins[name]["version"]}' for name in sorted(pins, key=normalise)]
    return HEADER + '\n'.join(lines) + '\n'


if __name__ == '__main__':
    with open(sys.argv[1]) as lock:
        sys.stdout.write(constraints(lock.read()))
