#!/usr/bin/env bash
# The README's 3-D walkthrough (docs/parts.md), as one script: tests/interfaces/test_parts_walkthrough.py
# runs it, so the README cannot rot. Every command between "# --- step" lines is in the README
# or docs/parts.md. Needs: bash scripts/setup.sh done. Port: PW_PORT (REST, default 8080).
set -euo pipefail
cd "$(dirname "$0")/.."
PORT="${PW_PORT:-8080}"
OUT="${PW_OUT:-/tmp/graspose-parts}"
mkdir -p "$OUT"
PIDS=()
trap 'kill "${PIDS[@]}" 2>/dev/null || true' EXIT

# --- step 1: start the service
.venv/bin/graspose serve --port "$PORT" &
PIDS+=($!)
for _ in $(seq 100); do curl -sf "localhost:$PORT/readyz" >/dev/null && break; sleep 0.2; done

# --- step 2: register the part from its STL file: the answer lists its stable faces
curl -s -X PUT "localhost:$PORT/v1/objects/wedge" -H 'content-type: model/stl' \
     --data-binary @examples/meshes/wedge.stl > "$OUT/wedge.faces.json"
.venv/bin/python -c 'import json, sys
for f in json.load(open(sys.argv[1]))["stable_faces"]:
    print("face", f["index"], "p =", round(f["probability"], 3), "top", round(f["top"] * 1000, 1), "mm")
' "$OUT/wedge.faces.json"

# --- step 3: a grasp of the wedge lying on its stable face 2 (x 0, y 45 mm, theta 0.2 rad)
.venv/bin/graspose simulate --hand examples/hands/thumb_finger.json \
    --object examples/meshes/wedge.stl --face 2 --pose 0.0 0.045 0.2 \
    --truth "$OUT/wedge.truth.json" > "$OUT/wedge.json"
.venv/bin/graspose solve "$OUT/wedge.json" --summary

# --- step 4: the same grasp by id, as a cell controller sends it (only joint data)
.venv/bin/python - "$OUT/wedge.json" > "$OUT/by_id.json" <<'PY'
import json, sys
grasp = json.load(open(sys.argv[1]))
print(json.dumps({"hand": grasp["hand"], "object_ids": ["wedge"],
                  "joint_angles": grasp["joint_angles"], "torque_flags": grasp["torque_flags"]}))
PY
curl -s -X POST "localhost:$PORT/v1/poses" -H 'content-type: application/json' \
     -d @"$OUT/by_id.json" > "$OUT/answer.json"
.venv/bin/python -c 'import json, sys
for c in json.load(open(sys.argv[1]))["candidates"]:
    print(c["object_id"], "face", c["face"], "p =", round(c["score"], 3),
          "position", [round(v, 4) for v in c["pose3d"]["position"]],
          "quaternion", [round(v, 4) for v in c["pose3d"]["quaternion"]])
' "$OUT/answer.json"
