"""The embedded store: in-process, bounded (LRU), the default."""

from __future__ import annotations

import secrets
import time
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

from memory_store.base import LookupResult, MemoryEntry, RegistryFullError, ResourceKind
from memory_store.keys import lock_key, namespace_prefix


class EmbeddedStore:
    """An LRU of at most ``max_entries`` memory keys, with TTL.

    The registry lives beside it, unbounded by the LRU (at most ``max_resources``).
    """

    kind = "embedded"

    def __init__(
        self,
        max_entries: int = 100_000,
        ttl_s: float | None = 7 * 24 * 3600.0,
        max_resources: int = 10_000,
        clock: Any = time.monotonic,
    ) -> None:
        if max_entries < 1:
            raise ValueError("max_entries must be >= 1")
        self.max_entries = max_entries
        self.ttl_s = ttl_s
        self.max_resources = max_resources
        self._clock = clock
        self._lru: OrderedDict[str, tuple[float, MemoryEntry]] = OrderedDict()
        self._locks: dict[str, tuple[float, str]] = {}
        self._resources: dict[tuple[str, str], dict[str, Any]] = {}
        self.evictions = 0
        self.expired = 0

    def _expires(self) -> float:
        return float("inf") if self.ttl_s is None else self._clock() + self.ttl_s

    async def get_entries(self, namespace: str, keys: Sequence[str], context: str) -> LookupResult:
        out = LookupResult()
        now = self._clock()
        for i, key in enumerate(keys):
            item = self._lru.get(key)
            if item is None:
                continue
            expires, entry = item
            if expires <= now:
                del self._lru[key]
                self.expired += 1
                continue
            if entry.context != context:
                out.corrupt += 1
                continue
            self._lru.move_to_end(key)
            out.entries.append((i, entry))
        return out

    async def put_entry(self, namespace: str, keys: Sequence[str], entry: MemoryEntry) -> None:
        expires = self._expires()
        for key in keys:
            self._lru[key] = (expires, entry)
            self._lru.move_to_end(key)
        while len(self._lru) > self.max_entries:
            self._lru.popitem(last=False)
            self.evictions += 1

    async def acquire_lock(self, namespace: str, key: str, ttl_ms: int) -> str | None:
        lk = lock_key(key)
        now = self._clock()
        held = self._locks.get(lk)
        if held is not None and held[0] > now:
            return None
        token = secrets.token_hex(8)
        self._locks[lk] = (now + ttl_ms / 1000.0, token)
        return token

    async def release_lock(self, namespace: str, key: str, token: str) -> None:
        lk = lock_key(key)
        held = self._locks.get(lk)
        if held is not None and held[1] == token:
            del self._locks[lk]

    async def lock_held(self, namespace: str, key: str) -> bool:
        held = self._locks.get(lock_key(key))
        return held is not None and held[0] > self._clock()

    async def get_resource(self, kind: ResourceKind, resource_id: str) -> dict[str, Any] | None:
        return self._resources.get((kind, resource_id))

    async def put_resource(
        self, kind: ResourceKind, resource_id: str, data: dict[str, Any]
    ) -> None:
        key = (kind, resource_id)
        if key not in self._resources and len(self._resources) >= self.max_resources:
            raise RegistryFullError(f"the registry holds at most {self.max_resources} resources")
        self._resources[key] = data

    async def delete_resource(self, kind: ResourceKind, resource_id: str) -> bool:
        return self._resources.pop((kind, resource_id), None) is not None

    async def clear_namespace(self, namespace: str) -> int:
        prefix = namespace_prefix(namespace)
        doomed = [k for k in self._lru if k.startswith(prefix)]
        for k in doomed:
            del self._lru[k]
        return len(doomed)

    async def stats(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "reachable": True,
            "keys": len(self._lru),
            "max_entries": self.max_entries,
            "evictions": self.evictions,
            "expired": self.expired,
            "resources": len(self._resources),
            "ttl_s": self.ttl_s,
        }

    async def ping(self) -> bool:
        return True

    async def close(self) -> None:
        return None
