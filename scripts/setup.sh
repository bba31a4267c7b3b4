#!/usr/bin/env bash
# Create .venv (Python 3.11+) and install graspose with its development tools, the benchmarks and the
# physics extra (MuJoCo, for the simultaneous-closing grasp simulator and its tests).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev,physics,bench]'
if [ -f clients/python/pyproject.toml ]; then
  .venv/bin/python -m pip install -q -e clients/python
fi
