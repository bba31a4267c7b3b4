"""JSON values of the pose memory, with a schema version, validated when read.

Never pickle: a value is plain JSON, and a value that does not validate is
reported as ``None`` (the caller counts it and recomputes).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from memory_store.base import (
    ENTRY_SCHEMA,
    ENTRY_SCHEMA_VERSION,
    ContactDict,
    ContactTriple,
    MemoryEntry,
    StoredConfiguration,
)

#: Keys a stored contact may have, and their types.
_CONTACT_INT_KEYS = ("vertex", "edge", "finger", "link")
_CONTACT_STR_KEYS = ("kind", "face", "end")
#: Bounds that keep a hostile value from costing much: triples in all (a hit re-solves each),
#: distinct contacts.
MAX_TRIPLES = 4000
MAX_CONTACTS = 4000
MAX_VALUE_BYTES = 1 << 20
MAX_ID_LEN = 256
MAX_STR_LEN = 64
MAX_INDEX = 1 << 16


def entry_to_json(entry: MemoryEntry) -> dict[str, Any]:
    """The JSON value of ``entry``: its distinct contacts once, triples as indices into them."""
    index: dict[str, int] = {}
    contacts: list[dict[str, str | int]] = []

    def at(c: ContactDict) -> int:
        key = json.dumps(dict(c), sort_keys=True)
        i = index.get(key)
        if i is None:
            i = index[key] = len(contacts)
            contacts.append(dict(c))
        return i

    def rows(triples: Sequence[ContactTriple]) -> list[list[int]]:
        return [[at(a), at(b), at(c)] for a, b, c in triples]

    verified = [
        {
            "object_id": v.object_id,
            "contacts": [at(c) for c in v.contacts],
            "triples": rows(v.triples),
        }
        for v in entry.verified
    ]
    return {
        "schema": ENTRY_SCHEMA,
        "v": ENTRY_SCHEMA_VERSION,
        "ctx": entry.context,
        "complete": entry.complete,
        "created": entry.created,
        "contacts": contacts,
        "verified": verified,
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


class _InvalidValueError(Exception):
    """A stored value that does not validate (caught in :func:`entry_from_json`)."""


def entry_from_json(data: Any, context: str) -> MemoryEntry | None:
    if not isinstance(data, dict):
        return None
    if data.get("schema") != ENTRY_SCHEMA or data.get("v") != ENTRY_SCHEMA_VERSION:
        return None
    if data.get("ctx") != context:
        return None
    complete = data.get("complete")
    created = data.get("created", 0.0)
    if not isinstance(complete, bool):
        return None
    if isinstance(created, bool) or not isinstance(created, (int, float)):
        return None
    if not math.isfinite(created):
        return None
    try:
        contacts = [_contact(c) for c in _list(data.get("contacts"), MAX_CONTACTS)]
        budget = [MAX_TRIPLES]
        verified = tuple(
            _configuration(item, contacts, budget)
            for item in _list(data.get("verified"), MAX_TRIPLES)
        )
    except _InvalidValueError:
        return None
    return MemoryEntry(
        context=context,
        verified=verified,
        complete=complete,
        created=float(created),
    )


def _list(raw: Any, limit: int) -> list[Any]:
    if not isinstance(raw, list) or len(raw) > limit:
        raise _InvalidValueError
    return raw


def _index(raw: Any, contacts: list[ContactDict]) -> ContactDict:
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw < len(contacts):
        raise _InvalidValueError
    return contacts[raw]


def _object_triples(
    item: Any, keys: set[str], contacts: list[ContactDict], budget: list[int]
) -> tuple[str, list[ContactTriple]]:
    if not isinstance(item, dict) or set(item) != keys:
        raise _InvalidValueError
    object_id = item["object_id"]
    if not isinstance(object_id, str) or not 0 < len(object_id) <= MAX_ID_LEN:
        raise _InvalidValueError
    rows = _list(item["triples"], budget[0])
    budget[0] -= len(rows)
    triples: list[ContactTriple] = []
    for row in rows:
        if not isinstance(row, list) or len(row) != 3:
            raise _InvalidValueError
        a, b, c = (_index(i, contacts) for i in row)
        triples.append((a, b, c))
    return object_id, triples


def _configuration(
    item: Any, contacts: list[ContactDict], budget: list[int]
) -> StoredConfiguration:
    object_id, triples = _object_triples(
        item, {"object_id", "contacts", "triples"}, contacts, budget
    )
    touching = tuple(_index(i, contacts) for i in _list(item["contacts"], MAX_CONTACTS))
    if not touching or not triples:
        raise _InvalidValueError
    return StoredConfiguration(object_id, touching, tuple(triples))


def _contact(raw: Any) -> ContactDict:
    out = _contact_from_json(raw)
    if out is None:
        raise _InvalidValueError
    return out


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
