"""The pose memory's stores: keys, values, breaker, embedded LRU and Redis round trips."""

from __future__ import annotations

import asyncio
import json
import math
import time

import pytest

from memory_store import (
    CircuitBreaker,
    EmbeddedStore,
    MemoryEntry,
    PoseMemory,
    RedisStore,
    StoredConfiguration,
    StoreUnavailableError,
    exact_key,
    fingerprint,
    lock_key,
)
from memory_store.base import ContactTriple
from memory_store.codec import decode_entry, encode_entry, entry_to_json
from memory_store.keys import canonical_json
from support.redis_server import RedisServer

pytestmark = [pytest.mark.anyio, pytest.mark.serial]  # wall-clock bounds: run alone

CTX = "c" * 64
NS = "a" * 64
TRIPLE: ContactTriple = (
    {"kind": "vertex_on_link", "vertex": 2, "finger": 0, "link": 1, "face": "inner"},
    {"kind": "link_point_on_edge", "finger": 1, "link": 1, "end": "distal", "edge": 3},
    {"kind": "vertex_on_palm", "vertex": 0, "face": "inner"},
)
ENTRY = MemoryEntry(
    context=CTX,
    verified=(StoredConfiguration("wedge", TRIPLE, (TRIPLE, (TRIPLE[1], TRIPLE[0], TRIPLE[2]))),),
    complete=True,
    created=1.0,
)
FLAGS = [[[True, False]], None, None]


def keys_for(angles: list[list[float]], n: int = 3) -> list[str]:
    """``n`` distinct memory keys: the exact keys of ``angles`` and of readings 1, 2, ... rad
    further on (a store's methods take any list of keys)."""
    return [exact_key(NS, CTX, FLAGS, [[q + i for q in row] for row in angles]) for i in range(n)]


# ------------------------------------------------------------------- keys / codec


def test_canonical_json_and_fingerprint_are_order_free() -> None:
    assert canonical_json({"b": 1, "a": [1.5, None]}) == b'{"a":[1.5,null],"b":1}'
    assert fingerprint({"b": 1, "a": 2}) == fingerprint({"a": 2, "b": 1})
    with pytest.raises(ValueError):
        canonical_json({"x": float("nan")})


def test_a_key_is_one_exact_reading_in_its_namespace_slot() -> None:
    angles = [[0.3101, 0.52]]
    key = exact_key(NS, CTX, FLAGS, angles)
    assert key.startswith(f"gp:{{{NS}}}:m:x:") and key == exact_key(NS, CTX, FLAGS, angles)
    assert lock_key(key) == key.replace(":m:x:", ":lock:x:")  # the same hash slot
    one_ulp = [[math.nextafter(0.3101, 1.0), 0.52]]
    others = [
        exact_key(NS, CTX, FLAGS, one_ulp),
        exact_key(NS, CTX, [[[True, True]], None, None], angles),
        exact_key(NS, "d" * 64, FLAGS, angles),
        exact_key("b" * 64, CTX, FLAGS, angles),
    ]
    assert len({key, *others}) == 5


def test_codec_round_trip_and_rejections() -> None:
    raw = encode_entry(ENTRY)
    assert decode_entry(raw, CTX) == ENTRY
    assert decode_entry(raw, "other") is None  # foreign context
    good = entry_to_json(ENTRY)
    bad_values: list[object] = [
        b"not json",
        b"NaN",
        b"[]",
        {**good, "v": 99},
        {**good, "schema": "pickle"},
        {**good, "complete": "yes"},
        {**good, "contacts": [{"kind": "x", "vertex": -1}]},
        {**good, "contacts": [{"kind": "x", "evil": 1}]},
        {**good, "contacts": [{"kind": "x", "vertex": True}]},
        {**good, "contacts": "many"},
        {**good, "verified": [{"object_id": "w", "contacts": [0], "triples": [[0, 1]]}]},
        {**good, "verified": [{"object_id": "w", "contacts": [0], "triples": [[0, 1, 99]]}]},
        {**good, "verified": [{"object_id": "w", "contacts": [0], "triples": [[0, 1, True]]}]},
        {**good, "verified": [{"object_id": "w", "contacts": [], "triples": [[0, 1, 2]]}]},
        {**good, "verified": [{"object_id": "w", "contacts": [0], "triples": []}]},
        {**good, "verified": [{"object_id": "", "contacts": [0], "triples": [[0, 1, 2]]}]},
        {**good, "verified": [{"object_id": "w", "contacts": [0], "triples": [[0, 1, 2]], "x": 1}]},
        {**good, "verified": [{"object_id": "w", "contacts": [0], "triples": [[0, 0, 0]] * 4001}]},
    ]
    for bad in bad_values:
        blob = bad if isinstance(bad, bytes) else json.dumps(bad).encode()
        assert decode_entry(blob, CTX) is None, bad


