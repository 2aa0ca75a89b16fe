#!/usr/bin/env bash
# Prints the path of the uv that installs the venv (`make`'s install step, `make lock`),
# bringing it from the package index the first time: uv UV_VERSION goes to the user's cache
# directory (XDG_CACHE_HOME, or ~/.cache), shared by every clone of this machine's user,
# through the Python's own pip (`pip install --target`, into a temporary folder renamed into
# place once uv runs, so a killed download is never taken for uv). UV=/path/to/uv uses that
# one instead. Exits 1, printing nothing on stdout, when uv cannot be had: the caller then
# installs with pip from the same lock.
#
#   scripts/uv.sh [PYTHON]
set -euo pipefail
UV_VERSION=0.13.15
python=${1:-python3.11}
if [ -n "${UV:-}" ]; then
  "$UV" --version > /dev/null && { echo "$UV"; exit 0; }
  exit 1
fi
cache=${XDG_CACHE_HOME:-$("$python" -c 'import os; print(os.path.expanduser("~/.cache"))')}
home="$cache/tcp_muscle_control/uv-$UV_VERSION"
if [ -x "$home/bin/uv" ] && "$home/bin/uv" --version > /dev/null 2>&1; then
  echo "$home/bin/uv"
  exit 0
fi
# A folder there that does not run (a broken copy) is replaced.
rm -rf "$home"
mkdir -p "$(dirname "$home")"
tmp=$(mktemp -d "$home.tmp.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
"$python" -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
  --no-deps --no-compile --target "$tmp" "uv==$UV_VERSION" > "$tmp.log" 2>&1 \
  || { cat "$tmp.log" >&2; rm -f "$tmp.log"; exit 1; }
rm -f "$tmp.log"
"$tmp/bin/uv" --version > /dev/null || exit 1
# Another install may have put one there meanwhile: then that one is used.
mv -T "$tmp" "$home" 2> /dev/null || [ -x "$home/bin/uv" ] || exit 1
echo "$home/bin/uv"
