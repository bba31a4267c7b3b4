"""The pose memory on a real three-master Redis Cluster (``RedisStore(cluster=True)``).

Store round trips, then the service (two apps sharing the cluster) with one master killed
mid-run and brought back.  Skipped only when redis-server / redis-cli are not installed.
"""

from __future__ import annotations

import asyncio
import copy
import json
import shutil
import time
from collections.abc import AsyncIterator, Iterator
from contextlib import AsyncExitStack
from typing import Any

import httpx
import pytest
from pydantic import SecretStr
from redis.crc import key_slot
from test_memory_store import CTX, ENTRY, NS, _round_trip, keys_for

from graspose.app.access import SHARED
from graspose.app.memory import memory_key
from graspose.app.settings import Settings
from graspose.app.stores import make_store
from graspose.rest import create_app
from graspose.wire_json import parse_pose_request
from memory_store import CircuitBreaker, RedisStore, StoreUnavailableError, exact_key
from memory_store.codec import entry_to_json
from memory_store.keys import namespace_prefix
from support.redis_cluster import RedisClusterServers
from support.service_fixtures import HAND, SQUARE, pose_request

pytestmark = [
    pytest.mark.anyio,
    pytest.mark.serial,  # short timeouts and wall-clock bounds: run alone
    pytest.mark.skipif(
        shutil.which("redis-server") is None or shutil.which("redis-cli") is None,
        reason="redis-server / redis-cli are not installed (apt-get install redis-server)",
    ),
]


def keys_of(namespace: str, q: float, n: int) -> list[str]:
    """``n`` distinct memory keys of one namespace (exact readings 1 rad apart)."""
    return [exact_key(namespace, CTX, None, [[q + i]]) for i in range(n)]


@pytest.fixture(scope="session")
def redis_cluster() -> Iterator[RedisClusterServers]:
    """One three-master cluster for the session; tests use their own namespaces."""
    with RedisClusterServers() as cluster:
        yield cluster


@pytest.fixture()
def fresh_cluster() -> Iterator[RedisClusterServers]:
    """A cluster of this test alone (it kills and restarts a master)."""
    with RedisClusterServers() as cluster:
        yield cluster


def cluster_store(cluster: RedisClusterServers, timeout_s: float = 1.0, **kw: Any) -> RedisStore:
    """A cluster store; the timeouts leave room for a loaded 2-core CI machine."""
    kw.setdefault("breaker", CircuitBreaker(failure_threshold=2, cooldown_s=0.3))
    return RedisStore(
        cluster.url, cluster=True, socket_timeout_s=timeout_s, connect_timeout_s=timeout_s, **kw
    )


def master_of(cluster: RedisClusterServers, namespace: str) -> int:
    return cluster.node_of_slot(key_slot(namespace_prefix(namespace).encode()))


def namespaces_on_every_master(cluster: RedisClusterServers, per_master: int) -> list[str]:
    """Namespaces (some with a cell prefix) until every master owns ``per_master`` of them."""
    out: dict[int, list[str]] = {i: [] for i in range(len(cluster.ports))}
    i = 0
    while any(len(v) < per_master for v in out.values()):
        ns = f"{i:064x}" if i % 2 else f"cellA.{i:064x}"
        m = master_of(cluster, ns)
        if len(out[m]) < per_master:
            out[m].append(ns)
        i += 1
    return [ns for v in out.values() for ns in v]


# ---------------------------------------------------------------- store level


async def test_cluster_round_trip(redis_cluster: RedisClusterServers) -> None:
    store = cluster_store(redis_cluster)
    try:
        await store.clear_namespace(NS)
        await store.clear_namespace("b" * 64)
        await _round_trip(store)  # entries, context check, locks, registry, clear, stats
        keys = keys_for([[0.7, 0.1]])
        await store.put_entry(NS, keys, ENTRY)
        for k in keys:
            assert 0 < await store.client.pttl(k) <= store.ttl_ms
    finally:
        await store.close()


