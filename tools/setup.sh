#!/usr/bin/env bash
# One-step set-up: a virtual environment in .venv with the package (editable) and its test tools.
# Idempotent: a second run only checks that everything is installed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(cat setup.py | sha1sum | cut -c1-12)
if [ ! -f "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip setuptools wheel
  .venv/bin/python -m pip install -q -e '.[test]'
  touch "$stamp"
fi
# Compile the integration kernels now (~30 s once per installed version and machine), so that the
# first simulate or node start loads them from the cache instead of compiling.
.venv/bin/python -m spherical_joint_sim warmup
