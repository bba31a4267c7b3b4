"""Fingerprints and the key layout of the pose memory.

Layout (ready for Redis Cluster: the hash tag ``{<namespace>}`` puts all of one
namespace's keys in one slot, so a namespace clear stays single-slot)::

    gp:{<namespace>}:m:x:<digest>            the answer of one exact reading
    gp:{<namespace>}:lock:x:<digest>         the single-flight lock of that entry
    gp:reg:<kind>:<id>                       a registered hand / object

The namespace is the hand's fingerprint, prefixed by the robot cell when API keys are on
(``cellA.<hand_fp>``), and a registered id is then ``cellA/<id>``
(``graspose.app.access.Cell``).

``digest`` is the sha256 of the canonical JSON of (context fingerprint, flags, the joint
angles' exact bits as ``float.hex``); the context fingerprint covers the object set, the
solver options and the solver version.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from typing import Any

KEY_PREFIX = "gp"


def canonical_json(value: Any) -> bytes:
    """Canonical JSON: sorted keys, no spaces, UTF-8, finite numbers only."""
    return json.dumps(
        value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


def fingerprint(value: Any) -> str:
    """sha256 (hex) of the canonical JSON of ``value``."""
    return hashlib.sha256(canonical_json(value)).hexdigest()


def namespace_prefix(namespace: str) -> str:
    return f"{KEY_PREFIX}:{{{namespace}}}:"


def namespace_pattern(namespace: str) -> str:
    """A SCAN pattern matching every key of one namespace (``namespace`` must be glob-safe)."""
    for ch in "*?[]\\":
        if ch in namespace:
            raise ValueError(f"namespace may not contain {ch!r}")
    return namespace_prefix(namespace) + "*"


def exact_key(
    namespace: str, context: str, flags: Any, joint_angles: Sequence[Sequence[float]]
) -> str:
    """The key of one exact reading (every bit of every joint angle and the flags)."""
    exact = [[float(q).hex() for q in row] for row in joint_angles]
    digest = hashlib.sha256(canonical_json([context, "exact", flags, exact])).hexdigest()[:40]
    return f"{namespace_prefix(namespace)}m:x:{digest}"


def lock_key(key: str) -> str:
    """The single-flight lock key of a memory key (same hash slot)."""
    head, sep, tail = key.partition("}:m:")
    if not sep:
        raise ValueError(f"not a memory key: {key!r}")
    return f"{head}}}:lock:{tail}"


def resource_key(kind: str, resource_id: str) -> str:
    return f"{KEY_PREFIX}:reg:{kind}:{resource_id}"
