"""From requests and solver results to memory keys and entries, and back."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import graspose
from graspose.app.access import Cell
from graspose.core.model import (
    AnswerBasis,
    Hand,
    Interpretation,
    ObjectModel,
    PoseRequest,
    SolveOptions,
    SolveResult,
    Triple,
    contact_key,
)
from graspose.wire_json import contact_from_dict, contact_to_dict, hand_to_dict, object_to_dict
from memory_store import (
    ENTRY_SCHEMA_VERSION,
    MemoryEntry,
    StoredConfiguration,
    StoredTriple,
    exact_key,
    fingerprint,
    memory_keys,
)
from memory_store.base import ContactTriple
from memory_store.codec import MAX_TRIPLES


@dataclass(frozen=True)
class MemoryKey:
    """Where one request's answer lives: namespace (cell and hand), context, one key per
    scale, and the key of the exact reading (where a complete empty answer is kept)."""

    namespace: str
    context: str
    keys: tuple[str, ...]
    exact: str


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
        namespace=ns,
        context=ctx,
        keys=tuple(memory_keys(ns, ctx, flags, r.joint_angles, scales)),
        exact=exact_key(ns, ctx, flags, r.joint_angles),
    )


def entry_from_result(key: MemoryKey, result: SolveResult) -> MemoryEntry | None:
    """The entry to store for a fresh result, or ``None`` when it should not be stored.

    Only complete results with at least one candidate and their :class:`AnswerBasis`
    are stored (an empty answer for one reading says nothing about its neighbours),
    and only when the basis is small enough that re-solving it stays cheaper than a
    search (:data:`~memory_store.codec.MAX_TRIPLES` triples in all).
    """
    basis = result.basis
    if not result.complete or not result.candidates or basis is None:
        return None
    if sum(len(i.triples) for i in basis.verified) + len(basis.rejected) > MAX_TRIPLES:
        return None
    verified = tuple(
        StoredConfiguration(
            i.object_id,
            tuple(contact_to_dict(c) for c in sorted(i.contacts, key=contact_key)),
            tuple(_triple_dict(t) for t in i.triples),
        )
        for i in basis.verified
    )
    rejected = tuple(StoredTriple(oid, _triple_dict(t)) for oid, t in basis.rejected)
    return MemoryEntry(
        context=key.context,
        verified=verified,
        rejected=rejected,
        complete=True,
        created=time.time(),
    )


def empty_entry(key: MemoryKey, result: SolveResult) -> MemoryEntry | None:
    """The negative entry of a complete empty answer (stored under ``key.exact`` only), or
    ``None``.  No pose explains this exact reading, and the search proved it; a neighbouring
    reading may be explained, so no bucket key holds it."""
    if not result.complete or result.candidates:
        return None
    return MemoryEntry(
        context=key.context, verified=(), rejected=(), complete=True, created=time.time()
    )


def is_empty_entry(entry: MemoryEntry) -> bool:
    return entry.complete and not entry.verified and not entry.rejected


def _triple_dict(t: Triple) -> ContactTriple:
    return (contact_to_dict(t[0]), contact_to_dict(t[1]), contact_to_dict(t[2]))


def _triple(t: ContactTriple) -> Triple:
    return (contact_from_dict(t[0]), contact_from_dict(t[1]), contact_from_dict(t[2]))


def basis_of_entry(entry: MemoryEntry) -> AnswerBasis:
    """The :class:`AnswerBasis` a stored entry holds (its contacts parsed back)."""
    verified = tuple(
        Interpretation(
            v.object_id,
            frozenset(contact_from_dict(c) for c in v.contacts),
            tuple(_triple(t) for t in v.triples),
        )
        for v in entry.verified
    )
    rejected = tuple((t.object_id, _triple(t.triple)) for t in entry.rejected)
    return AnswerBasis(verified, rejected)


def holds(stored: AnswerBasis, result: SolveResult) -> bool:
    """Whether a re-solve of ``stored`` for a new reading may answer it.

    It may when exactly the stored configurations verify again: no stored pose lost
    or changed a contact, and no placed-but-rejected interpretation became
    consistent (``docs/memory.md``, "The on-demand memory: when a hit is served").
    """
    return (
        result.basis is not None
        and bool(result.candidates)
        and result.basis.configurations() == stored.configurations()
    )
