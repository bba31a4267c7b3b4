#!/usr/bin/env bash
# The quickstart of docs/quickstart.md, as one script (tests/interfaces/test_quickstart.py runs
# it, so the page cannot rot). Every command between "# --- step" lines is on the page.
# Needs: bash scripts/setup.sh done; redis-server for the last step (skipped without it).
# Ports: QS_PORT (REST, default 8080), QS_GRPC_PORT (50051), QS_REDIS_PORT (6390).
set -euo pipefail
cd "$(dirname "$0")/.."
PORT="${QS_PORT:-8080}"
GRPC_PORT="${QS_GRPC_PORT:-50051}"
REDIS_PORT="${QS_REDIS_PORT:-6390}"
OUT="${QS_OUT:-/tmp/graspose-quickstart}"
mkdir -p "$OUT"
PIDS=()
trap 'kill "${PIDS[@]}" 2>/dev/null || true' EXIT
wait_ready() { for _ in $(seq 100); do curl -sf "localhost:$1/readyz" >/dev/null && return; sleep 0.2; done; exit 1; }

# --- step 1: start the service (REST, and gRPC beside it)
.venv/bin/graspose serve --port "$PORT" --grpc-port "$GRPC_PORT" &
PIDS+=($!)
wait_ready "$PORT"

# --- step 2: register a hand and a part
curl -s -X PUT "localhost:$PORT/v1/hands/cell-hand" -H 'content-type: application/json' \
     -d @examples/hands/two_finger_two_link.json; echo
curl -s -X PUT "localhost:$PORT/v1/objects/pentagon" -H 'content-type: application/json' \
     -d @examples/objects/pentagon.json; echo

# --- step 3: a grasp (here simulated: the part at x 0, y 45 mm, theta 0.2 rad), sent with curl
.venv/bin/graspose simulate --hand examples/hands/two_finger_two_link.json \
    --object examples/objects/pentagon.json --pose 0.0 0.045 0.2 --truth "$OUT/truth.json" \
    > "$OUT/grasp.json"
.venv/bin/python - "$OUT/grasp.json" > "$OUT/by_id.json" <<'PY'
import json, sys
grasp = json.load(open(sys.argv[1]))
print(json.dumps({"hand_id": "cell-hand", "object_ids": ["pentagon"],
                  "joint_angles": grasp["joint_angles"], "torque_flags": grasp["torque_flags"],
                  "options": {"mode": "memory"}}))
PY
curl -s -X POST "localhost:$PORT/v1/poses" -H 'content-type: application/json' \
     -d @"$OUT/by_id.json" > "$OUT/answer.json"

# --- step 4: read the answer with the Python client, over REST and over gRPC
.venv/bin/python - "$OUT/by_id.json" "$PORT" "$GRPC_PORT" <<'PY'
import json, sys
from graspose_client import GrpcClient, RestClient, act_on, summary
body, port, grpc_port = json.load(open(sys.argv[1])), sys.argv[2], sys.argv[3]
with RestClient(f"http://127.0.0.1:{port}") as rest, GrpcClient(f"127.0.0.1:{grpc_port}") as rpc:
    answer = rest.poses(body)
    print(summary(answer))
    print("same over gRPC:", [c["pose"] for c in rpc.poses(body)["candidates"]]
          == [c["pose"] for c in answer["candidates"]])
    print("act on:", act_on(answer))
PY

# --- step 5: draw it (the request, its candidates and the true pose)
.venv/bin/graspose render "$OUT/grasp.json" --truth "$OUT/truth.json" --png "$OUT/grasp.png" \
    --out "$OUT/grasp.svg"

# --- step 6: a shared memory in Redis: the second identical grasp is a hit
if command -v redis-server >/dev/null; then
  redis-server --port "$REDIS_PORT" --save '' --appendonly no >/dev/null &
  PIDS+=($!)
  kill "${PIDS[0]}" && wait "${PIDS[0]}" || true
  .venv/bin/graspose serve --port "$PORT" --redis-url "redis://127.0.0.1:$REDIS_PORT/0" &
  PIDS+=($!)
  wait_ready "$PORT"
  .venv/bin/python - "$OUT/grasp.json" > "$OUT/memory.json" <<'PY'
import json, sys
body = json.load(open(sys.argv[1]))  # the inline hand and part: this store has no registry yet
print(json.dumps({**body, "options": {"mode": "memory"}}))
PY
  for _ in 1 2; do
    curl -s -X POST "localhost:$PORT/v1/poses" -H 'content-type: application/json' \
         -d @"$OUT/memory.json" \
      | .venv/bin/python -c 'import json, sys; print("source:", json.load(sys.stdin)["source"])'
  done
fi
