"""HTTP memory hits per second and against ``GET /healthz``, the load generator on the other core.

One ``graspose serve --embedded`` (one uvicorn process, one solver worker) pinned to core 1,
and ``wrk`` (Debian's package: ``apt-get install wrk``) pinned to core 0, one thread,
keep-alive.  The request is the example pentagon grasp (``mode`` left to its default,
``memory``), sent inline and, with its hand and part registered first, by ``hand_id`` and
``object_ids``; each is answered once before the timed runs, so every timed request is a hit
of this replica's own answers: the figure is the service's HTTP hit path, not the solver.  For each
number of connections (``--connections``, default 1 and 8) it runs ``GET /healthz`` and the hit
for ``--seconds`` each, alternating, ``--rounds`` times, and prints requests/s and the p50/p99
latency that wrk reports.  Writes ``bench/results/http_hits.json``.

Run ``python bench/http_hits.py [--seconds 8] [--rounds 2] [--connections 1 8]``.  Needs two
cores; issue 13's targets: hits/s >= 1,500 and hit p50 <= 2x healthz p50.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from report import GENERATOR_CORE, SERVER_CORE, free_port, pinned_to, wait_ready

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples/requests/two_finger_two_link__pentagon.json"
LUA = """wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"
local f = io.open(os.getenv("GRASPOSE_BENCH_BODY"), "rb")
wrk.body = f:read("*a")
f:close()
"""
_UNIT = {"us": 1e-3, "ms": 1.0, "s": 1e3}


def _ms(text: str) -> float:
    m = re.fullmatch(r"([\d.]+)(us|ms|s)", text)
    if m is None:
        raise ValueError(f"not a wrk latency: {text!r}")
    return float(m.group(1)) * _UNIT[m.group(2)]


def wrk(url: str, connections: int, seconds: float, lua: Path | None, body: Path) -> dict[str, Any]:
    """One wrk run: requests/s, p50 and p99 (ms), and the count of non-2xx answers."""
    cmd = ["wrk", "-t1", f"-c{connections}", f"-d{seconds:g}s", "--latency"]
    if lua is not None:
        cmd += ["-s", str(lua)]
    env = {**os.environ, "GRASPOSE_BENCH_BODY": str(body)}
    out = subprocess.run(
        [*cmd, url], env=env, capture_output=True, text=True, check=True,
        preexec_fn=pinned_to(GENERATOR_CORE),
    ).stdout  # fmt: skip
    rate = re.search(r"Requests/sec:\s+([\d.]+)", out)
    p50 = re.search(r"^\s+50%\s+(\S+)", out, re.M)
    p99 = re.search(r"^\s+99%\s+(\S+)", out, re.M)
    if rate is None or p50 is None or p99 is None:
        raise RuntimeError(f"wrk printed no figures:\n{out}")
    bad = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    errors = re.search(r"Socket errors:.*", out)
    return {
        "req_per_s": float(rate.group(1)),
        "p50_ms": _ms(p50.group(1)),
        "p99_ms": _ms(p99.group(1)),
        "non_2xx": int(bad.group(1)) if bad else 0,
        "socket_errors": errors.group(0) if errors else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--connections", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/http_hits.json")
    args = ap.parse_args(argv)
    if shutil.which("wrk") is None:
        print("http_hits: wrk is not installed (apt-get install wrk)", file=sys.stderr)
        return 2
    if len(os.sched_getaffinity(0)) < 2:
        print("http_hits: needs two cores (server on core 1, wrk on core 0)", file=sys.stderr)
        return 2
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPOSE_")}
    server = subprocess.Popen(
        [sys.executable, "-m", "graspose.serve_cli", "serve", "--embedded", "--port", str(port),
         "--workers", "1", "--log-level", "warning"],
        env=env, cwd=ROOT, preexec_fn=pinned_to(SERVER_CORE),
    )  # fmt: skip
    runs: list[dict[str, Any]] = []
    try:
        wait_ready(url, server)
        with httpx.Client(base_url=url, timeout=60.0) as client:
            inline = json.loads(EXAMPLE.read_text())
            client.put("/v1/hands/bench-hand", json=inline["hand"]).raise_for_status()
            for part in inline["objects"]:
                client.put(f"/v1/objects/{part['id']}", json=part).raise_for_status()
            by_id = {k: v for k, v in inline.items() if k not in ("hand", "objects")}
            by_id |= {"hand_id": "bench-hand", "object_ids": [o["id"] for o in inline["objects"]]}
            bodies = {"inline": EXAMPLE.read_bytes(), "by_id": json.dumps(by_id).encode()}
            headers = {"content-type": "application/json"}
            for body in bodies.values():
                client.post("/v1/poses", content=body, headers=headers).raise_for_status()
                again = client.post("/v1/poses", content=body, headers=headers).json()
                if again.get("source") != "memory":
                    raise RuntimeError(f"the repeat was not a memory hit: {again.get('source')}")
        with tempfile.TemporaryDirectory() as tmp:
            lua = Path(tmp) / "post.lua"
            lua.write_text(LUA)
            files = {}
            for name, body in bodies.items():
                files[name] = Path(tmp) / f"{name}.json"
                files[name].write_bytes(body)
            for c in args.connections:
                for r in range(args.rounds):
                    health = wrk(url + "/healthz", c, args.seconds, None, files["inline"])
                    row: dict[str, Any] = {"connections": c, "round": r + 1, "healthz": health}
                    line = f"connections {c} round {r + 1}: healthz p50 {health['p50_ms']:.3f} ms"
                    for name, path in files.items():
                        hit = wrk(url + "/v1/poses", c, args.seconds, lua, path)
                        ratio = round(hit["p50_ms"] / health["p50_ms"], 2)
                        row["hit" if name == "inline" else f"hit_{name}"] = hit
                        row["hit_over_healthz_p50" + ("" if name == "inline" else f"_{name}")] = (
                            ratio
                        )
                        line += (
                            f"; {name} {hit['req_per_s']:,.0f} hits/s p50 {hit['p50_ms']:.3f} ms "
                            f"p99 {hit['p99_ms']:.3f} ms ({ratio}x, non-2xx {hit['non_2xx']})"
                        )
                    runs.append(row)
                    print(line)
    finally:
        server.terminate()
        server.wait(30)
    result = {
        "command": " ".join(["python bench/http_hits.py", *(argv or sys.argv[1:])]),
        "date": time.strftime("%Y-%m-%d"),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "loadavg": list(os.getloadavg()),
        "server_core": SERVER_CORE,
        "generator_core": GENERATOR_CORE,
        "runs": runs,
    }
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
