"""JSON values of the pose memory, with a schema version, validated when read.

Never pickle: a value is plain JSON, and a value that does not validate is
reported as ``None`` (the caller counts it and recomputes).
"""

from __future__ import annotations

import json
import math
from typing import Any

from memory_store.base import (
    ENTRY_SCHEMA,
    ENTRY_SCHEMA_VERSION,
    ContactDict,
    MemoryEntry,
    StoredTriple,
)

#: Keys a stored contact may have, and their types.
_CONTACT_INT_KEYS = ("vertex", "edge", "finger", "link")
_CONTACT_STR_KEYS = ("kind", "face", "end")
#: Bounds that keep a hostile value from costing much.
MAX_TRIPLES = 1000
MAX_VALUE_BYTES = 1 << 20
MAX_ID_LEN = 256
MAX_STR_LEN = 64
MAX_INDEX = 1 << 16


def entry_to_json(entry: MemoryEntry) -> dict[str, Any]:
    return {
        "schema": ENTRY_SCHEMA,
        "v": ENTRY_SCHEMA_VERSION,
        "ctx": entry.context,
        "complete": entry.complete,
        "created": entry.created,
        "triples": [
            {"object_id": t.object_id, "triple": [dict(c) for c in t.triple]} for t in entry.triples
        ],
    }


def encode_entry(entry: MemoryEntry) -> bytes:
    return json.dumps(entry_to_json(entry), separators=(",", ":"), allow_nan=False).encode()


def decode_entry(raw: bytes | str | None, context: str) -> MemoryEntry | None:
    """Parse and validate a stored value; ``None`` when it is corrupt, foreign or stale."""
    if raw is None:
        return None
    if len(raw) > MAX_VALUE_BYTES:
        return None
    try:
        data = json.loads(raw, parse_constant=_reject_constant)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return entry_from_json(data, context)


def entry_from_json(data: Any, context: str) -> MemoryEntry | None:
    if not isinstance(data, dict):
        return None
    if data.get("schema") != ENTRY_SCHEMA or data.get("v") != ENTRY_SCHEMA_VERSION:
        return None
    if data.get("ctx") != context:
        return None
    complete = data.get("complete")
    created = data.get("created", 0.0)
    triples_raw = data.get("triples")
    if not isinstance(complete, bool) or not isinstance(triples_raw, list):
        return None
    if isinstance(created, bool) or not isinstance(created, (int, float)):
        return None
    if not math.isfinite(created) or len(triples_raw) > MAX_TRIPLES:
        return None
    triples = []
    for item in triples_raw:
        triple = _triple_from_json(item)
        if triple is None:
            return None
        triples.append(triple)
    return MemoryEntry(
        context=context, triples=tuple(triples), complete=complete, created=float(created)
    )


def _triple_from_json(item: Any) -> StoredTriple | None:
    if not isinstance(item, dict) or set(item) != {"object_id", "triple"}:
        return None
    object_id = item["object_id"]
    raw = item["triple"]
    if not isinstance(object_id, str) or not 0 < len(object_id) <= MAX_ID_LEN:
        return None
    if not isinstance(raw, list) or len(raw) != 3:
        return None
    contacts = [_contact_from_json(c) for c in raw]
    a, b, c = contacts
    if a is None or b is None or c is None:
        return None
    return StoredTriple(object_id=object_id, triple=(a, b, c))


def _contact_from_json(raw: Any) -> ContactDict | None:
    if not isinstance(raw, dict) or "kind" not in raw:
        return None
    out: dict[str, str | int] = {}
    for key, value in raw.items():
        if key in _CONTACT_INT_KEYS:
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < MAX_INDEX:
                return None
        elif key in _CONTACT_STR_KEYS:
            if not isinstance(value, str) or not 0 < len(value) <= MAX_STR_LEN:
                return None
        else:
            return None
        out[key] = value
    return out


RESOURCE_SCHEMA = "graspose.resource"


def encode_resource(kind: str, resource_id: str, data: dict[str, Any]) -> bytes:
    envelope = {"schema": RESOURCE_SCHEMA, "v": 1, "kind": kind, "id": resource_id, "data": data}
    return json.dumps(envelope, separators=(",", ":"), allow_nan=False).encode()


def decode_resource(raw: bytes | str | None, kind: str, resource_id: str) -> dict[str, Any] | None:
    """The resource's data, or ``None`` when the value is corrupt or foreign."""
    if raw is None or len(raw) > MAX_VALUE_BYTES:
        return None
    try:
        env = json.loads(raw, parse_constant=_reject_constant)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    if (
        not isinstance(env, dict)
        or env.get("schema") != RESOURCE_SCHEMA
        or env.get("v") != 1
        or env.get("kind") != kind
        or env.get("id") != resource_id
        or not isinstance(env.get("data"), dict)
    ):
        return None
    data: dict[str, Any] = env["data"]
    return data


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name}")
