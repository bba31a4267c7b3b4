#!/usr/bin/env bash
# Set up and run the whole test suite: lint, types, tests.
# Installs redis-server and chromium with apt (one update) when they are missing and we are
# root (the tests start their own redis-server processes on free ports); scripts/setup.sh does
# the same for gcc and the Python headers, which build the C placement kernel.
set -euo pipefail
cd "$(dirname "$0")/.."
# redis-server: the tests start their own. chromium: test_docs_offline renders /docs offline.
missing=()
command -v redis-server >/dev/null 2>&1 || missing+=(redis-server)
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  elif ! command -v redis-server >/dev/null 2>&1; then
    echo "redis-server is missing: install it (apt-get install redis-server)" >&2
    exit 1
  else
    echo "chromium is missing (apt-get install chromium): the offline /docs test will skip" >&2
  fi
fi
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/python scripts/gen_openapi.py --check
.venv/bin/python scripts/gen_proto.py --check
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest -q "$@"  # the tests asked for, in one process
fi
# The suite on two processes (a test file stays on one, so its module fixtures are built
# once), then the tests marked serial, alone: those that bound wall-clock times or use short
# timeouts (another process solving next to them would make them flaky), and the
# schemathesis contract run, whose per-operation tests xdist would fold into one.
.venv/bin/python -m pytest -q -n 2 --dist loadfile --durations=15 -m "not serial"
.venv/bin/python -m pytest -q --durations=10 -m serial
