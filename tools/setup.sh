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
  echo "tools/setup.sh: installing the package and its test tools into .venv with pip (about a minute the first time; pip -q prints nothing meanwhile)"
  .venv/bin/python -m pip install -q --upgrade pip setuptools wheel
  # setuptools' "Editable installation" box warns that a folder named like the package in the working
  # directory may shadow it: that folder is the package itself here.
  PYTHONWARNINGS="ignore:Editable installation" .venv/bin/python -m pip install -q -e '.[test]'
  touch "$stamp"
fi
# Compile the integration kernels now (about a minute once per installed version and machine), so
# that the first simulate or node start loads them from the cache instead of compiling.
echo "tools/setup.sh: compiling the simulation kernels for this machine (about a minute once per version; then cached)"
.venv/bin/python -m spherical_joint_sim warmup
echo "tools/setup.sh: ready. Activate the venv for the commands of the README: source .venv/bin/activate"
