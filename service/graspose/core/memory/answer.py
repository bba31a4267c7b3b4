"""Answers from a precomputed object-space memory (Siegel 1991, §4.4).

:func:`precomputed_answer` looks the query's hand shape up, orders the bucket's entries by
their distance in joint space to the query, and re-solves the best entries' contact triples
exactly for the query's joint angles with :func:`~graspose.core.solver.resolve.resolve` (so
every answer passes the same verification as a fresh solve).  Entries without a determinate
triple (fewer than three independent contacts) are answered with their stored pose, verified
directly.  Such answers are approximate (:data:`APPROXIMATE`): the memory cannot show that
no other pose is consistent.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.memory.grid import GridEntry
from graspose.core.memory.precomputed import ObjectSpaceMemory
from graspose.core.model import (
    Candidate,
    GraspReading,
    Hand,
    ObjectModel,
    SolveOptions,
    SolveResult,
    SolveStats,
    Triple,
)
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import describe_pose, rank_answer
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses

FloatArray = NDArray[np.float64]
#: Most entries re-solved per answer (the best-matching ones).
MAX_ENTRIES_RESOLVED = 48


def _hand_matches(a: Hand, b: Hand) -> bool:
    return a == b


#: The warning every object-space memory answer carries: its poses are verified, but the
#: memory does not show that no other pose is consistent.
APPROXIMATE = (
    "approximate: every pose is verified, but the memory cannot show that no other pose is "
    "consistent (complete is false); use mode memory or exact for a complete answer"
)


def precomputed_answer(
    memory: ObjectSpaceMemory,
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
    max_entries: int = MAX_ENTRIES_RESOLVED,
) -> SolveResult:
    """The best-matching memory entries, re-solved exactly for the query and verified.

    Scales are tried finest first; at each, the distinct generating triples of the bucket's
    entries (closest hand shapes first, at most ``max_entries``) are re-solved by
    :func:`~graspose.core.solver.resolve.resolve`; entries without a triple contribute their stored
    pose if it verifies against the query.  When no bucket yields a verified pose, the
    ``8 * max_entries`` entries nearest in joint space (any bucket, compatible flags) are
    tried the same way.  The first attempt that yields a verified pose answers.  ``source`` is
    ``"precomputed"``.  Every pose returned is verified, but the grid's entries need not hold
    every interpretation of this reading, so ``complete`` is always false and the warnings
    say the answer is approximate (:data:`APPROXIMATE`); ``mode: memory`` or ``exact`` gives a
    complete answer.

    Raises
    ------
    InvalidInputError
        When ``hand`` is not the hand the memory was built for.
    """
    t0 = time.perf_counter()
    if not _hand_matches(hand, memory.hand):
        raise InvalidInputError("hand", "is not the hand this precomputed memory was built for")
    known = {o.id: o for o in memory.objects}
    wanted = [o for o in objects if o.id in known and o.vertices == known[o.id].vertices]
    warnings = [
        f"object {o.id!r} is not in the precomputed memory" for o in objects if o not in wanted
    ]
    stats = SolveStats()
    tol = tolerances_for(hand, options.joint_noise)
    ctx = None
    ids = [o.id for o in wanted]
    tries: list[tuple[str, list[GridEntry]]] = [
        (f"bucket width {memory.scales[level]} rad", entries)
        for level, entries in memory.lookup_levels(reading, ids)
    ]
    tries.append(("nearest entries in joint space", memory.nearest(reading, ids, 8 * max_entries)))
    for label, entries in tries:
        if not entries:
            continue
        triples = _unique([(e.object_id, e.triple) for e in entries if e.triple is not None])
        triples = triples[:max_entries]
        loose = [e for e in entries[:max_entries] if e.triple is None]
        candidates: list[Candidate] = []
        if triples:
            solved = resolve(hand, wanted, reading, options, triples)
            stats.generated_poses += solved.stats.generated_poses
            candidates.extend(solved.candidates)
        if loose:
            if ctx is None:
                ctx = make_context(hand, reading, tol, closing=options.closing_for(hand))
            geo = hand_geometry(hand, reading.joint_angles)
            for e in loose:
                obj = known[e.object_id]
                verts = obj.vertex_array
                pose = e.pose.as_array()
                stats.generated_poses += 1
                if not verify_poses(ctx, verts, pose[None])[0]:
                    continue
                eps = max(tol.distance, 1e-6 * hand.scale)
                if any(
                    c.object_id == obj.id and pose_equivalent(obj, c.pose, e.pose, eps)
                    for c in candidates
                ):
                    continue
                contacts, score = describe_pose(geo, verts, pose, tol)
                candidates.append(Candidate(obj.id, e.pose, round(score, 6), contacts, None))
        if candidates:
            stats.verified_poses = len(candidates)
            result = SolveResult(
                candidates=candidates,
                complete=False,
                stats=stats,
                source="precomputed",
                warnings=[*warnings, f"answered from {label}", APPROXIMATE],
            )
            rank_answer(result, hand, objects, reading, options)  # re-solved or looked up
            stats.solve_ms = (time.perf_counter() - t0) * 1000.0
            return result
    stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return SolveResult(
        candidates=[],
        complete=False,
        stats=stats,
        source="precomputed",
        warnings=[*warnings, "no precomputed entry matches this hand shape"],
    )


def _unique(items: list[tuple[str, Triple]]) -> list[tuple[str, Triple]]:
    seen: set[tuple[str, Triple]] = set()
    out = []
    for item in items:
        if item not in seen:
            seen.add(item)
            out.append(item)
    return out


def find_memory(memories: Iterable[ObjectSpaceMemory], hand: Hand) -> ObjectSpaceMemory | None:
    """The first memory built for ``hand`` (the application keeps one per hand / support)."""
    for m in memories:
        if _hand_matches(m.hand, hand):
            return m
    return None