def state(b: CircuitBreaker) -> str:
    return b.state


def test_breaker_opens_then_half_opens_then_closes() -> None:
    now = [0.0]
    b = CircuitBreaker(failure_threshold=2, cooldown_s=1.0, clock=lambda: now[0])
    assert b.allow()
    b.failure()
    assert state(b) == "closed"
    b.failure()
    assert state(b) == "open" and not b.allow()
    now[0] = 1.5
    assert state(b) == "half_open"
    assert b.allow() and not b.allow()  # one probe at a time
    b.failure()
    assert state(b) == "open"
    now[0] = 3.0
    assert b.allow()
    b.success()
    assert state(b) == "closed" and b.allow()


# ------------------------------------------------------------------- both stores


async def _round_trip(store: PoseMemory) -> None:
    keys = keys_for([[0.31, 0.52]])
    assert (await store.get_entries(NS, keys, CTX)).entries == []
    await store.put_entry(NS, keys, ENTRY)
    found = await store.get_entries(NS, keys, CTX)
    assert [level for level, _ in found.entries] == [0, 1, 2]
    assert all(e == ENTRY for _, e in found.entries)
    assert found.corrupt == 0
    # A foreign context is never returned.
    assert (await store.get_entries(NS, keys, "x" * 64)).entries == []

    # single-flight lock: exclusive, released only by its token
    token = await store.acquire_lock(NS, keys[0], 5000)
    assert token
    assert await store.acquire_lock(NS, keys[0], 5000) is None
    assert await store.lock_held(NS, keys[0])
    await store.release_lock(NS, keys[0], "not-the-token")
    assert await store.lock_held(NS, keys[0])
    await store.release_lock(NS, keys[0], token)
    assert not await store.lock_held(NS, keys[0])

    # registry
    await store.put_resource("hand", "h1", {"palm": 1})
    assert await store.get_resource("hand", "h1") == {"palm": 1}
    assert await store.get_resource("object", "h1") is None
    assert await store.delete_resource("hand", "h1")
    assert not await store.delete_resource("hand", "h1")

    # namespace clear removes this hand's keys only
    other_ns = "b" * 64
    other = [exact_key(other_ns, CTX, None, [[0.1]])]
    await store.put_entry(other_ns, other, ENTRY)
    assert await store.clear_namespace(NS) == 3
    assert (await store.get_entries(NS, keys, CTX)).entries == []
    assert len((await store.get_entries(other_ns, other, CTX)).entries) == 1
    assert await store.ping()
    stats = await store.stats()
    assert stats["kind"] == store.kind and stats["reachable"]


async def test_embedded_round_trip() -> None:
    await _round_trip(EmbeddedStore(max_entries=100))


async def test_embedded_is_bounded_lru_with_ttl() -> None:
    now = [0.0]
    store = EmbeddedStore(max_entries=4, ttl_s=10.0, clock=lambda: now[0])
    a, b, c = (keys_for([[q, 0.0]], 1) for q in (0.1, 0.2, 0.3))
    for k in (a, b):
        await store.put_entry(NS, k, ENTRY)
    await store.get_entries(NS, a, CTX)  # a is now the most recent
    await store.put_entry(NS, c, ENTRY)
    await store.put_entry(NS, keys_for([[0.4, 0.0]], 1), ENTRY)
    await store.put_entry(NS, keys_for([[0.5, 0.0]], 1), ENTRY)
    assert (await store.get_entries(NS, b, CTX)).entries == []  # evicted (least recent)
    assert len((await store.get_entries(NS, a, CTX)).entries) == 1
    assert store.evictions == 1
    now[0] = 11.0
    assert (await store.get_entries(NS, a, CTX)).entries == []  # expired