async def test_cluster_corrupt_values_are_counted_not_returned(
    redis_cluster: RedisClusterServers,
) -> None:
    store = cluster_store(redis_cluster)
    try:
        keys = keys_for([[0.9, 0.25]])
        await store.put_entry(NS, keys, ENTRY)
        await store.client.set(keys[0], b"\x80\x04garbage")
        await store.client.set(keys[1], json.dumps({**entry_to_json(ENTRY), "v": 0}))
        found = await store.get_entries(NS, keys, CTX)
        assert found.corrupt == 2 and [level for level, _ in found.entries] == [2]
        await store.client.set("gp:reg:hand:bad-on-cluster", b"{not json")
        assert await store.get_resource("hand", "bad-on-cluster") is None
        assert store.corrupt_resources == 1
    finally:
        await store.close()


async def test_cluster_locks_are_single_flight_across_clients(
    redis_cluster: RedisClusterServers,
) -> None:
    a, b = cluster_store(redis_cluster), cluster_store(redis_cluster)
    try:
        for ns in namespaces_on_every_master(redis_cluster, 1):
            key = keys_of(ns, 0.3, 1)[0]
            tokens = await asyncio.gather(
                *(s.acquire_lock(ns, key, 5000) for s in (a, b, a, b, a, b))
            )
            winners = [t for t in tokens if t is not None]
            assert len(winners) == 1, (ns, tokens)
            await b.release_lock(ns, key, "not-the-token")  # compare-and-delete: kept
            assert await a.lock_held(ns, key)
            await b.release_lock(ns, key, winners[0])  # any client holding the token
            assert not await a.lock_held(ns, key)
    finally:
        await a.close()
        await b.close()


async def test_cluster_clear_namespace_and_stats_span_masters(
    redis_cluster: RedisClusterServers,
) -> None:
    store = cluster_store(redis_cluster)
    try:
        namespaces = namespaces_on_every_master(redis_cluster, 4)
        for ns in namespaces:
            await store.clear_namespace(ns)
            await store.put_entry(ns, keys_of(ns, 0.2, 2), ENTRY)
            await store.acquire_lock(ns, keys_of(ns, 0.2, 1)[0], 10_000)
        stats = await store.stats()
        assert stats["cluster"] and stats["reachable"] and stats["primaries"] == 3
        per_node = {n["node"]: n["keys"] for n in stats["nodes"]}
        assert all(n > 0 for n in per_node.values())  # every master holds some of them
        assert stats["keys"] == sum(per_node.values())
        assert stats["used_memory"] == sum(n["used_memory"] for n in stats["nodes"])
        # A namespace clear drops its own keys (2 entries + 1 lock) and nobody else's.
        victims, kept = namespaces[::2], namespaces[1::2]
        for ns in victims:
            assert await store.clear_namespace(ns) == 3
        for ns in victims:
            assert await store.clear_namespace(ns) == 0
            keys = keys_of(ns, 0.2, 2)
            assert (await store.get_entries(ns, keys, CTX)).entries == []
        for ns in kept:
            keys = keys_of(ns, 0.2, 2)
            assert len((await store.get_entries(ns, keys, CTX)).entries) == 2
    finally:
        await store.close()


async def test_cluster_with_password() -> None:
    with RedisClusterServers(password="cl-pass-7f3a") as cluster:
        settings = Settings(
            redis_url=cluster.url,
            redis_cluster=True,
            redis_password=SecretStr("cl-pass-7f3a"),
        )
        store = make_store(settings)
        assert isinstance(store, RedisStore) and store.cluster
        try:
            await _round_trip(store)
            assert "cl-pass-7f3a" not in json.dumps(await store.stats())
        finally:
            await store.close()
        wrong = make_store(settings.model_copy(update={"redis_password": SecretStr("nope")}))
        try:
            assert not await wrong.ping()
            with pytest.raises(StoreUnavailableError) as err:
                await wrong.get_entries(NS, keys_for([[0.1, 0.1]]), CTX)
            assert "nope" not in str(err.value) and "cl-pass" not in str(err.value)
        finally:
            await wrong.close()


