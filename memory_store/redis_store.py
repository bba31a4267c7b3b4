"""The Redis store (``redis.asyncio``): shared by replicas and robots.

Every call is bounded (socket / connect timeouts, no client-side retries, an
overall asyncio timeout) and goes through a :class:`CircuitBreaker`, so a slow or
dead Redis costs at most a few timeouts before calls fail fast with
:class:`StoreUnavailableError`; the breaker's half-open probe lets the store
recover by itself once Redis is back.
"""

from __future__ import annotations

import asyncio
import secrets
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, TypeVar

import redis.asyncio as aioredis
from redis.asyncio.retry import Retry
from redis.backoff import NoBackoff
from redis.exceptions import RedisError

from memory_store.base import LookupResult, MemoryEntry, ResourceKind, StoreUnavailableError
from memory_store.breaker import CircuitBreaker
from memory_store.codec import decode_entry, decode_resource, encode_entry, encode_resource
from memory_store.keys import lock_key, namespace_pattern, resource_key

T = TypeVar("T")

#: Delete the lock only if it still holds our token (compare-and-delete).
_RELEASE_LUA = """
if redis.call('get', KEYS[1]) == ARGV[1] then
  return redis.call('del', KEYS[1])
end
return 0
"""

ErrorHook = Callable[[str], None]


