#!/usr/bin/env bash
# Creates (or refreshes) the Python 3.12 venv at .venv with the ROS 2 Jazzy wheels and the
# MCAP readers that the tests use as independent peers. Idempotent: a venv whose requirements
# stamp matches is left alone.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
venv="$repo/.venv"
req="$repo/tests/python/requirements.txt"

find_python312() {
  for c in python3.12 "$HOME"/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12; do
    # pyenv shims exist even where that version is not selected: ask the interpreter itself.
    if "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' >/dev/null 2>&1; then
      command -v "$c"; return 0
    fi
  done
  return 1
}

if [ -x "$venv/bin/python" ] && cmp -s "$req" "$venv/.requirements.stamp"; then
  exit 0
fi
py=$(find_python312) || {
  echo "setup_python: Python 3.12 is needed for the ROS 2 Jazzy wheels; install it (pyenv install 3.12 or apt-get install python3.12)" >&2
  exit 1
}
echo "setup_python: creating $venv with $py" >&2
"$py" -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req"
cp "$req" "$venv/.requirements.stamp"
