"""gRPC memory hits per second: one ``graspose serve --grpc-port``, the embedded store.

Run ``python bench/grpc_hits.py [--seconds 10] [--concurrency 1 8 32]``.  The server runs in
its own process (one solver worker); the load generator is one ``grpc.aio`` channel in this
process, keeping ``concurrency`` unary ``SolvePoses`` calls in flight for ``--seconds`` per
level.  The request is the example pentagon grasp, built into its protobuf message once (the
generator does not pay for JSON conversion) and answered from this replica's own recent
answers after one warm-up solve, so every timed call is a memory hit: the figure is the
service's gRPC hit path, not the solver.  Prints one line per level and writes
``bench/results/grpc_hits.json``.

On a machine with two cores or more the server (and its solver worker) runs pinned to core 1
and the generator to core 0, as issue 13's targets ask ("load generator on the other core");
``--shared`` lets both use every core, as in ``bench/service.py``. The generator's own CPU
share is reported.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import grpc
from graspose_client import convert
from graspose_client._gen import poses_pb2
from report import GENERATOR_CORE, SERVER_CORE, free_ports, pinned_to, wait_ready

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "requests" / "two_finger_two_link__pentagon.json"
DEFAULT_OUT = ROOT / "bench" / "results" / "grpc_hits.json"
METHOD = "/graspose.v1.PoseService/SolvePoses"


def start_server(pinned: bool = False) -> tuple[subprocess.Popen[bytes], int, int]:
    """The server, on core :data:`SERVER_CORE` alone when ``pinned``."""
    rest, rpc = free_ports(2)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPOSE_")}
    cmd = [sys.executable, "-m", "graspose.serve_cli", "serve", "--port", str(rest),
           "--grpc-port", str(rpc), "--workers", "1", "--log-level", "warning"]  # fmt: skip
    pin = pinned_to(SERVER_CORE) if pinned else None
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, preexec_fn=pin)
    try:
        wait_ready(f"http://127.0.0.1:{rest}", proc)
    except (RuntimeError, TimeoutError):
        proc.kill()
        raise
    return proc, rest, rpc


async def level(
    call: Any, request: poses_pb2.PoseRequest, concurrency: int, seconds: float
) -> dict[str, Any]:
    """Keep ``concurrency`` calls in flight for ``seconds``: calls/s, latency, sources."""
    latencies: list[float] = []
    sources: dict[str, int] = {}
    stop = time.perf_counter() + seconds

    async def worker() -> None:
        while time.perf_counter() < stop:
            t0 = time.perf_counter()
            reply = await call(request, timeout=10.0)
            latencies.append(time.perf_counter() - t0)
            sources[reply.source] = sources.get(reply.source, 0) + 1

    cpu0, t0 = time.process_time(), time.perf_counter()
    await asyncio.gather(*(worker() for _ in range(concurrency)))
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    latencies.sort()
    return {
        "concurrency": concurrency,
        "calls": len(latencies),
        "calls_per_s": len(latencies) / wall,
        "p50_ms": 1e3 * statistics.median(latencies),
        "p99_ms": 1e3 * latencies[int(0.99 * (len(latencies) - 1))],
        "sources": sources,
        "generator_cores": cpu / wall,
    }


async def measure(rpc_port: int, levels: list[int], seconds: float) -> list[dict[str, Any]]:
    body = json.loads(EXAMPLE.read_text())
    request = convert.pose_request_message(body)
    async with grpc.aio.insecure_channel(f"127.0.0.1:{rpc_port}") as channel:
        call = channel.unary_unary(
            METHOD,
            request_serializer=poses_pb2.PoseRequest.SerializeToString,
            response_deserializer=poses_pb2.PoseResponse.FromString,
        )
        first = await call(request, timeout=30.0)  # the one solve; later calls are hits
        again = await call(request, timeout=30.0)
        assert again.source == "memory", (first.source, again.source)
        await level(call, request, 4, 1.0)  # warm the channel and the server
        return [await level(call, request, c, seconds) for c in levels]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per level (default 10)")
    parser.add_argument(
        "--concurrency", type=int, nargs="+", default=[1, 8, 32], help="calls in flight"
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results file (JSON)")
    parser.add_argument(
        "--shared", action="store_true", help="server and generator share every core"
    )
    args = parser.parse_args()
    pinned = not args.shared and len(os.sched_getaffinity(0)) >= 2
    proc, _rest, rpc = start_server(pinned)
    if pinned:
        os.sched_setaffinity(0, {GENERATOR_CORE})
    try:
        rows = asyncio.run(measure(rpc, args.concurrency, args.seconds))
    finally:
        proc.terminate()
        proc.wait(15)
    for r in rows:
        print(
            f"concurrency {r['concurrency']:3d}: {r['calls_per_s']:7.0f} hits/s, p50 "
            f"{r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, sources {r['sources']}, "
            f"generator {r['generator_cores']:.2f} cores"
        )
    out = {
        "command": "python bench/grpc_hits.py " + " ".join(sys.argv[1:]),
        "date": time.strftime("%Y-%m-%d"),
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
        "loadavg": os.getloadavg(),
        "pinned": {"server_core": SERVER_CORE, "generator_core": GENERATOR_CORE}
        if pinned
        else None,
        "levels": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
