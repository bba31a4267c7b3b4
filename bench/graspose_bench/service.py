"""The service benchmark (``python bench/service.py`` / ``graspose bench service``).

Starts a real server (subprocess, one solver worker) and drives it over
loopback HTTP with httpx (keep-alive): cold (solver) and warm (memory) latency,
requests/s on hits with several connections, the hit rate of a realistic stream
(a few parts re-grasped many times at slightly different placements, with joint
noise: each a new reading, so a miss unless it repeats one exactly, docs/memory.md),
once with the embedded store and once with Redis (a redis-server the bench starts
on a free port).  The server time of a hit is measured in process: from the
replica's own answers, and from the store's entry re-solved (another replica).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import platform
import random
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from graspose.core.errors import GraspSimulationError
from graspose.core.model import Pose
from graspose.core.simulation.grasp import simulate_grasp
from graspose.wire_json import hand_from_dict, object_from_dict

HAND: dict[str, Any] = {
    "palm": {"start": [-0.05, 0.0], "end": [0.05, 0.0], "width": 0.02},
    "fingers": [
        {"name": "left", "base": [-0.05, 0.0], "base_angle": math.pi / 2, "flex": -1,
         "links": [{"length": 0.06, "width": 0.012}, {"length": 0.03, "width": 0.01}],
         "joint_limits": [[-0.5, 1.6], [0.0, 1.6]]},
        {"name": "right", "base": [0.05, 0.0], "base_angle": math.pi / 2, "flex": 1,
         "links": [{"length": 0.06, "width": 0.012}, {"length": 0.03, "width": 0.01}],
         "joint_limits": [[-0.5, 1.6], [0.0, 1.6]]},
    ],
}  # fmt: skip
PARTS: list[dict[str, Any]] = [
    {"id": "square", "vertices": [[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]]},
    {"id": "wedge", "vertices": [[-0.025, -0.015], [0.025, -0.015], [0.0, 0.025]]},
    {"id": "pentagon", "vertices": [
        [0.022 * math.cos(a), 0.022 * math.sin(a)]
        for a in (math.pi / 2 + 2 * math.pi * k / 5 for k in range(5))
    ]},
]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))]


def _summary_ms(values_s: list[float]) -> dict[str, float]:
    ms = [v * 1000.0 for v in values_s]
    return {
        "n": len(ms),
        "p50_ms": round(_pct(ms, 50), 3),
        "p99_ms": round(_pct(ms, 99), 3),
        "mean_ms": round(statistics.fmean(ms), 3) if ms else float("nan"),
    }


# ------------------------------------------------------------------ workload


def make_request(
    part: dict[str, Any], pose: tuple[float, float, float], rng: random.Random, noise: float
) -> dict[str, Any] | None:
    hand = hand_from_dict(HAND)
    try:
        g = simulate_grasp(hand, object_from_dict(part), Pose(*pose))
    except GraspSimulationError:
        return None
    limits = [f["joint_limits"] for f in HAND["fingers"]]
    angles = [
        [min(max(q + rng.gauss(0.0, noise), lim[j][0]), lim[j][1]) for j, q in enumerate(row)]
        for row, lim in zip(g.joint_angles, limits, strict=True)
    ]
    return {
        "hand": HAND,
        "objects": [part],
        "joint_angles": angles,
        "torque_flags": [list(r) for r in g.torque_flags],
        "options": {"joint_noise": noise, "deadline_ms": 2000, "mode": "memory"},
    }


def distinct_requests(n: int, seed: int) -> list[dict[str, Any]]:
    rng = random.Random(seed)
    out: list[dict[str, Any]] = []
    while len(out) < n:
        part = PARTS[len(out) % len(PARTS)]
        pose = (
            rng.uniform(-0.006, 0.006),
            rng.uniform(0.045, 0.065),
            rng.uniform(-math.pi, math.pi),
        )
        body = make_request(part, pose, rng, 0.0)
        if body is not None:
            out.append(body)
    return out


def realistic_stream(n: int, seed: int, noise: float = 0.0005) -> list[dict[str, Any]]:
    """A few parts, each fed at a few nominal placements, re-grasped with small scatter + noise."""
    rng = random.Random(seed)
    nominal = [
        (part, (rng.uniform(-0.004, 0.004), rng.uniform(0.048, 0.06), rng.uniform(-1.5, 1.5)))
        for part in PARTS
        for _ in range(2)
    ]
    out: list[dict[str, Any]] = []
    while len(out) < n:
        part, (x, y, t) = rng.choice(nominal)
        pose = (x + rng.gauss(0, 0.0002), y + rng.gauss(0, 0.0002), t + rng.gauss(0, 0.003))
        body = make_request(part, pose, rng, noise)
        if body is not None:
            out.append(body)
    return out


# -------------------------------------------------------------------- server


class Server:
    def __init__(self, redis_url: str | None) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        cmd = [sys.executable, "-m", "graspose.serve_cli", "serve", "--port", str(self.port),
               "--workers", "1", "--log-level", "warning"]  # fmt: skip
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPOSE_")}
        if redis_url:
            cmd += ["--redis-url", redis_url]
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/readyz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError("server did not start")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()


class Redis:
    def __init__(self) -> None:
        exe = shutil.which("redis-server")
        if exe is None:
            raise RuntimeError("redis-server is not installed")
        self.port = _free_port()
        self.dir = tempfile.mkdtemp(prefix="graspose-bench-redis-")
        self.proc = subprocess.Popen(
            [exe, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "no", "--dir", self.dir],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        self.url = f"redis://127.0.0.1:{self.port}/0"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(16).startswith(b"+PONG"):
                        return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait()
        shutil.rmtree(self.dir, ignore_errors=True)


# --------------------------------------------------------------------- runs


async def _timed_post(c: httpx.AsyncClient, body: dict[str, Any]) -> tuple[float, dict[str, Any]]:
    t0 = time.perf_counter()
    r = await c.post("/v1/poses", json=body)
    dt = time.perf_counter() - t0
    if r.status_code != 200:
        raise RuntimeError(f"{r.status_code}: {r.text[:300]}")
    out: dict[str, Any] = r.json()
    return dt, out


async def run_http(url: str, cfg: dict[str, Any]) -> dict[str, Any]:
    distinct = distinct_requests(cfg["distinct"], seed=1)
    stream = realistic_stream(cfg["stream"], seed=2)
    limits = httpx.Limits(max_keepalive_connections=64, max_connections=64)
    async with httpx.AsyncClient(base_url=url, timeout=30.0, limits=limits) as c:
        cold: list[float] = []
        cold_hits = 0
        for body in distinct:
            dt, out = await _timed_post(c, body)
            if out["source"] == "solver":
                cold.append(dt)
            else:  # a distinct placement fell in an earlier one's coarse bucket
                cold_hits += 1
        warm: list[float] = []
        warm_sources: dict[str, int] = {}
        for _ in range(cfg["warm_rounds"]):
            for body in distinct:
                dt, out = await _timed_post(c, body)
                warm_sources[out["source"]] = warm_sources.get(out["source"], 0) + 1
                warm.append(dt)
        hits = [b for b in distinct]
        # throughput on hits: several connections for a fixed time
        conc = cfg["connections"]
        done = 0
        lat: list[float] = []
        stop_at = time.perf_counter() + cfg["throughput_s"]

        async def worker(k: int) -> None:
            nonlocal done
            i = k
            while time.perf_counter() < stop_at:
                dt, _ = await _timed_post(c, hits[i % len(hits)])
                lat.append(dt)
                done += 1
                i += conc

        t0 = time.perf_counter()
        await asyncio.gather(*(worker(k) for k in range(conc)))
        elapsed = time.perf_counter() - t0
        # realistic stream
        sources: dict[str, int] = {}
        stream_lat: list[float] = []
        for body in stream:
            dt, out = await _timed_post(c, body)
            sources[out["source"]] = sources.get(out["source"], 0) + 1
            stream_lat.append(dt)
        server_stats = (await c.get("/v1/memory/stats")).json()
    return {
        "cold_solver": {**_summary_ms(cold), "coarse_hits_skipped": cold_hits},
        "warm_memory": {**_summary_ms(warm), "sources": warm_sources},
        "hits_throughput": {
            "connections": conc,
            "requests": done,
            "seconds": round(elapsed, 3),
            "req_per_s": round(done / elapsed, 1),
            **_summary_ms(lat),
        },
        "stream": {
            "requests": len(stream),
            "sources": sources,
            "hit_rate": round(sources.get("memory", 0) / len(stream), 4),
            **_summary_ms(stream_lat),
        },
        "server_counters": {
            k: server_stats[k] for k in ("hits", "misses", "stale", "corrupt", "solver_calls")
        },
    }


async def run_inprocess(redis_url: str | None, cfg: dict[str, Any]) -> dict[str, Any]:
    """Server time of a hit, ``PoseService.solve_request`` on a stored answer: from the
    replica's own answers (``hit_total``), and from the store's entry, looked up and re-solved,
    as another replica would (``store_hit_total``; ``store_lookup`` and ``resolve`` apart)."""
    from graspose.app.access import SHARED
    from graspose.app.metrics import Metrics
    from graspose.app.pool import SolverPool
    from graspose.app.service import PoseService
    from graspose.app.settings import Settings
    from graspose.app.stores import make_store

    settings = Settings(redis_url=redis_url)
    metrics = Metrics()
    pool = SolverPool(1)
    await pool.start()
    store = make_store(settings, metrics)
    service = PoseService(settings, store, pool, metrics)
    # another replica on the same store: it has kept no answers of its own
    other = PoseService(
        settings.model_copy(update={"memory_local_answers": 0}), store, pool, metrics
    )
    try:
        requests = [
            await service.parse_pose_request(b, SHARED)
            for b in distinct_requests(cfg["distinct"], 1)
        ]
        for req in requests:
            await service.solve_request(req, SHARED)
        total: list[float] = []
        store_total: list[float] = []
        lookup: list[float] = []
        resolve: list[float] = []
        from graspose.app.memory import basis_of_entry, memory_key

        # the replica's own answers, in a loop of their own (between re-solves the caches
        # would be cold, which is not what a stream of repeats sees)
        for _ in range(cfg["inproc_rounds"]):
            for req in requests:
                t0 = time.perf_counter()
                await service.solve_request(req, SHARED)
                total.append(time.perf_counter() - t0)
        for _ in range(cfg["inproc_rounds"]):
            for req in requests:
                t0 = time.perf_counter()
                await other.solve_request(req, SHARED)
                store_total.append(time.perf_counter() - t0)
                key = memory_key(req, SHARED)
                t1 = time.perf_counter()
                found = await store.get_entries(key.namespace, (key.key,), key.context)
                t2 = time.perf_counter()
                service.resolve_entry(req, basis_of_entry(found.entries[0][1]).triples())
                t3 = time.perf_counter()
                lookup.append(t2 - t1)
                resolve.append(t3 - t2)
        return {
            "hit_total": _summary_ms(total),
            "store_hit_total": _summary_ms(store_total),
            "store_lookup": _summary_ms(lookup),
            "resolve": _summary_ms(resolve),
        }
    finally:
        await pool.close()
        await store.close()


BENCH = Path(__file__).resolve().parents[1]


def run_pinned_hits(out_dir: Path) -> dict[str, Any]:
    """``bench/http_hits.py`` (wrk) and ``bench/grpc_hits.py``, each with its server on one core
    and its load generator on the other: their results, or why one was skipped."""
    runs: dict[str, tuple[Path, list[str]]] = {
        "http": (BENCH / "http_hits.py", ["--seconds", "6", "--rounds", "1"]),
        "grpc": (BENCH / "grpc_hits.py", ["--seconds", "6", "--concurrency", "1", "8"]),
    }
    if len(os.sched_getaffinity(0)) < 2:
        return {name: {"skipped": "needs two cores"} for name in runs}
    found: dict[str, Any] = {}
    for name, (script, flags) in runs.items():
        if name == "http" and shutil.which("wrk") is None:
            found[name] = {"skipped": "wrk is not installed (apt-get install wrk)"}
            continue
        out = out_dir / f"{name}_hits.json"
        print(f"[{name} hits, generator on the other core] ...", flush=True)
        subprocess.run([sys.executable, str(script), *flags, "--out", str(out)], check=True)
        found[name] = json.loads(out.read_text())
    return found


def _pinned_lines(hits: dict[str, Any]) -> list[str]:
    lines = [
        "",
        "Hits with the server on one core and the load generator on the other "
        "(`bench/http_hits.py` with wrk, `bench/grpc_hits.py`):",
        "",
    ]
    http, grpc = hits.get("http", {}), hits.get("grpc", {})
    for row in http.get("runs", []):
        line = (
            f"- HTTP, {row['connections']} connection(s): {row['hit']['req_per_s']:,.0f} hits/s, "
            f"hit p50 {row['hit']['p50_ms']:.3f} ms against `GET /healthz` "
            f"{row['healthz']['p50_ms']:.3f} ms ({row['hit_over_healthz_p50']}x)"
        )
        if "hit_by_id" in row:
            line += (
                f"; by `hand_id` / `object_ids` {row['hit_by_id']['req_per_s']:,.0f} hits/s, "
                f"p50 {row['hit_by_id']['p50_ms']:.3f} ms ({row['hit_over_healthz_p50_by_id']}x)"
            )
        lines.append(line)
    for row in grpc.get("levels", []):
        lines.append(
            f"- gRPC, {row['concurrency']} call(s) in flight: {row['calls_per_s']:,.0f} hits/s, "
            f"p50 {row['p50_ms']:.2f} ms"
        )
    for name, r in hits.items():
        if "skipped" in r:
            lines.append(f"- {name}: skipped, {r['skipped']}")
    return lines


def _fmt(row: dict[str, Any]) -> str:
    return f"{row['p50_ms']:.2f} / {row['p99_ms']:.2f}"


def to_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Service benchmark",
        "",
        f"Command: `{results['command']}`  ",
        f"Machine: {results['machine']['cpus']} cores, {results['machine']['platform']}, "
        f"Python {results['machine']['python']}; server: one uvicorn process, one solver worker.",
        "",
        "| store | cold (solver) p50/p99 ms | warm (memory) p50/p99 ms | hits req/s "
        "(conns) | hits p50/p99 ms under load | stream hit rate | server hit p50/p99 ms "
        "| another replica's hit p50/p99 ms (lookup, resolve p50) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results["stores"].items():
        h, ip = r["http"], r["inprocess"]
        lines.append(
            f"| {name} | {_fmt(h['cold_solver'])} | {_fmt(h['warm_memory'])} | "
            f"{h['hits_throughput']['req_per_s']:.0f} ({h['hits_throughput']['connections']}) | "
            f"{_fmt(h['hits_throughput'])} | {h['stream']['hit_rate'] * 100:.1f} % of "
            f"{h['stream']['requests']} | {_fmt(ip['hit_total'])} | "
            f"{_fmt(ip['store_hit_total'])} "
            f"({ip['store_lookup']['p50_ms']:.3f}, {ip['resolve']['p50_ms']:.3f}) |"
        )
    lines += _pinned_lines(results.get("pinned_hits", {}))
    lines += [
        "",
        "Targets (issue 13): server hit p50 <= 0.1 ms; HTTP hit p50 <= 2x GET /healthz on the "
        "same connection; >= 1,500 HTTP hits/s and >= 2,500 gRPC hits/s on one worker, the load "
        "generator on the other core.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a short run (smoke)")
    ap.add_argument("--out", default=None, help="results folder (default bench/results)")
    ap.add_argument("--no-redis", action="store_true", help="skip the Redis store")
    ap.add_argument(
        "--no-pinned",
        action="store_true",
        help="skip the hit rates with the load generator on the other core (wrk, gRPC)",
    )
    args = ap.parse_args(argv)
    cfg = (
        {"distinct": 6, "warm_rounds": 3, "connections": 4, "throughput_s": 2.0, "stream": 40,
         "inproc_rounds": 5}
        if args.quick
        else {"distinct": 30, "warm_rounds": 10, "connections": 8, "throughput_s": 8.0,
              "stream": 300, "inproc_rounds": 20}
    )  # fmt: skip
    out_dir = Path(args.out) if args.out else Path.cwd() / "bench" / "results"
    results: dict[str, Any] = {
        "command": "python bench/service.py" + (" --quick" if args.quick else ""),
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "config": cfg,
        "stores": {},
    }
    stores: list[str] = ["embedded"] + ([] if args.no_redis else ["redis"])
    for name in stores:
        redis = Redis() if name == "redis" else None
        try:
            url = redis.url if redis else None
            print(f"[{name}] in-process hit timing ...", flush=True)
            inproc = asyncio.run(run_inprocess(url, cfg))
            if redis is not None:
                subprocess.run(
                    ["redis-cli", "-p", str(redis.port), "FLUSHALL"],
                    check=False, stdout=subprocess.DEVNULL,
                )  # fmt: skip
            print(f"[{name}] HTTP runs ...", flush=True)
            server = Server(url)
            try:
                http = asyncio.run(run_http(server.url, cfg))
            finally:
                server.stop()
            results["stores"][name] = {"http": http, "inprocess": inproc}
            print(json.dumps(results["stores"][name], indent=1), flush=True)
        finally:
            if redis is not None:
                redis.stop()
    out_dir.mkdir(parents=True, exist_ok=True)
    if not args.quick and not args.no_pinned:
        results["pinned_hits"] = run_pinned_hits(out_dir)
    (out_dir / "service.json").write_text(json.dumps(results, indent=2) + "\n")
    (out_dir / "service.md").write_text(to_markdown(results))
    print(to_markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
