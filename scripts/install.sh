#!/usr/bin/env bash
# make's install step: the venv, the locked packages, the interface packages of interfaces/
# (built, or from the cache) and this package (editable), each phase timed. The times go to
# VENV/.phases, which `make demo` and `make test` print after their own run
# (tcp_muscle_control/tools/phases.py), so that a slow phase shows itself.
#
#   scripts/install.sh VENV [PYTHON]
#
# The installer is uv (scripts/uv.sh brings it): `uv venv`, then `uv pip install` of
# requirements.lock with its hashes required. Without uv (no package index for it, or
# NO_UV=1) the same lock goes through pip, and the script says so once.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${1:?usage: install.sh VENV [PYTHON]}
python=${2:-python3.11}
phases=$(mktemp)
trap 'rm -f "$phases"' EXIT
now() { echo $(( $(date +%s%N) / 1000000 )); }
# phase NAME START NOTE: prints NAME's wall time since START (ms) and appends it to the file.
phase() {
  local secs
  secs=$(awk "BEGIN { printf \"%.1f\", ($(now) - $2) / 1000 }")
  printf 'install: %-13s %6s s  %s\n' "$1" "$secs" "$3"
  printf '%s\t%s\t%s\n' "$1" "$secs" "$3" >> "$phases"
}

t=$(now)
uv=
if [ "${NO_UV:-0}" != 1 ]; then
  uv=$(bash scripts/uv.sh "$python") || uv=
fi
if [ -n "$uv" ]; then
  how="uv $("$uv" --version | cut -d' ' -f2)"
  phase uv "$t" "$how ($uv)"
else
  how=pip
  echo "install: uv is not available; installing with pip from the same lock (requirements.lock)"
  phase uv "$t" "not available: pip"
fi
t=$(now)
if [ -x "$venv/bin/python" ]; then
  note="$how; the venv was there"
elif [ -n "$uv" ]; then
  "$uv" venv --quiet --python "$("$python" -c 'import sys; print(sys.executable)')" "$venv"
  note="$how venv"
else
  "$python" -m venv "$venv"
  note="$how: python -m venv"
fi
phase venv "$t" "$note"
py="$venv/bin/python"

# The lock only: the index's newest releases and this machine's own pip settings play no part
# (uv reads no pip configuration; pip's hash checking refuses anything the lock does not pin).
# Bytecode is compiled at install, as pip does: the Makefile's processes write none
# (PYTHONDONTWRITEBYTECODE), so a module without it would be compiled at every start.
t=$(now)
count=$(grep -c '^[A-Za-z0-9]' requirements.lock)
if [ -n "$uv" ]; then
  "$uv" pip install --quiet --python "$py" --compile-bytecode --require-hashes \
    -r requirements.lock
else
  "$py" -m pip install --quiet --disable-pip-version-check --require-hashes -r requirements.lock
fi
phase packages "$t" "$count pinned packages of requirements.lock ($how)"

PHASES="$phases" bash interfaces/build_into_venv.sh "$venv"

t=$(now)
if [ -n "$uv" ]; then
  "$uv" pip install --quiet --python "$py" --compile-bytecode --no-deps --no-build-isolation \
    -e .
else
  "$py" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
fi
phase package "$t" "tcp_muscle_control, editable"
mv "$phases" "$venv/.phases"
