#!/usr/bin/env bash
# Creates the Python plant's virtual environment and installs its packages (requirements.txt).
#
#   bridges/python/setup.sh [VENV_DIR]      default: target/python-venv in the repository
#
# rlilc-plant-py finds the environment there (or where RLILC_PYTHON points). Needs python3
# (3.11 or newer: the plant reads TOML with tomllib) and pip's access to PyPI.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${1:-$repo/target/python-venv}"
python="${PYTHON:-python3}"
command -v "$python" >/dev/null || { echo "setup.sh: $python not found; install Python 3.11+" >&2; exit 2; }
"$python" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || { echo "setup.sh: the Python plant needs Python 3.11 or newer ($("$python" --version 2>&1))" >&2; exit 2; }
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"
echo "Python plant environment ready: $venv ($("$venv/bin/python" --version))"
