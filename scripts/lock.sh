#!/usr/bin/env bash
# Regenerates requirements.lock from requirements.txt (`make lock`), then constraints.txt
# from the lock. The lock is the one source of truth of the install: the full transitive
# set, each pinned with the hashes of its files, for CPython 3.11 on Linux; constraints.txt
# is the same set as plain pins (pip -c), written from it. A pin already in the lock is kept
# unless requirements.txt asks otherwise (UPGRADE=1 lets every package move to its newest
# version that requirements.txt allows). test/test_lock.py fails when requirements.txt, the
# lock and constraints.txt disagree.
#
#   scripts/lock.sh [UV]      (UV: the uv to use; default: the one scripts/uv.sh brings)
set -euo pipefail
cd "$(dirname "$0")/.."
uv=${1:-$(bash scripts/uv.sh)}
upgrade=()
[ "${UPGRADE:-0}" = 1 ] && upgrade=(--upgrade)
"$uv" pip compile requirements.txt "${upgrade[@]}" --quiet --generate-hashes \
  --python-version 3.11 --python-platform x86_64-unknown-linux-gnu \
  --custom-compile-command 'make lock' -o requirements.lock
python3 scripts/constraints_from_lock.py requirements.lock > constraints.txt
echo "requirements.lock: $(grep -c '^[A-Za-z0-9]' requirements.lock) packages; constraints.txt written from it"
