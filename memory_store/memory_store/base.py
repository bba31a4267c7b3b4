"""The store interface and the entry type shared by every store."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

#: Identifies a pose-memory value; a value without it is foreign and ignored.
ENTRY_SCHEMA = "graspose.pose-memory"
#: Bumped whenever the value layout changes; values of other versions are ignored.
#: v3: an entry is the answer of one exact reading (its verified configurations only); v2
#: entries answered neighbouring readings and kept near misses.
ENTRY_SCHEMA_VERSION = 3

ResourceKind = Literal["hand", "object"]
ContactDict = Mapping[str, str | int]


class StoreUnavailableError(Exception):
    """The store cannot answer now (Redis down, slow, or the circuit breaker is open)."""


class RegistryFullError(Exception):
    """The registry holds as many resources as it may."""


ContactTriple = tuple[ContactDict, ContactDict, ContactDict]


@dataclass(frozen=True)
class StoredConfiguration:
    """One verified pose of a stored answer: what touched, and every triple placing it."""

    object_id: str
    contacts: tuple[ContactDict, ...]
    triples: tuple[ContactTriple, ...]


@dataclass(frozen=True)
class MemoryEntry:
    """A stored answer of one exact reading: the configurations of its verified poses.

    ``verified`` is empty for a complete empty answer.  A hit re-solves every triple for
    the reading and is served only when the same configurations verify again.

    ``context`` is the fingerprint of (hand, objects, options, solver version); a
    reader checks it against its own so that a key collision or a foreign writer
    can never hand it a wrong answer.
    """

    context: str
    verified: tuple[StoredConfiguration, ...]
    complete: bool = True
    created: float = 0.0


@dataclass
class LookupResult:
    """What a lookup found: valid entries (by the index of their key) and how many were
    corrupt."""

    entries: list[tuple[int, MemoryEntry]] = field(default_factory=list)
    corrupt: int = 0


@runtime_checkable
class PoseMemory(Protocol):
    """The pose memory and the resource registry, kept in one store.

    Every method may raise :class:`StoreUnavailableError`; callers treat it as a miss
    (memory) or fall back to a local cache (registry).
    """

    kind: str

    async def get_entries(self, namespace: str, keys: Sequence[str], context: str) -> LookupResult:
        """Look ``keys`` up, in order; invalid or foreign values are only counted."""
        ...

    async def put_entry(self, namespace: str, keys: Sequence[str], entry: MemoryEntry) -> None:
        """Store ``entry`` under every key, each with the store's TTL."""
        ...

    async def acquire_lock(self, namespace: str, key: str, ttl_ms: int) -> str | None:
        """Take the single-flight lock of ``key``: a token, or ``None`` when another holds it."""
        ...

    async def release_lock(self, namespace: str, key: str, token: str) -> None:
        """Release the lock if (and only if) ``token`` still holds it."""
        ...

    async def lock_held(self, namespace: str, key: str) -> bool:
        """Whether someone holds the single-flight lock of ``key``."""
        ...

    async def get_resource(self, kind: ResourceKind, resource_id: str) -> dict[str, Any] | None:
        """A registered resource's JSON, or ``None`` if it is not registered."""
        ...

    async def put_resource(
        self, kind: ResourceKind, resource_id: str, data: dict[str, Any]
    ) -> None:
        """Register (or replace) a resource."""
        ...

    async def delete_resource(self, kind: ResourceKind, resource_id: str) -> bool:
        """Unregister a resource; ``False`` if it was not registered."""
        ...

    async def clear_namespace(self, namespace: str) -> int:
        """Drop every memory key of one hand (its namespace); the number of keys removed."""
        ...

    async def stats(self) -> dict[str, Any]:
        """Store-level figures (entries, size, breaker state...)."""
        ...

    async def ping(self) -> bool:
        """Whether the store answers now."""
        ...

    async def close(self) -> None:
        """Release connections."""
        ...
