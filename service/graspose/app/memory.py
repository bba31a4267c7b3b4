"""From requests and solver results to memory keys and entries, and back."""

from __future__ import annotations

import dataclasses
import time
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import graspose
from graspose.app.access import Cell
from graspose.core.model import (
    AnswerBasis,
    FaceSection,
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
    exact_key,
    fingerprint,
)
from memory_store.base import ContactTriple
from memory_store.codec import MAX_TRIPLES


@dataclass(frozen=True)
class MemoryKey:
    """Where one request's answer lives: the namespace (cell and hand), the context and the
    key of the exact reading (every bit of its joint angles, and its flags)."""

    namespace: str
    context: str
    key: str


@lru_cache(maxsize=1024)
def hand_fingerprint(hand: Hand) -> str:
    """sha256 of the hand model's canonical JSON (the memory namespace of this hand)."""
    return fingerprint(hand_to_dict(hand))


@lru_cache(maxsize=4096)
def context_fingerprint(
    hand_fp: str, objects: tuple[ObjectModel, ...], options: SolveOptions
) -> str:
    """Fingerprint of what, beside the reading, decides the answer."""
    context: dict[str, Any] = {
        "hand": hand_fp,
        "objects": [object_to_dict(o) for o in objects],
        "options": options.fingerprint_fields(),
        "solver": graspose.SOLVER_VERSION,
        "memory": ENTRY_SCHEMA_VERSION,
    }
    if any(o.section is not None for o in objects):
        # a 3-D part's slices: the mesh and the grasp height decide the full poses even
        # where the slice is the same (a prism on its side is cut in one rectangle anywhere)
        context["sections"] = [_section_key(o.section) for o in objects]
    return fingerprint(context)


def _section_key(section: FaceSection | None) -> dict[str, Any] | None:
    if section is None:
        return None
    return {"mesh": section.mesh_hash, "face": section.face, "height": section.height}


def memory_key(req: PoseRequest, cell: Cell) -> MemoryKey:
    """The key of ``req``'s answer in ``cell``'s namespace of the request's hand."""
    hand_fp = hand_fingerprint(req.hand)
    ns = cell.namespace(hand_fp)
    ctx = context_fingerprint(hand_fp, req.objects, req.options)
    r = req.reading
    flags = [r.torque_flags, r.link_contacts, r.palm_contact]
    return MemoryKey(namespace=ns, context=ctx, key=exact_key(ns, ctx, flags, r.joint_angles))


def entry_from_result(key: MemoryKey, result: SolveResult) -> MemoryEntry | None:
    """The entry to store for a fresh result, or ``None`` when it should not be stored.

    Only complete results are stored (a search cut by its budget proves nothing), with
    their :class:`AnswerBasis`; an empty basis is the entry of an empty answer.  A basis
    of more than :data:`~memory_store.codec.MAX_TRIPLES` triples is not stored.
    """
    basis = result.basis
    if not result.complete or basis is None:
        return None
    if sum(len(i.triples) for i in basis.verified) > MAX_TRIPLES:
        return None
    verified = tuple(
        StoredConfiguration(
            i.object_id,
            tuple(contact_to_dict(c) for c in sorted(i.contacts, key=contact_key)),
            tuple(_triple_dict(t) for t in i.triples),
        )
        for i in basis.verified
    )
    return MemoryEntry(context=key.context, verified=verified, complete=True, created=time.time())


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
    return AnswerBasis(verified)


def holds(stored: AnswerBasis, result: SolveResult) -> bool:
    """Whether a re-solve of ``stored`` for its own reading may answer it: exactly the stored
    configurations verified again (``docs/memory.md``, "The on-demand memory").  The solver
    is deterministic, so this fails only for an entry some other writer put there."""
    return result.basis is not None and result.basis.configurations() == stored.configurations()


@dataclass(frozen=True, eq=False)
class _Kept:
    """One kept answer and its namespace (compared by identity: a body's tie holds it)."""

    namespace: str
    result: SolveResult


