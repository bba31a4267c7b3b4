"""The Redis store (``redis.asyncio``): shared by replicas and robots.

One Redis (``redis://`` / ``rediss://``) or a Redis Cluster (``cluster=True``: the URL names
a seed node).  Every call is bounded (socket / connect timeouts, no client-side retries, an
overall asyncio timeout) and goes through a :class:`CircuitBreaker`, so a slow or dead Redis
costs at most a few timeouts before calls fail fast with :class:`StoreUnavailableError`; the
breaker's half-open probe lets the store recover by itself once Redis is back.

On a cluster there is one breaker per master (by ``host:port``, taken from the client's
slot map before the call), plus :attr:`RedisStore.breaker` for topology discovery: with one
master down only the namespaces on that master fail fast, the others keep hitting.  Every
namespace is one hash slot (``gp:{<namespace>}:...``), so a lookup, a write, a lock and a
namespace clear each talk to one master.

The password never appears in :attr:`RedisStore.url`, in :meth:`RedisStore.stats` or in an
error message (URLs with credentials are redacted, the password itself is masked).
"""

from __future__ import annotations

import asyncio
import hashlib
import re
import secrets
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, TypeVar
from urllib.parse import parse_qs, urlsplit, urlunsplit

import redis.asyncio as aioredis
from redis.asyncio.cluster import ClusterNode, RedisCluster
from redis.asyncio.retry import Retry
from redis.backoff import NoBackoff
from redis.exceptions import (
    MaxConnectionsError,
    NoScriptError,
    RedisClusterException,
    RedisError,
    SlotNotCoveredError,
)

from memory_store.base import LookupResult, MemoryEntry, ResourceKind, StoreUnavailableError
from memory_store.breaker import CircuitBreaker
from memory_store.codec import decode_entry, decode_resource, encode_entry, encode_resource
from memory_store.keys import lock_key, namespace_pattern, namespace_prefix, resource_key

T = TypeVar("T")

#: Delete the lock only if it still holds our token (compare-and-delete).
_RELEASE_LUA = """
if redis.call('get', KEYS[1]) == ARGV[1] then
  return redis.call('del', KEYS[1])
end
return 0
"""
_RELEASE_SHA = hashlib.sha1(_RELEASE_LUA.encode()).hexdigest()

#: What a Redis call may raise when Redis is down, slow or refuses us.
_STORE_ERRORS = (RedisError, RedisClusterException, OSError, TimeoutError)

ErrorHook = Callable[[str], None]

#: ``scheme://userinfo@``; greedy up to the last ``@`` before the path, as ``urlsplit`` reads
#: it (a password may itself contain ``@``).
_URL_CREDENTIALS = re.compile(r"(?P<scheme>[a-zA-Z][a-zA-Z0-9+.-]*://)(?P<userinfo>[^/\s]*)@")
#: redis-py also takes the password as a query argument (``?password=...``).
_QUERY_PASSWORD = re.compile(r"(?i)(?P<head>[?&]password=)[^&\s#]*")


def redact_url(url: str) -> str:
    """``url`` (or any text holding URLs) with every password replaced by ``***``.

    ``redis://user:***@host:port/db``, ``redis://host/0?password=***``.
    """

    def sub(m: re.Match[str]) -> str:
        user, sep, _password = m.group("userinfo").partition(":")
        return f"{m.group('scheme')}{user}{':***' if sep else ''}@"

    return _QUERY_PASSWORD.sub(r"\g<head>***", _URL_CREDENTIALS.sub(sub, url))


def url_passwords(url: str) -> list[str]:
    """Every password ``url`` carries (userinfo and ``password=`` query arguments)."""
    parts = urlsplit(url)
    found = [parts.password] if parts.password else []
    found += [v for v in parse_qs(parts.query).get("password", []) if v]
    return found


def connection_kwargs(
    url: str,
    password: str | None = None,
    ssl_ca_certs: str | None = None,
    ssl_certfile: str | None = None,
    ssl_keyfile: str | None = None,
) -> tuple[str, dict[str, Any]]:
    """``(url, kwargs)`` for redis-py's ``from_url`` (plain, asyncio or cluster client).

    An explicit ``password`` wins over one written in the URL (``from_url`` lets the URL's
    values override keyword arguments, so the URL's is stripped).  TLS files are passed only
    with a ``rediss://`` URL; with ``redis://`` they are a ``ValueError``, since the
    connection would silently be clear text.
    """
    kwargs: dict[str, Any] = {}
    if password is not None:
        url = _strip_password(url)
        kwargs["password"] = password
    tls_files = {"ssl_ca_certs": ssl_ca_certs, "ssl_certfile": ssl_certfile,
                 "ssl_keyfile": ssl_keyfile}  # fmt: skip
    given = {k: v for k, v in tls_files.items() if v is not None}
    if given and urlsplit(url).scheme != "rediss":
        raise ValueError(
            f"TLS files are given but {redact_url(url)} is not a rediss:// URL (TLS is off)"
        )
    kwargs.update(given)
    return url, kwargs


