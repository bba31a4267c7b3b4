"""Two ``graspose serve`` processes sharing one real redis-server.

Skipped (with a message) only when redis-server is not installed.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from graspose.app.access import SHARED
from graspose.app.memory import memory_key
from graspose.wire_json import parse_pose_request
from support import refsim
from support.neighbours import body_for, check_hit, neighbour_grasps, pose_tolerance
from support.ports import free_port
from support.redis_server import RedisServer, redis_available
from support.service_fixtures import HAND, SQUARE, WEDGE, pose_request

pytestmark = [
    pytest.mark.anyio,
    pytest.mark.serial,  # short timeouts and wall-clock bounds: run alone
    pytest.mark.skipif(not redis_available(), reason="redis-server is not installed"),
]
ROOT = Path(__file__).resolve().parents[2]
# Timeouts short enough that a dead Redis costs little, long enough that a 2-core CI box
# running two replicas, their solver workers and the tests does not time out a live one
# (at 50 ms a lock call timed out under load and a replica solved without the lock).
SERVER_ENV = {
    # a stopped Redis refuses at once; the timeouts only bound a loaded host's calls (at 250 ms
    # two of a burst of 12 concurrent requests' Redis calls timed out on a host at load 3.8)
    "GRASPOSE_REDIS_SOCKET_TIMEOUT_MS": "1000",
    "GRASPOSE_REDIS_CONNECT_TIMEOUT_MS": "1000",
    "GRASPOSE_BREAKER_FAILURES": "2",
    "GRASPOSE_BREAKER_COOLDOWN_S": "0.3",
    "GRASPOSE_LOG_LEVEL": "warning",
    # every memory answer comes through Redis (what these tests are about), none kept in process
    "GRASPOSE_MEMORY_LOCAL_ANSWERS": "0",
}


class Replica:
    """One ``python -m graspose.serve_cli serve`` subprocess."""

    def __init__(self, redis_url: str, log: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, **SERVER_ENV}
        self._log = log.open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "graspose.serve_cli", "serve", "--port", str(self.port),
             "--redis-url", redis_url],
            env=env, cwd=ROOT, stdout=self._log, stderr=subprocess.STDOUT,
        )  # fmt: skip

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}")
            try:
                if httpx.get(self.url + "/readyz", timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("server did not become ready")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._log.close()


@pytest.fixture(scope="module")
def cluster(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[RedisServer, Replica, Replica]]:
    logs = tmp_path_factory.mktemp("replicas")
    redis = RedisServer().start()
    a = Replica(redis.url, logs / "a.log")
    b = Replica(redis.url, logs / "b.log")
    try:
        a.wait_ready()
        b.wait_ready()
        yield redis, a, b
    finally:
        a.stop()
        b.stop()
        redis.close()


async def post(c: httpx.AsyncClient, replica: Replica, body: dict[str, Any]) -> dict[str, Any]:
    r = await c.post(replica.url + "/v1/poses", json=body, timeout=30.0)
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


async def stats(c: httpx.AsyncClient, replica: Replica) -> dict[str, Any]:
    out: dict[str, Any] = (await c.get(replica.url + "/v1/memory/stats")).json()
    return out


async def solver_calls(c: httpx.AsyncClient, *replicas: Replica) -> int:
    return sum([(await stats(c, r))["solver_calls"] for r in replicas])


async def redis_errors(c: httpx.AsyncClient, *replicas: Replica) -> float:
    """Failed Redis operations so far (a lock call that failed solves without the lock)."""
    total = 0.0
    for r in replicas:
        for line in (await c.get(r.url + "/metrics")).text.splitlines():
            if line.startswith("graspose_redis_errors_total{"):
                total += float(line.rsplit(" ", 1)[1])
    return total


async def test_solved_by_one_is_a_hit_on_the_other(cluster: Any) -> None:
    _redis, a, b = cluster
    body = pose_request(SQUARE, (0.001, 0.051, 0.25))
    async with httpx.AsyncClient() as c:
        before = await solver_calls(c, a, b)
        first = await post(c, a, body)
        second = await post(c, b, body)
        assert (first["source"], second["source"]) == ("solver", "memory")
        assert [x["pose"] for x in second["candidates"]] == [x["pose"] for x in first["candidates"]]
        assert await solver_calls(c, a, b) == before + 1
        metrics = (await c.get(b.url + "/metrics")).text
        assert 'graspose_memory_lookups_total{result="hit"}' in metrics


async def test_an_empty_answer_found_by_one_is_a_hit_on_the_other(cluster: Any) -> None:
    _redis, a, b = cluster
    body = pose_request(WEDGE, (0.002, 0.052, -0.1))
    body["torque_flags"] = [[not f for f in row] for row in body["torque_flags"]]
    async with httpx.AsyncClient() as c:
        before = await solver_calls(c, a, b)
        first = await post(c, a, body)
        second = await post(c, b, body)
        assert first["candidates"] == second["candidates"] == []
        assert (first["source"], second["source"]) == ("solver", "memory")
        assert first["complete"] and second["complete"]
        assert await solver_calls(c, a, b) == before + 1


async def test_concurrent_identical_requests_across_replicas_solve_once(cluster: Any) -> None:
    _redis, a, b = cluster
    body = pose_request(WEDGE, (-0.002, 0.05, 0.15))
    async with httpx.AsyncClient(limits=httpx.Limits(max_connections=32)) as c:
        before = await solver_calls(c, a, b)
        errors_before = await redis_errors(c, a, b)
        answers = await asyncio.gather(*(post(c, (a, b)[i % 2], body) for i in range(12)))
        errors = await redis_errors(c, a, b) - errors_before
        assert await solver_calls(c, a, b) == before + 1, f"{errors:g} Redis operations failed"
        assert len({json.dumps([x["pose"] for x in r["candidates"]]) for r in answers}) == 1
        joined = [await stats(c, r) for r in (a, b)]
        assert sum(s["singleflight_joined_local"] + s["singleflight_joined_remote"] for s in joined)


async def test_corrupt_entry_is_ignored_and_rewritten(cluster: Any) -> None:
    redis, a, b = cluster
    body = pose_request(SQUARE, (0.003, 0.049, -0.1))
    key = memory_key(parse_pose_request(body), SHARED)
    # a foreign writer, a truncated value: never trusted
    redis.command("SET", key.key, '{"schema": "graspose.pose-memory", "v": 1, "ctx": "x"')
    async with httpx.AsyncClient() as c:
        before = await stats(c, a)
        r = await post(c, a, body)
        assert r["source"] == "solver"
        after = await stats(c, a)
        assert after["corrupt"] > before["corrupt"]
        assert after["solver_calls"] == before["solver_calls"] + 1
        stored = redis.command("GET", key.key)
        assert b'"schema":"graspose.pose-memory"' in stored and key.context.encode() in stored
        assert (await post(c, b, body))["source"] == "memory"


async def test_registry_is_shared(cluster: Any) -> None:
    _redis, a, b = cluster
    async with httpx.AsyncClient() as c:
        r = await c.put(a.url + "/v1/hands/shared-hand", json=HAND)
        assert r.status_code == 200
        got = await c.get(b.url + "/v1/hands/shared-hand")
        assert got.status_code == 200 and got.json()["fingerprint"] == r.json()["fingerprint"]


async def test_a_reading_solved_by_one_replica_is_a_hit_on_the_other(cluster: Any) -> None:
    """Re-grasps a little off: each reading is solved through replica a (never answered from
    the stored grasp's entry), then answered from memory by replica b, as a fresh solve
    answers it."""
    _redis, a, b = cluster
    cases = refsim.random_grasps(np.random.default_rng(20261220), 10)
    rng = np.random.default_rng(3)
    noise = 1e-6
    pairs = 0
    async with httpx.AsyncClient(timeout=30.0) as c:
        for case in cases:
            tol = pose_tolerance(case.request, noise)
            for closing in ("sequential", "simultaneous"):
                q0, f0 = case.grasp.joint_angles, case.grasp.torque_flags
                await post(c, a, body_for(case.request, q0, f0, "memory", closing, noise))
                for npose, ng in neighbour_grasps(rng, case, 0.0001, 2):
                    pairs += 1
                    q, f = ng.joint_angles, ng.torque_flags
                    body = body_for(case.request, q, f, "memory", closing, noise)
                    assert (await post(c, a, body))["source"] == "solver"
                    hit = await post(c, b, body)
                    assert hit["source"] == "memory"
                    exact = await post(c, b, body_for(case.request, q, f, "exact", closing, noise))
                    check_hit(case.obj, hit["candidates"], exact["candidates"], npose, tol)
    assert pairs >= 30, pairs


async def test_redis_down_then_back(cluster: Any) -> None:
    """Kill Redis mid-run: every request still succeeds (solver); hits resume once it is back."""
    redis, a, b = cluster
    placements = [(0.001 * i, 0.05 + 0.0005 * i, 0.2 + 0.05 * i) for i in range(4)]
    bodies = [pose_request(SQUARE, p) for p in placements]
    async with httpx.AsyncClient() as c:
        assert (
            await c.put(a.url + "/v1/objects/seen", json={"vertices": SQUARE["vertices"]})
        ).status_code == 200
        assert (await c.get(a.url + "/v1/objects/seen")).status_code == 200
        for body in bodies[:2]:
            await post(c, a, body)
        redis.stop()
        t0 = time.perf_counter()
        for body in bodies:
            for replica in (a, b):
                r = await post(c, replica, body)
                assert r["source"] == "solver"
        assert time.perf_counter() - t0 < 30
        # Still ready (every request is answered), and the detail says Redis is gone.
        ready = await c.get(a.url + "/readyz")
        assert ready.status_code == 200 and ready.json()["detail"]["store_reachable"] is False
        # registry: a resource this replica has seen is served from its cache, others are 503
        assert (await c.get(a.url + "/v1/objects/seen")).status_code == 200
        p = await c.get(a.url + "/v1/objects/never-seen")
        assert p.status_code == 503 and p.headers["content-type"].startswith("application/problem")
        metrics = (await c.get(a.url + "/metrics")).text
        assert "graspose_redis_errors_total" in metrics

        redis.start()  # same port, empty
        deadline = time.monotonic() + 10
        while (await c.get(a.url + "/readyz")).status_code != 200:
            assert time.monotonic() < deadline, "replica did not recover"
            await asyncio.sleep(0.1)
        await asyncio.sleep(0.4)  # let b's breaker half-open too
        first = await post(c, a, bodies[0])
        assert first["source"] == "solver"  # Redis came back empty
        for _ in range(20):
            if (await post(c, b, bodies[0]))["source"] == "memory":
                break
            await asyncio.sleep(0.1)
        else:
            pytest.fail("hits did not resume after Redis came back")