async def test_redis_round_trip_and_ttl(redis_server: RedisServer) -> None:
    redis_server.command("FLUSHALL")
    store = RedisStore(redis_server.url, ttl_s=60.0)
    try:
        await _round_trip(store)
        keys = keys_for([[0.7, 0.1]])
        await store.put_entry(NS, keys, ENTRY)
        for k in keys:
            ttl = await store.client.pttl(k)
            assert 0 < ttl <= 60_000
        await store.acquire_lock(NS, keys[0], 3000)
        assert 0 < await store.client.pttl(lock_key(keys[0])) <= 3000
    finally:
        await store.close()


async def test_redis_corrupt_values_are_counted_not_returned(redis_server: RedisServer) -> None:
    redis_server.command("FLUSHALL")
    store = RedisStore(redis_server.url)
    try:
        keys = keys_for([[0.9, 0.2]])
        await store.put_entry(NS, keys, ENTRY)
        await store.client.set(keys[0], b"\x80\x04garbage")  # e.g. a pickle: never trusted
        await store.client.set(keys[1], json.dumps({**entry_to_json(ENTRY), "v": 0}))
        found = await store.get_entries(NS, keys, CTX)
        assert found.corrupt == 2
        assert [level for level, _ in found.entries] == [2]
        await store.client.set("gp:reg:hand:bad", b"{not json")
        assert await store.get_resource("hand", "bad") is None
        assert store.corrupt_resources == 1
    finally:
        await store.close()


async def test_redis_down_fails_fast_and_recovers(fresh_redis: RedisServer) -> None:
    store = RedisStore(
        fresh_redis.url,
        socket_timeout_s=0.25,  # a stopped server refuses at once; room for a slow host
        connect_timeout_s=0.25,
        breaker=CircuitBreaker(failure_threshold=2, cooldown_s=0.3),
    )
    try:
        keys = keys_for([[0.2, 0.2]])
        await store.put_entry(NS, keys, ENTRY)
        fresh_redis.stop()
        for _ in range(2):
            with pytest.raises(StoreUnavailableError):
                await store.get_entries(NS, keys, CTX)
        assert store.breaker.state == "open"
        t0 = time.perf_counter()
        with pytest.raises(StoreUnavailableError):
            await store.get_entries(NS, keys, CTX)
        assert time.perf_counter() - t0 < 0.01  # open: no network at all
        assert not await store.ping()
        fresh_redis.start()
        await asyncio.sleep(0.35)
        await store.put_entry(NS, keys, ENTRY)  # the half-open probe succeeds
        state: str = store.breaker.state
        assert state == "closed"
        assert len((await store.get_entries(NS, keys, CTX)).entries) == 3
    finally:
        await store.close()


async def test_redis_slow_is_bounded(fresh_redis: RedisServer) -> None:
    store = RedisStore(fresh_redis.url, socket_timeout_s=0.05, connect_timeout_s=0.05)
    try:
        assert await store.ping()
        assert fresh_redis.proc is not None
        fresh_redis.proc.send_signal(19)  # SIGSTOP: accepts nothing, answers nothing
        try:
            t0 = time.perf_counter()
            with pytest.raises(StoreUnavailableError):
                await store.get_entries(NS, keys_for([[0.1, 0.1]]), CTX)
            assert time.perf_counter() - t0 < 0.5
        finally:
            fresh_redis.proc.send_signal(18)  # SIGCONT
    finally:
        await store.close()


@pytest.mark.parametrize(
    "url",
    [
        "redis://:s3cret-pw@127.0.0.1:1/0",
        "redis://user:s3cret@pw@127.0.0.1:1/0",  # a password holding "@"
        "redis://127.0.0.1:1/0?password=s3cret-pw",  # redis-py's query form
    ],
)
async def test_store_never_shows_a_url_password(url: str) -> None:
    store = RedisStore(url, socket_timeout_s=0.05, connect_timeout_s=0.05)
    try:
        assert "s3cret" not in store.url
        with pytest.raises(StoreUnavailableError) as info:
            await store.get_entries(NS, ["gp:{" + NS + "}:m:0:x"], CTX)
        shown = str(info.value) + str(info.value.__cause__) + json.dumps(await store.stats())
        assert "s3cret" not in shown
    finally:
        await store.close()
