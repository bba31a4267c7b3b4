#!/usr/bin/env bash
# Set up and start the service on the embedded (in-process) memory store.
# Environment: GRASPOSE_HOST (0.0.0.0), GRASPOSE_PORT (8000); see docs/service.md for the rest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/graspose serve --host "${GRASPOSE_HOST:-0.0.0.0}" --port "${GRASPOSE_PORT:-8000}" "$@"
