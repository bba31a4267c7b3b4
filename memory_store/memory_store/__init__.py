"""The pose memory: one interface (:class:`PoseMemory`) and two stores.

- :class:`EmbeddedStore`: in-process, bounded LRU (the default);
- :class:`RedisStore`: Redis (``redis.asyncio``), shared by replicas and robots,
  with bounded timeouts and a circuit breaker.

The stores know nothing of hands or poses: they keep JSON-able entries under
keys that :mod:`memory_store.keys` builds from fingerprints.  The service layer
(``graspose.app``) turns solver results into entries and back.
"""

from memory_store.base import (
    ENTRY_SCHEMA,
    ENTRY_SCHEMA_VERSION,
    LookupResult,
    MemoryEntry,
    PoseMemory,
    RegistryFullError,
    StoredConfiguration,
    StoreUnavailableError,
)
from memory_store.breaker import CircuitBreaker
from memory_store.embedded import EmbeddedStore
from memory_store.keys import (
    canonical_json,
    exact_key,
    fingerprint,
    lock_key,
    namespace_pattern,
)
from memory_store.redis_store import RedisStore

__all__ = [
    "ENTRY_SCHEMA",
    "ENTRY_SCHEMA_VERSION",
    "CircuitBreaker",
    "EmbeddedStore",
    "LookupResult",
    "MemoryEntry",
    "PoseMemory",
    "RedisStore",
    "RegistryFullError",
    "StoreUnavailableError",
    "StoredConfiguration",
    "canonical_json",
    "exact_key",
    "fingerprint",
    "lock_key",
    "namespace_pattern",
]
