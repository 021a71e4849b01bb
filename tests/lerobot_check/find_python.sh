#!/usr/bin/env bash
# Print the path of a Python >= 3.12 for the LeRobot check's venv (LeRobot 0.6.1 needs it; the
# project itself runs on 3.11). $LEROBOT_PYTHON, when set, is the only one tried; otherwise
# pyenv's 3.12 and 3.13 builds, then python3.12, python3.13 and python3 on PATH. Exit 1 with a
# one-line reason when none fits.
set -uo pipefail

candidates=()
if [ -n "${LEROBOT_PYTHON:-}" ]; then
  candidates+=("$LEROBOT_PYTHON")
else
  for root in "${PYENV_ROOT:-}" "${HOME:-/root}/.pyenv" /root/.pyenv; do
    [ -n "$root" ] || continue
    for dir in "$root"/versions/3.12* "$root"/versions/3.13*; do
      [ -x "$dir/bin/python" ] && candidates+=("$dir/bin/python")
    done
  done
  candidates+=(python3.12 python3.13 python3)
fi

for candidate in "${candidates[@]}"; do
  path=$(command -v "$candidate" 2>/dev/null) || continue
  # A pyenv shim for a version that is not selected fails here, and is skipped.
  if "$path" -c 'import sys, venv; sys.exit(0 if sys.version_info >= (3, 12) else 1)' \
      >/dev/null 2>&1; then
    echo "$path"
    exit 0
  fi
done
if [ -n "${LEROBOT_PYTHON:-}" ]; then
  echo "LEROBOT_PYTHON=$LEROBOT_PYTHON is not a Python >= 3.12 with venv" >&2
else
  echo "no Python >= 3.12 found (LeRobot 0.6.1 needs one): install it (pyenv install 3.12," \
       "or apt-get install python3.12-venv) or point LEROBOT_PYTHON at it" >&2
fi
exit 1
