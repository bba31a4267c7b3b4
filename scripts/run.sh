#!/usr/bin/env bash
# Set up and start the service on the embedded (in-process) memory store.
# Serves on 127.0.0.1:8080 (GRASPOSE_HOST, GRASPOSE_PORT; arguments go to `graspose serve`, e.g.
# --host 0.0.0.0 to listen on every interface, which warns without API keys); docs/service.md.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/graspose serve "$@"