async def test_cluster_one_master_down_fails_fast_only_for_its_slots(
    fresh_cluster: RedisClusterServers,
) -> None:
    store = cluster_store(fresh_cluster, timeout_s=0.1)
    try:
        namespaces = namespaces_on_every_master(fresh_cluster, 3)
        keys = {ns: keys_of(ns, 0.4, 2) for ns in namespaces}
        for ns in namespaces:
            await store.put_entry(ns, keys[ns], ENTRY)
        dead = master_of(fresh_cluster, namespaces[0])
        fresh_cluster.stop_node(dead)
        down = [ns for ns in namespaces if master_of(fresh_cluster, ns) == dead]
        up = [ns for ns in namespaces if ns not in down]
        for _round in range(3):
            for ns in namespaces:
                t0 = time.perf_counter()
                if ns in down:
                    with pytest.raises(StoreUnavailableError):
                        await store.get_entries(ns, keys[ns], CTX)
                else:
                    assert len((await store.get_entries(ns, keys[ns], CTX)).entries) == 2
                assert time.perf_counter() - t0 < 0.5
        # Its breaker is open: no network at all for its slots; the others stay closed.  (Fail
        # it again first: on a slow host the rounds above can outlast the 0.3 s cool-down.)
        for _ in range(2):
            with pytest.raises(StoreUnavailableError):
                await store.get_entries(down[0], keys[down[0]], CTX)
        t0 = time.perf_counter()
        with pytest.raises(StoreUnavailableError, match="circuit open"):
            await store.get_entries(down[0], keys[down[0]], CTX)
        assert time.perf_counter() - t0 < 0.1  # a connect timeout is 0.05 s: none was tried
        dead_name = f"127.0.0.1:{fresh_cluster.ports[dead]}"
        assert store.node_breakers[dead_name].state == "open"
        assert all(b.state == "closed" for n, b in store.node_breakers.items() if n != dead_name)
        stats = await store.stats()
        assert not stats["reachable"] and stats["primaries_reachable"] == 2
        assert not await store.ping()  # the whole memory is not there
        # Writes and clears of healthy namespaces still work.
        await store.put_entry(up[0], keys[up[0]], ENTRY)
        assert await store.clear_namespace(up[1]) == 2

        fresh_cluster.start_node(dead)  # comes back empty (no persistence)
        fresh_cluster.wait_ok()
        await asyncio.sleep(0.35)  # the breaker's cool-down: the next call is the probe
        await store.put_entry(down[0], keys[down[0]], ENTRY)
        assert store.node_breakers[dead_name].state == "closed"
        assert len((await store.get_entries(down[0], keys[down[0]], CTX)).entries) == 2
        assert await store.ping()
    finally:
        await store.close()


# -------------------------------------------------------------- service level


def hand_variant(i: int) -> dict[str, Any]:
    """:data:`HAND` with renamed fingers: the same geometry, another namespace."""
    hand = copy.deepcopy(HAND)
    hand["fingers"][0]["name"] = f"left-{i}"
    return hand


def variant_request(i: int, pose: tuple[float, float, float]) -> dict[str, Any]:
    return {**pose_request(SQUARE, pose), "hand": hand_variant(i)}


def request_master(cluster: RedisClusterServers, body: dict[str, Any]) -> int:
    key = memory_key(parse_pose_request(body), SHARED)
    return cluster.node_of_slot(key_slot(key.key.encode()))


@pytest.fixture()
async def two_apps(
    fresh_cluster: RedisClusterServers,
) -> AsyncIterator[tuple[RedisClusterServers, httpx.AsyncClient, httpx.AsyncClient]]:
    settings = Settings(
        redis_url=fresh_cluster.url,
        redis_cluster=True,
        workers=1,
        # a killed master refuses at once: the timeouts only bound a slow host's calls (at
        # 50 ms a write on a 3x slow CI host timed out and the other app missed the entry)
        redis_socket_timeout_ms=500,
        redis_connect_timeout_ms=500,
        breaker_failures=2,
        breaker_cooldown_s=0.3,
        ready_requires_store=True,  # /readyz reports the missing master
        memory_local_answers=0,  # every memory answer comes through the cluster
    )
    async with AsyncExitStack() as stack:
        clients = []
        for name in ("a", "b"):
            app = create_app(settings)
            await stack.enter_async_context(app.router.lifespan_context(app))
            transport = httpx.ASGITransport(app=app)
            client = httpx.AsyncClient(transport=transport, base_url=f"http://{name}")
            clients.append(await stack.enter_async_context(client))
        yield fresh_cluster, clients[0], clients[1]