class LocalAnswers:
    """This replica's recent complete answers, by exact reading and the request's options
    (all but the deadline).

    The solver is deterministic, so the answer to the same hand, objects, options and reading
    is the same answer: kept in process it is served as it is, with no re-solve and no store
    round trip.  The shared store's entry (re-solved by any replica) stays the answer of every
    other replica.  A bounded LRU; a cleared namespace drops its answers here too.

    A body seen before can skip parsing too: :meth:`keep_encoded` ties a body's key (a digest
    of the caller, the interface and the bytes) to a kept answer and the bytes that answer was
    sent as, and :meth:`tie` finds them again while that very answer is kept.
    """

    def __init__(self, max_entries: int) -> None:
        self.max_entries = max_entries
        self._answers: OrderedDict[tuple[str, SolveOptions], _Kept] = OrderedDict()
        self._bodies: OrderedDict[
            bytes, tuple[tuple[str, SolveOptions], _Kept, bytes, tuple[Any, ...]]
        ] = OrderedDict()

    def __len__(self) -> int:
        return len(self._answers)

    def get(self, key: MemoryKey, options: SolveOptions) -> SolveResult | None:
        """A copy of the kept answer (``source`` ``memory``), or ``None``."""
        where = _where(key, options)
        found = self._answers.get(where)
        if found is None:
            return None
        self._answers.move_to_end(where)
        return copy_result(found.result, source="memory")

    def put(self, key: MemoryKey, options: SolveOptions, result: SolveResult) -> None:
        """Keep a complete answer (an incomplete one says only what a budget allowed)."""
        if self.max_entries == 0 or not result.complete:
            return
        where = _where(key, options)
        self._answers[where] = _Kept(key.namespace, copy_result(result))
        self._answers.move_to_end(where)
        while len(self._answers) > self.max_entries:
            self._answers.popitem(last=False)

    def keep_encoded(
        self,
        body_key: bytes,
        key: MemoryKey,
        options: SolveOptions,
        encoded: bytes,
        references: tuple[Any, ...] = (),
    ) -> None:
        """Tie ``body_key`` to the answer kept under ``key`` and ``options``, which a request
        of that body was just answered with (``source`` ``memory``), sent as ``encoded``;
        ``references`` are what else the answer depended on, for the caller to check again
        (the registered models the body named).  Nothing is tied when no such answer is
        kept."""
        where = _where(key, options)
        found = self._answers.get(where)
        if found is None:
            return
        self._bodies[body_key] = (where, found, encoded, references)
        self._bodies.move_to_end(body_key)
        while len(self._bodies) > self.max_entries:
            self._bodies.popitem(last=False)

    def tie(self, body_key: bytes) -> tuple[bytes, tuple[Any, ...]] | None:
        """The bytes and references tied to ``body_key`` by :meth:`keep_encoded`, while the
        answer they encode is still the one kept (not evicted, cleared or kept anew since);
        else ``None``."""
        found = self._bodies.get(body_key)
        if found is None:
            return None
        where, kept, encoded, references = found
        if self._answers.get(where) is not kept:
            del self._bodies[body_key]
            return None
        self._answers.move_to_end(where)
        self._bodies.move_to_end(body_key)
        return encoded, references

    def clear_namespace(self, namespace: str) -> int:
        """Drop the answers of one namespace; how many."""
        gone = [k for k, kept in self._answers.items() if kept.namespace == namespace]
        for k in gone:
            del self._answers[k]
        return len(gone)


def _where(key: MemoryKey, options: SolveOptions) -> tuple[str, SolveOptions]:
    """Where a kept answer lives: the exact key and the options but the deadline.

    Only complete answers are kept, and a search that completes finds the same answer within
    any deadline, so a request that gives another deadline (a gRPC call's own deadline caps
    it) is the same question.
    """
    if options.deadline_ms != _DEFAULT_DEADLINE_MS:
        options = dataclasses.replace(options, deadline_ms=_DEFAULT_DEADLINE_MS)
    return key.key, options


_DEFAULT_DEADLINE_MS = SolveOptions().deadline_ms


def copy_result(result: SolveResult, **changes: Any) -> SolveResult:
    """A copy of ``result`` whose lists and stats its receiver may change freely (one answer
    handed to several requests: kept answers, a shared in-flight solve)."""
    return dataclasses.replace(
        result,
        candidates=list(result.candidates),
        stats=dataclasses.replace(result.stats),
        warnings=list(result.warnings),
        disambiguation=list(result.disambiguation),
        **changes,
    )
