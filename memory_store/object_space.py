"""Object-space memories (``graspose memory build``) kept in Redis, shared by replicas.

A memory is stored as a Redis list of its JSON lines (header first) under
``gp:objmem:{<name>}``; a save writes a temporary key and renames it, so readers
never see half a memory.  The numeric core stays free of Redis: this module
only moves the lines.
"""

from __future__ import annotations

import uuid

import redis

from graspose.core.precomputed import ObjectSpaceMemory


def memory_key(name: str) -> str:
    return f"gp:objmem:{{{name}}}"


def save_to_redis(memory: ObjectSpaceMemory, url: str, name: str) -> int:
    """Store ``memory`` under ``name``; returns the bytes written."""
    lines = memory.lines()
    key = memory_key(name)
    tmp = f"{key}:tmp:{uuid.uuid4().hex}"
    client = redis.Redis.from_url(url)
    try:
        pipe = client.pipeline(transaction=True)
        for start in range(0, len(lines), 256):
            pipe.rpush(tmp, *lines[start : start + 256])
        pipe.rename(tmp, key)
        pipe.execute()
    finally:
        client.close()
    return sum(len(line) + 1 for line in lines)


def load_from_redis(url: str, name: str) -> ObjectSpaceMemory:
    """The memory stored under ``name`` (a missing or foreign value raises InvalidInputError)."""
    client = redis.Redis.from_url(url)
    try:
        lines = client.lrange(memory_key(name), 0, -1)
    finally:
        client.close()
    return ObjectSpaceMemory.from_lines(list(lines), f"redis {name}")


def load_memory(location: str) -> ObjectSpaceMemory:
    """A memory from a file path, or from ``redis[s]://host:port/db#name``."""
    if location.startswith(("redis://", "rediss://", "unix://")):
        url, sep, name = location.partition("#")
        if not sep or not name:
            from graspose.core.errors import InvalidInputError

            raise InvalidInputError(
                "precomputed_memories", "a Redis memory needs URL#name", location
            )
        return load_from_redis(url, name)
    return ObjectSpaceMemory.load(location)
