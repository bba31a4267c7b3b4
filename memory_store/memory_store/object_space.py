"""Object-space memories (``graspose memory build``) kept in Redis, shared by replicas.

A memory is stored as a Redis list of its JSON lines (header first) under
``gp:objmem:{<name>}``; a save writes a temporary key (same hash slot) and renames it, so
readers never see half a memory.  The numeric core stays free of Redis: this module
only moves the lines.  ``RedisOptions`` carries what the service's store uses too (a
cluster client, the password, TLS files), so a memory in a secured Redis loads the same way.
"""

from __future__ import annotations

import contextlib
import uuid
from dataclasses import dataclass
from typing import Any

import redis
from redis.cluster import RedisCluster

from graspose.core.memory.precomputed import ObjectSpaceMemory
from memory_store.object_space_file import memory_from_lines, memory_lines, read_memory_file
from memory_store.redis_store import connection_kwargs, redact_url


def object_space_key(name: str) -> str:
    return f"gp:objmem:{{{name}}}"


@dataclass(frozen=True)
class RedisOptions:
    """How to reach the Redis that holds the memories (as the service's store does)."""

    cluster: bool = False
    password: str | None = None
    ssl_ca_certs: str | None = None
    ssl_certfile: str | None = None
    ssl_keyfile: str | None = None

    def client(self, url: str) -> Any:
        """A synchronous client (``RedisCluster`` for a cluster) for ``url``."""
        url, kwargs = connection_kwargs(
            url, self.password, self.ssl_ca_certs, self.ssl_certfile, self.ssl_keyfile
        )
        kwargs.update(socket_timeout=30.0, socket_connect_timeout=5.0)
        if self.cluster:
            return RedisCluster.from_url(url, **kwargs)
        return redis.Redis.from_url(url, **kwargs)


def save_to_redis(
    memory: ObjectSpaceMemory, url: str, name: str, options: RedisOptions | None = None
) -> int:
    """Store ``memory`` under ``name``; returns the bytes written."""
    lines = memory_lines(memory)
    key = object_space_key(name)
    tmp = f"{key}:tmp:{uuid.uuid4().hex}"
    client = (options or RedisOptions()).client(url)
    try:
        pipe = client.pipeline(transaction=False)
        for start in range(0, len(lines), 256):
            pipe.rpush(tmp, *lines[start : start + 256])
        pipe.execute()
        client.rename(tmp, key)  # atomic: readers see the old memory or the whole new one
    except BaseException:
        with contextlib.suppress(Exception):
            client.delete(tmp)
        raise
    finally:
        client.close()
    return sum(len(line) + 1 for line in lines)


def load_from_redis(url: str, name: str, options: RedisOptions | None = None) -> ObjectSpaceMemory:
    """The memory stored under ``name`` (a missing or foreign value raises InvalidInputError)."""
    client = (options or RedisOptions()).client(url)
    try:
        lines = client.lrange(object_space_key(name), 0, -1)
    finally:
        client.close()
    return memory_from_lines(list(lines), f"redis {name}")


def load_memory(location: str, options: RedisOptions | None = None) -> ObjectSpaceMemory:
    """A memory from a file path, or from ``redis[s]://host:port/db#name``."""
    if location.startswith(("redis://", "rediss://", "unix://")):
        url, sep, name = location.partition("#")
        if not sep or not name:
            from graspose.core.errors import InvalidInputError

            raise InvalidInputError(
                "precomputed_memories", "a Redis memory needs URL#name", redact_url(location)
            )
        return load_from_redis(url, name, options)
    return read_memory_file(location)
