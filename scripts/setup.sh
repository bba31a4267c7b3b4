#!/usr/bin/env bash
# Create .venv (Python 3.11+) and install graspose with its development tools, the benchmarks and the
# physics extra (MuJoCo, for the simultaneous-closing grasp simulator and its tests).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
# graspose's solver kernels are C (service/graspose/core/kernels/_kernels.c, docs/kernels.md):
# building it needs a C compiler and the interpreter's headers. Install them with apt when they
# are missing and we are root; otherwise say what to install.
include=$("$PYTHON" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
if ! command -v gcc >/dev/null 2>&1 || [ ! -f "$include/Python.h" ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc python3-dev >/dev/null
  fi
  if ! command -v gcc >/dev/null 2>&1 || [ ! -f "$include/Python.h" ]; then
    echo "graspose builds C kernels: install gcc and the Python headers (apt-get install gcc python3-dev)" >&2
    exit 1
  fi
fi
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