class RedisStore:
    """The pose memory and registry in Redis.

    Parameters
    ----------
    url : str
        ``redis://host:port/db``.
    ttl_s : float
        TTL of every memory key.
    socket_timeout_s, connect_timeout_s : float
        Bounds of one command and of one connection attempt.
    breaker : CircuitBreaker
        Shared by every call of this store.
    on_error : callable, optional
        Called with the operation's name on each Redis failure (metrics).
    """

    kind = "redis"

    def __init__(
        self,
        url: str,
        *,
        ttl_s: float = 7 * 24 * 3600.0,
        registry_ttl_s: float | None = None,
        socket_timeout_s: float = 0.1,
        connect_timeout_s: float = 0.1,
        breaker: CircuitBreaker | None = None,
        on_error: ErrorHook | None = None,
        max_connections: int = 64,
        cluster: bool = False,
        password: str | None = None,
        ssl_ca_certs: str | None = None,
        ssl_certfile: str | None = None,
        ssl_keyfile: str | None = None,
    ) -> None:
        self.url = url
        self.ttl_ms = max(1, int(ttl_s * 1000))
        self.registry_ttl_ms = (
            None if registry_ttl_s is None else max(1, int(registry_ttl_s * 1000))
        )
        self.breaker = breaker or CircuitBreaker()
        self._on_error = on_error
        # Overall bound of one call: a command may need a connect and a round trip.
        self._call_timeout = connect_timeout_s + 2 * socket_timeout_s
        self._client: aioredis.Redis = aioredis.Redis.from_url(
            url,
            socket_timeout=socket_timeout_s,
            socket_connect_timeout=connect_timeout_s,
            retry=Retry(NoBackoff(), 0),
            retry_on_timeout=False,
            health_check_interval=0,
            max_connections=max_connections,
        )
        self._release = self._client.register_script(_RELEASE_LUA)
        self.errors = 0
        self.corrupt_resources = 0

    @property
    def client(self) -> aioredis.Redis:
        return self._client

    async def _call(self, op: str, fn: Callable[[], Awaitable[T]]) -> T:
        if not self.breaker.allow():
            raise StoreUnavailableError(f"redis circuit open ({op})")
        try:
            async with asyncio.timeout(self._call_timeout):
                result = await fn()
        except (RedisError, OSError, TimeoutError) as exc:
            self.breaker.failure()
            self.errors += 1
            if self._on_error is not None:
                self._on_error(op)
            raise StoreUnavailableError(f"redis {op} failed: {type(exc).__name__}: {exc}") from exc
        except BaseException:
            # Cancelled mid-call: the breaker must not keep a half-open probe forever.
            self.breaker.failure()
            raise
        self.breaker.success()
        return result

    # ------------------------------------------------------------------ memory

    async def get_entries(self, namespace: str, keys: Sequence[str], context: str) -> LookupResult:
        raws: list[bytes | str | None] = await self._call(
            "get", lambda: self._client.mget(list(keys))
        )
        out = LookupResult()
        for i, raw in enumerate(raws):
            if raw is None:
                continue
            entry = decode_entry(raw, context)
            if entry is None:
                out.corrupt += 1
            else:
                out.entries.append((i, entry))
        return out

    async def put_entry(self, namespace: str, keys: Sequence[str], entry: MemoryEntry) -> None:
        value = encode_entry(entry)

        async def run() -> None:
            pipe = self._client.pipeline(transaction=False)
            for key in keys:
                pipe.set(key, value, px=self.ttl_ms)
            await pipe.execute()

        await self._call("put", run)

    async def acquire_lock(self, namespace: str, key: str, ttl_ms: int) -> str | None:
        token = secrets.token_hex(16)
        ok = await self._call(
            "lock", lambda: self._client.set(lock_key(key), token, nx=True, px=max(1, ttl_ms))
        )
        return token if ok else None

    async def release_lock(self, namespace: str, key: str, token: str) -> None:
        lk = lock_key(key)
        await self._call("unlock", lambda: self._release(keys=[lk], args=[token]))

    async def lock_held(self, namespace: str, key: str) -> bool:
        n = await self._call("lock_held", lambda: self._client.exists(lock_key(key)))
        return bool(n)

    # ---------------------------------------------------------------- registry

    async def get_resource(self, kind: ResourceKind, resource_id: str) -> dict[str, Any] | None:
        raw = await self._call(
            "registry_get", lambda: self._client.get(resource_key(kind, resource_id))
        )
        if raw is None:
            return None
        data = decode_resource(raw, kind, resource_id)
        if data is None:
            self.corrupt_resources += 1
        return data

    async def put_resource(
        self, kind: ResourceKind, resource_id: str, data: dict[str, Any]
    ) -> None:
        value = encode_resource(kind, resource_id, data)
        await self._call(
            "registry_put",
            lambda: self._client.set(
                resource_key(kind, resource_id), value, px=self.registry_ttl_ms
            ),
        )

    async def delete_resource(self, kind: ResourceKind, resource_id: str) -> bool:
        n = await self._call(
            "registry_delete", lambda: self._client.delete(resource_key(kind, resource_id))
        )
        return bool(n)

    # ------------------------------------------------------------------ admin

    async def clear_namespace(self, namespace: str) -> int:
        pattern = namespace_pattern(namespace)
        removed = 0
        cursor: int = 0
        while True:
            cursor, batch = await self._call(
                "clear",
                lambda c=cursor: self._client.scan(cursor=c, match=pattern, count=500),  # type: ignore[misc]
            )
            if batch:
                removed += int(await self._call("clear", lambda b=batch: self._client.unlink(*b)))  # type: ignore[misc]
            if cursor == 0:
                return removed

    async def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "kind": self.kind,
            "breaker": self.breaker.state,
            "breaker_opened": self.breaker.opened_count,
            "errors": self.errors,
            "corrupt_resources": self.corrupt_resources,
            "ttl_s": self.ttl_ms / 1000.0,
        }
        try:
            t0 = time.perf_counter()
            keys = await self._call("stats", self._client.dbsize)
            info = await self._call("stats", lambda: self._client.info("memory"))
            out.update(
                reachable=True,
                keys=int(keys),
                used_memory=int(info.get("used_memory", 0)),
                rtt_ms=(time.perf_counter() - t0) * 500.0,
            )
        except StoreUnavailableError as exc:
            out.update(reachable=False, error=str(exc))
        return out

    async def ping(self) -> bool:
        try:
            return bool(await self._call("ping", self._client.ping))
        except StoreUnavailableError:
            return False

    async def close(self) -> None:
        await self._client.aclose()