async def post(c: httpx.AsyncClient, body: dict[str, Any]) -> dict[str, Any]:
    t0 = time.perf_counter()
    r = await c.post("/v1/poses", json=body, timeout=30.0)
    assert time.perf_counter() - t0 < 5.0, "a request hung"
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


def poses(answer: dict[str, Any]) -> list[Any]:
    return [c["pose"] for c in answer["candidates"]]


async def test_service_on_cluster_survives_a_master_down(two_apps: Any) -> None:
    cluster, a, b = two_apps
    placements = [(0.001, 0.05, 0.25), (-0.002, 0.052, -0.1)]
    by_master: dict[int, list[dict[str, Any]]] = {0: [], 1: [], 2: []}
    i = 0
    while any(len(v) < 2 for v in by_master.values()):
        body = variant_request(i, placements[i % 2])
        if len(by_master[request_master(cluster, body)]) < 2:
            by_master[request_master(cluster, body)].append(body)
        i += 1
    bodies = [body for v in by_master.values() for body in v]

    # Solved by one app, a hit on the other: the memory is shared through the cluster.
    truth = []
    for body in bodies:
        first, second = await post(a, body), await post(b, body)
        assert (first["source"], second["source"]) == ("solver", "memory")
        assert poses(second) == poses(first) and poses(first)
        truth.append(poses(first))
    assert (await a.get("/readyz")).status_code == 200

    dead = 1
    cluster.stop_node(dead)
    t0 = time.perf_counter()
    for _round in range(3):
        for body, want in zip(bodies, truth, strict=True):
            for app in (a, b):
                got = await post(app, body)
                assert poses(got) == want  # every answer is still right
                on_dead = request_master(cluster, body) == dead
                assert got["source"] == ("solver" if on_dead else "memory")
    elapsed = time.perf_counter() - t0
    assert elapsed < 20.0
    assert (await a.get("/readyz")).status_code == 503  # not every master answers
    store_stats = (await a.get("/v1/memory/stats")).json()["store"]
    assert store_stats["primaries_reachable"] == 2 and store_stats["primaries"] == 3
    # The dead master's breaker is open, and only its own: one gauge per master.  Its
    # cool-down is 0.3 s, so ask for the dead master's slot right before the scrape (the
    # probes of /readyz and the stats above may have let the cool-down run out).
    on_dead_master = next(body for body in bodies if request_master(cluster, body) == dead)
    assert (await post(a, on_dead_master))["source"] == "solver"
    scrape = (await a.get("/metrics")).text
    dead_node = f'graspose_redis_node_breaker_open{{node="127.0.0.1:{cluster.ports[dead]}"}} 1.0'
    assert dead_node in scrape, scrape
    for i in (0, 2):
        alive = f'graspose_redis_node_breaker_open{{node="127.0.0.1:{cluster.ports[i]}"}} 0.0'
        assert alive in scrape

    cluster.start_node(dead)  # same port and folder: rejoins, empty
    cluster.wait_ok()
    deadline = time.monotonic() + 10
    while (await a.get("/readyz")).status_code != 200 or (
        await b.get("/readyz")
    ).status_code != 200:
        assert time.monotonic() < deadline, "the apps did not recover"
        await asyncio.sleep(0.1)
    for body in by_master[dead]:
        want = truth[bodies.index(body)]
        first = await post(a, body)
        assert first["source"] == "solver" and poses(first) == want  # came back empty
        for _ in range(20):
            if (await post(b, body))["source"] == "memory":
                break
            await asyncio.sleep(0.1)
        else:
            pytest.fail("hits did not resume on the restarted master's slots")
