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
# graspose (service/), its pose memory (memory_store/, a distribution of its own that graspose
# depends on) and the benchmarks (bench/), in one resolve
.venv/bin/python -m pip install -q -e ./memory_store -e '.[dev,physics]' -e ./bench
if [ -f clients/python/pyproject.toml ]; then
  .venv/bin/python -m pip install -q -e clients/python
fi
