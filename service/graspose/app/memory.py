"""From requests and solver results to memory keys and entries, and back."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import graspose
from graspose.app.access import Cell
from graspose.core.model import (
    Contact,
    Hand,
    ObjectModel,
    SolveOptions,
    SolveResult,
    hand_to_dict,
    object_to_dict,
)
from graspose.wire_json import PoseRequest, contact_from_dict
from memory_store import ENTRY_SCHEMA_VERSION, MemoryEntry, StoredTriple, fingerprint, memory_keys

Triple = tuple[Contact, Contact, Contact]


@dataclass(frozen=True)
class MemoryKey:
    """Where one request's answer lives: namespace (cell and hand), context, one key per scale."""

    namespace: str
    context: str
    keys: tuple[str, ...]


@lru_cache(maxsize=1024)
def hand_fingerprint(hand: Hand) -> str:
    """sha256 of the hand model's canonical JSON (the memory namespace of this hand)."""
    return fingerprint(hand_to_dict(hand))


@lru_cache(maxsize=4096)
def context_fingerprint(
    hand_fp: str, objects: tuple[ObjectModel, ...], options: SolveOptions
) -> str:
    """Fingerprint of what, beside the reading, decides the answer."""
    return fingerprint(
        {
            "hand": hand_fp,
            "objects": [object_to_dict(o) for o in objects],
            "options": options.fingerprint_fields(),
            "solver": graspose.SOLVER_VERSION,
            "memory": ENTRY_SCHEMA_VERSION,
        }
    )


def memory_key(req: PoseRequest, scales: Sequence[float], cell: Cell) -> MemoryKey:
    """The keys of ``req``'s answer in ``cell``'s namespace of the request's hand."""
    hand_fp = hand_fingerprint(req.hand)
    ns = cell.namespace(hand_fp)
    ctx = context_fingerprint(hand_fp, req.objects, req.options)
    r = req.reading
    flags = [r.torque_flags, r.link_contacts, r.palm_contact]
    return MemoryKey(
        namespace=ns, context=ctx, keys=tuple(memory_keys(ns, ctx, flags, r.joint_angles, scales))
    )


def entry_from_result(key: MemoryKey, result: SolveResult) -> MemoryEntry | None:
    """The entry to store for a fresh result, or ``None`` when it should not be stored.

    Only complete results with at least one candidate, each with its generating
    triple, are stored: an empty answer for one reading says nothing about its
    neighbours in the bucket.
    """
    if not result.complete or not result.candidates:
        return None
    triples = []
    for c in result.candidates:
        if c.triple is None:
            return None
        a, b, d = c.triple
        triples.append(StoredTriple(c.object_id, (a.to_dict(), b.to_dict(), d.to_dict())))
    return MemoryEntry(
        context=key.context, triples=tuple(triples), complete=True, created=time.time()
    )


def triples_of(entry: MemoryEntry) -> list[tuple[str, Triple]]:
    out = []
    for t in entry.triples:
        a, b, c = (contact_from_dict(x) for x in t.triple)
        out.append((t.object_id, (a, b, c)))
    return out


def triples_of_result(result: SolveResult) -> list[tuple[str, Triple]]:
    return [(c.object_id, c.triple) for c in result.candidates if c.triple is not None]
