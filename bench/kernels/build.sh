#!/usr/bin/env bash
# Build the C prototype of the pose-from-three kernel (docs/kernels.md) with the machine's gcc,
# as setuptools' ext_modules would on install: bench/kernels/_kern_c<EXT_SUFFIX>.
# Needs gcc and the Python headers (Debian: gcc python3-dev).
set -euo pipefail
cd "$(dirname "$0")"
PY="${PYTHON:-../../.venv/bin/python}"
INC=$($PY -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
NPINC=$($PY -c 'import numpy; print(numpy.get_include())')
SUF=$($PY -c 'import sysconfig; print(sysconfig.get_config_var("EXT_SUFFIX"))')
gcc -O2 -std=c99 -D_GNU_SOURCE -fPIC -shared -Wall -I"$INC" -I"$NPINC" pose3_kernel.c -o "_kern_c$SUF" -lm
ls -l "_kern_c$SUF"