def _strip_password(url: str) -> str:
    """``url`` without the password of its userinfo (the explicit ``password`` wins)."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    host = parts.netloc.rpartition("@")[2]
    user = parts.username or ""
    return urlunsplit(parts._replace(netloc=f"{user}@{host}" if user else host))


class RedisStore:
    """The pose memory and registry in Redis, or in a Redis Cluster.

    Parameters
    ----------
    url : str
        ``redis://[user:password@]host:port/db``; ``rediss://`` for TLS.  With ``cluster``
        one node of the cluster (db 0).
    ttl_s : float
        TTL of every memory key.
    socket_timeout_s, connect_timeout_s : float
        Bounds of one command and of one connection attempt.
    breaker : CircuitBreaker
        Single Redis: shared by every call.  Cluster: guards topology discovery, and its
        threshold and cool-down are those of the per-master breakers.
    on_error : callable, optional
        Called with the operation's name on each Redis failure (metrics).
    cluster : bool
        ``url`` is a seed node of a Redis Cluster (``redis.asyncio.cluster.RedisCluster``).
    password : str, optional
        Redis ``AUTH`` password; wins over a password in ``url``.
    ssl_ca_certs, ssl_certfile, ssl_keyfile : str, optional
        TLS (``rediss://`` only): the CA that signed the server's certificate, and this
        client's certificate and key when the server asks for one (``tls-auth-clients``).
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
        parts = urlsplit(url)
        self._secrets = [s for s in (password, *url_passwords(url)) if s]
        self.url = redact_url(url)
        self.cluster = cluster
        self.tls = parts.scheme == "rediss"
        self.ttl_ms = max(1, int(ttl_s * 1000))
        self.registry_ttl_ms = (
            None if registry_ttl_s is None else max(1, int(registry_ttl_s * 1000))
        )
        self.breaker = breaker or CircuitBreaker()
        #: Cluster: one breaker per master, by node name (``host:port``).
        self.node_breakers: dict[str, CircuitBreaker] = {}
        self._on_error = on_error
        url, kwargs = connection_kwargs(url, password, ssl_ca_certs, ssl_certfile, ssl_keyfile)
        kwargs.update(
            socket_timeout=socket_timeout_s,
            socket_connect_timeout=connect_timeout_s,
            retry=Retry(NoBackoff(), 0),
            health_check_interval=0,
            max_connections=max_connections,
        )
        self._client: aioredis.Redis | RedisCluster
        if cluster:
            # No command retries (``retry``: 0); a connection error asks for a topology
            # refresh, which the client runs at most once per second
            # (``topology_refresh_min_interval``), inline in the next command.  A slot
            # map with holes (a master down, no replica) still serves the other slots.
            self._client = RedisCluster.from_url(url, require_full_coverage=False, **kwargs)
            # A command may first run that refresh: a connect and a round trip more.
            self._call_timeout = 2 * connect_timeout_s + 3 * socket_timeout_s
            # The first discovery also reads the command table (COMMAND, ~100 KB).
            self._topology_timeout = 2 * connect_timeout_s + 10 * socket_timeout_s
        else:
            self._client = aioredis.Redis.from_url(url, retry_on_timeout=False, **kwargs)
            # Overall bound of one call: a command may need a connect and a round trip.
            self._call_timeout = connect_timeout_s + 2 * socket_timeout_s
            self._topology_timeout = self._call_timeout
        self.errors = 0
        self.corrupt_resources = 0

    @property
    def client(self) -> aioredis.Redis | RedisCluster:
        return self._client

    # ------------------------------------------------------------------ calls

    def _scrub(self, text: str) -> str:
        text = redact_url(text)
        for secret in self._secrets:
            text = text.replace(secret, "***")
        return text

    def _node_breaker(self, name: str) -> CircuitBreaker:
        b = self.node_breakers.get(name)
        if b is None:
            b = CircuitBreaker(self.breaker.failure_threshold, self.breaker.cooldown_s)
            self.node_breakers[name] = b
        return b

    async def _call(
        self,
        op: str,
        fn: Callable[[], Awaitable[T]],
        *,
        breaker: CircuitBreaker | None = None,
        where: str = "",
        timeout: float | None = None,
    ) -> T:
        breaker = breaker or self.breaker
        if not breaker.allow():
            raise StoreUnavailableError(f"redis circuit open ({op}{where})")
        probe = breaker.state == "half_open"
        try:
            async with asyncio.timeout(timeout or self._call_timeout):
                result = await fn()
        except MaxConnectionsError as exc:
            # Our own pool is exhausted (load), not Redis failing: a miss, no breaker count
            # (unless this was the half-open probe, which must end).
            if probe:
                breaker.failure()
            raise StoreUnavailableError(f"redis {op} failed{where}: connection pool full") from exc
        except _STORE_ERRORS as exc:
            breaker.failure()
            self.errors += 1
            if self._on_error is not None:
                self._on_error(op)
            detail = self._scrub(f"{type(exc).__name__}: {exc}")
            raise StoreUnavailableError(f"redis {op} failed{where}: {detail}") from exc
        except BaseException:
            # Cancelled mid-call: the breaker must not keep a half-open probe forever.
            breaker.failure()
            raise
        breaker.success()
        return result

    async def _cluster(self) -> RedisCluster:
        """The cluster client with a slot map (discovered now if it has none yet)."""
        client = self._client
        assert isinstance(client, RedisCluster)
        if not client.nodes_manager.slots_cache:
            await self._call("topology", client.initialize, timeout=self._topology_timeout)
        return client

    async def _owner(self, key: str) -> ClusterNode:
        client = await self._cluster()
        try:
            node = client.get_node_from_key(key)
        except SlotNotCoveredError as exc:
            raise StoreUnavailableError(f"redis slot of {key[:48]!r} is not covered") from exc
        assert node is not None
        return node

    async def _key_call(self, op: str, key: str, fn: Callable[[], Awaitable[T]]) -> T:
        """``fn`` touches only ``key``'s slot: on a cluster, under its master's breaker."""
        if not self.cluster:
            return await self._call(op, fn)
        node = await self._owner(key)
        return await self._call(
            op, fn, breaker=self._node_breaker(node.name), where=f" on {node.name}"
        )

    async def _node_call(self, op: str, node: ClusterNode, fn: Callable[[], Awaitable[T]]) -> T:
        return await self._call(
            op, fn, breaker=self._node_breaker(node.name), where=f" on {node.name}"
        )

    # ------------------------------------------------------------------ memory

    async def get_entries(self, namespace: str, keys: Sequence[str], context: str) -> LookupResult:
        if not keys:
            return LookupResult()
        raws: list[bytes | str | None] = await self._key_call(
            "get", keys[0], lambda: self._client.mget(list(keys))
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
        if not keys:
            return
        value = encode_entry(entry)

        async def run() -> None:
            pipe = self._client.pipeline(transaction=False)
            for key in keys:
                pipe.set(key, value, px=self.ttl_ms)
            await pipe.execute()

        await self._key_call("put", keys[0], run)

    async def acquire_lock(self, namespace: str, key: str, ttl_ms: int) -> str | None:
        token = secrets.token_hex(16)
        lk = lock_key(key)
        ok = await self._key_call(
            "lock", lk, lambda: self._client.set(lk, token, nx=True, px=max(1, ttl_ms))
        )
        return token if ok else None

    async def release_lock(self, namespace: str, key: str, token: str) -> None:
        lk = lock_key(key)

        async def run() -> Any:
            # EVALSHA, then EVAL where the node has not cached the script yet: routed by
            # the key alone (SCRIPT LOAD would go to every master, a dead one included).
            try:
                return await self._client.evalsha(_RELEASE_SHA, 1, lk, token)
            except NoScriptError:
                return await self._client.eval(_RELEASE_LUA, 1, lk, token)

        await self._key_call("unlock", lk, run)

    async def lock_held(self, namespace: str, key: str) -> bool:
        lk = lock_key(key)
        n = await self._key_call("lock_held", lk, lambda: self._client.exists(lk))
        return bool(n)

    # ---------------------------------------------------------------- registry

    async def get_resource(self, kind: ResourceKind, resource_id: str) -> dict[str, Any] | None:
        key = resource_key(kind, resource_id)
        raw = await self._key_call("registry_get", key, lambda: self._client.get(key))
        if raw is None:
            return None
        data = decode_resource(raw, kind, resource_id)
        if data is None:
            self.corrupt_resources += 1
        return data

    async def put_resource(
        self, kind: ResourceKind, resource_id: str, data: dict[str, Any]
    ) -> None:
        key = resource_key(kind, resource_id)
        value = encode_resource(kind, resource_id, data)
        await self._key_call(
            "registry_put", key, lambda: self._client.set(key, value, px=self.registry_ttl_ms)
        )

    async def delete_resource(self, kind: ResourceKind, resource_id: str) -> bool:
        key = resource_key(kind, resource_id)
        n = await self._key_call("registry_delete", key, lambda: self._client.delete(key))
        return bool(n)

    # ------------------------------------------------------------------ admin

    async def clear_namespace(self, namespace: str) -> int:
        pattern = namespace_pattern(namespace)
        if self.cluster:
            return await self._clear_on_owner(namespace, pattern)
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

    async def _clear_on_owner(self, namespace: str, pattern: str) -> int:
        """A namespace is one slot: SCAN only the master that owns it, UNLINK what matches."""
        node = await self._owner(namespace_prefix(namespace))
        client = self._client
        removed = 0
        cursor = 0

        async def scan() -> tuple[dict[str, int], list[bytes]]:
            # Cluster SCAN answers {node name: cursor} and the keys.
            reply: Any = await client.scan(
                cursor=cursor, match=pattern, count=500, target_nodes=node
            )
            return reply  # type: ignore[no-any-return]

        while True:
            cursors, batch = await self._node_call("clear", node, scan)
            cursor = int(cursors[node.name])
            if batch:

                async def unlink(b: list[bytes] = batch) -> int:
                    return int(await client.unlink(*b))

                removed += await self._node_call("clear", node, unlink)
            if cursor == 0:
                return removed

    async def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "kind": self.kind,
            "cluster": self.cluster,
            "tls": self.tls,
            "url": self.url,
            "breaker": self.breaker.state,
            "breaker_opened": self.breaker.opened_count,
            "errors": self.errors,
            "corrupt_resources": self.corrupt_resources,
            "ttl_s": self.ttl_ms / 1000.0,
        }
        if self.cluster:
            await self._cluster_stats(out)
            return out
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

    async def _node_stats(self, node: ClusterNode) -> dict[str, Any]:
        client = self._client
        row: dict[str, Any] = {"node": node.name}
        try:
            t0 = time.perf_counter()
            keys = await self._node_call(
                "stats", node, lambda: client.execute_command("DBSIZE", target_nodes=node)
            )
            info = await self._node_call(
                "stats", node, lambda: client.execute_command("INFO", "memory", target_nodes=node)
            )
            row.update(
                reachable=True,
                keys=int(keys),
                used_memory=int(info.get("used_memory", 0)),
                rtt_ms=(time.perf_counter() - t0) * 500.0,
            )
        except StoreUnavailableError as exc:
            row.update(reachable=False, error=str(exc))
        b = self._node_breaker(node.name)
        row.update(breaker=b.state, breaker_opened=b.opened_count)
        return row

    async def _cluster_stats(self, out: dict[str, Any]) -> None:
        try:
            client = await self._cluster()
        except StoreUnavailableError as exc:
            out.update(reachable=False, error=str(exc), nodes=[])
            return
        rows = list(await asyncio.gather(*(self._node_stats(n) for n in client.get_primaries())))
        up = [r for r in rows if r["reachable"]]
        out.update(
            reachable=bool(rows) and len(up) == len(rows),
            primaries=len(rows),
            primaries_reachable=len(up),
            keys=sum(r["keys"] for r in up),
            used_memory=sum(r["used_memory"] for r in up),
            nodes=sorted(rows, key=lambda r: str(r["node"])),
        )
        if len(up) < len(rows):
            out["error"] = next(r["error"] for r in rows if not r["reachable"])

    async def ping(self) -> bool:
        """Single Redis: it answers.  Cluster: every master answers (the whole memory)."""
        try:
            if not self.cluster:
                return bool(await self._call("ping", self._client.ping))
            client = await self._cluster()
            primaries = client.get_primaries()

            async def one(node: ClusterNode) -> bool:
                return bool(
                    await self._node_call(
                        "ping", node, lambda: client.execute_command("PING", target_nodes=node)
                    )
                )

            answers = await asyncio.gather(*(one(n) for n in primaries), return_exceptions=True)
            return bool(primaries) and all(a is True for a in answers)
        except StoreUnavailableError:
            return False

    async def close(self) -> None:
        await self._client.aclose()
