"""The constraint-based pose solver: search, generate, verify, rank (docs/solver.md).

:func:`solve` runs the interpretation-tree search for every object model of
the request (small-set recognition) and returns every verified pose, best
first.  :func:`resolve` re-solves stored contact triples exactly for new joint
angles (the memory's hit path) through the same verification.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import (
    HandGeometry,
    frozen_hand,
    hand_arrays,
    hand_geometry,
    norm2,
)
from graspose.core.geometry.planar import (
    PolygonArrays,
    placed_polygons,
    polygon_arrays,
    world_from_object,
)
from graspose.core.memo import IdentityMemo
from graspose.core.model import (
    AnswerBasis,
    Candidate,
    ClosingStrategy,
    Contact,
    FaceSet,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    Prior,
    SolveOptions,
    SolveResult,
    SolveStats,
    basis_of,
    contact_key,
)
from graspose.core.simulation.grasp import contact_factor, contacts_with_gaps
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.covariance import contact_jacobians, pose_covariance
from graspose.core.solver.disambiguation import advise
from graspose.core.solver.faces import expand_images, name_parts
from graspose.core.solver.hypotheses import (
    VE,
    HandPoints,
    Hypotheses,
    build_hypotheses,
    consistent_triples,
    corner_points,
    hand_points,
    pair_consistency,
)
from graspose.core.solver.likelihood import RankingContext, rank_candidates, ranking_context
from graspose.core.solver.placement import (
    place_triples,
)
from graspose.core.solver.verify import (
    Tolerances,
    VerifyContext,
    make_context,
    tolerances_for,
    verify_placed,
    verify_polygons,
    verify_poses,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Consistent pairs expanded between deadline checks.
_CHUNK_PAIRS = 4000
#: Triples placed between two deadline checks (about 60 ms of work).
_CHUNK_TRIPLES = 4096
#: Most raw placements kept for verification per object (beyond: complete=false).
_MAX_PLACEMENTS = 200_000
#: Most hypotheses of one object the pairwise test takes on: its table is N x N, so past
#: this (about 1 s and a few hundred MB at 3000) the object is skipped and the answer is
#: ``complete: false``.  The example requests make 30-200 (faces auto) and 100-650 (all).
MAX_PAIRWISE_HYPOTHESES = 3000
#: Verification may run this share of the budget past the search's deadline (the gRPC
#: servicer keeps 10 % of the call's deadline for verifying and packing).
VERIFY_GRACE = 0.05
#: ``full_tree_paths`` saturates here (a 64-gon in an 8 x 8-link hand passes 1e308).
_MAX_TREE_PATHS = 1e300
#: Arrays up to this size take plain-Python paths (numpy's per-call overhead dominates).
_SMALL = 64


@dataclass
class ObjectSearch:
    """Per-object search state."""

    obj: ObjectModel
    vertices: FloatArray
    hyps: Hypotheses
    poses: list[FloatArray]
    triples: list[IntArray]
    shape: PolygonArrays | None = None


@dataclass
class RequestState:
    """What one (hand, reading, joint noise) needs before any object: computed once.

    Attributes
    ----------
    hand, reading : Hand, GraspReading
    joint_noise : float
    closing : str
        The closing strategy verification assumes.
    tol : Tolerances
    geo : HandGeometry
        The hand at the reading's joint angles.
    ctx : VerifyContext
    """

    hand: Hand
    reading: GraspReading
    joint_noise: float
    closing: ClosingStrategy
    tol: Tolerances
    geo: HandGeometry
    ctx: VerifyContext
    _points: HandPoints | None = None
    _corner_points: dict[tuple[int, int], int] | None = None
    _factor: FloatArray | None = None

    def points(self) -> HandPoints:
        """Every distinct body corner of the hand (none left out as buried)."""
        if self._points is None:
            self._points = hand_points(self.geo, math.inf)
        return self._points

    def contact_factor(self) -> FloatArray:
        """:func:`~graspose.core.simulation.grasp.contact_factor` of :attr:`geo`."""
        if self._factor is None:
            self._factor = contact_factor(self.geo)
        return self._factor

    def corner_points(self) -> dict[tuple[int, int], int]:
        """:func:`~graspose.core.solver.hypotheses.corner_points` of :meth:`points`."""
        if self._corner_points is None:
            self._corner_points = corner_points(self.geo, self.points())
        return self._corner_points


#: Recent request states, by their (hand, reading) objects (:class:`IdentityMemo`).
_STATES: IdentityMemo[RequestState] = IdentityMemo(8)


def request_state(
    hand: Hand, reading: GraspReading, joint_noise: float, closing: ClosingStrategy
) -> RequestState:
    """The :class:`RequestState` of a request, memoised per (hand, reading) object.

    Hands and readings are frozen and built of tuples, so everything derived from one pair
    of objects stays valid.  A memory lookup re-solves the entries of several bucket scales
    for one request, and a miss solves it: all share the state.
    """
    hit = _STATES.get((hand, reading), (joint_noise, closing))
    if hit is not None:
        return hit
    tol = tolerances_for(hand, joint_noise)
    geo = hand_geometry(hand, reading.joint_angles)
    state = RequestState(
        hand=hand,
        reading=reading,
        joint_noise=joint_noise,
        closing=closing,
        tol=tol,
        geo=geo,
        ctx=make_context(hand, reading, tol, geo, closing),
    )
    if frozen_hand(hand) and _immutable(reading):
        _STATES.put((hand, reading), (joint_noise, closing), state)
    return state


def _immutable(reading: GraspReading) -> bool:
    """Whether a reading is built of tuples all the way down (so it cannot change)."""
    rows = [reading.joint_angles, reading.torque_flags]
    if reading.link_contacts is not None:
        rows.append(reading.link_contacts)
    return all(isinstance(r, tuple) and all(isinstance(x, tuple) for x in r) for r in rows)


#: Polygon arrays of recently seen object models (objects are immutable).
_SHAPES: IdentityMemo[PolygonArrays] = IdentityMemo(64)


def object_shape(obj: ObjectModel) -> PolygonArrays:
    """The :class:`PolygonArrays` of an object model, memoised per object."""
    hit = _SHAPES.get((obj,))
    if hit is not None:
        return hit
    shape = polygon_arrays(obj.vertex_array)
    if isinstance(obj.vertices, tuple) and all(isinstance(v, tuple) for v in obj.vertices):
        _SHAPES.put((obj,), None, shape)
    return shape


def anchor_bodies(hand: Hand, geo: HandGeometry, reading: GraspReading) -> set[int]:
    """One hand body known to touch the object, as a set (empty when none is known).

    The last link of a finger whose last joint stopped on the object must touch
    it (nothing moves after that joint stops); so must any link or the palm
    flagged by binary contact sensing.  One body suffices: every determinate
    contact set contains an independent triple through any of its contacts.
    """
    for f, finger in enumerate(hand.fingers):
        if reading.torque_flags[f][finger.n_joints - 1] is True:
            return {int(geo.finger_bodies[f][-1])}
    if reading.link_contacts is not None:
        for f, row in enumerate(reading.link_contacts):
            for j, flag in enumerate(row):
                if flag is True:
                    return {int(geo.finger_bodies[f][j])}
    if reading.palm_contact is True:
        return {0}
    return set()


def orientation_slack(joint_noise: float) -> float:
    """Widening (rad) of each contact's admissible orientations at declared noise."""
    return 0.02 + 6.0 * joint_noise


def full_tree_paths(n_faces: int, n_vertices: int, n_points: int, n_edges: int) -> float:
    """Size of the fully expanded tree, ``(faces+1)^vertices * (edges+1)^points``.

    Saturates at ``1e300`` so that it stays a finite number (JSON has no infinity).
    """
    log_size = n_vertices * math.log(n_faces + 1) + n_points * math.log(n_edges + 1)
    return _MAX_TREE_PATHS if log_size >= math.log(_MAX_TREE_PATHS) else math.exp(log_size)


def solve(
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
) -> SolveResult:
    """Every pose of every object consistent with the hand shape, best first.

    Parameters
    ----------
    hand : Hand
    objects : sequence of ObjectModel
        The candidate set (small-set recognition).
    reading : GraspReading
        Joint angles and flags, already validated against ``hand``.
    options : SolveOptions

    Returns
    -------
    SolveResult
        ``complete`` is false when the node budget or the deadline cut the search.
    """
    t0 = time.perf_counter()
    deadline = t0 + options.deadline_ms / 1000.0
    bare = without_sensing(reading)

    def searched(faces: FaceSet) -> SolveResult:
        found = _search(hand, objects, reading, options, faces, deadline)
        if bare is not reading:
            # the contact flags rule out a family's ends, not the poses between them: search
            # without them too, and add the families that agree inside
            unsensed = _search(hand, objects, bare, options, faces, deadline)
            add_sensed_families(found, unsensed.candidates, hand, objects, reading, options)
            found.basis = joined_bases(found.basis, unsensed.basis)
            found.complete = found.complete and unsensed.complete
        return found

    if options.faces != "auto":
        result = searched(options.faces)
    else:
        result = searched("inner")
        if not result.candidates and result.complete:
            wide = searched("all")
            wide.stats = _add_stats(result.stats, wide.stats)
            result = wide
    rank_answer(result, hand, objects, reading, options, deadline=deadline)
    result.stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return result


#: Poses tried along each family of poses, for one that agrees with the contact sensing.
SENSING_SAMPLES = 48


#: Recent readings without their contact flags, by the sensed reading object: the search,
#: add_sensed_families and a memory hit's re-solve then share one object, and its state.
_BARE: IdentityMemo[GraspReading] = IdentityMemo(8)


def without_sensing(reading: GraspReading) -> GraspReading:
    """``reading`` without its link and palm contact flags (itself when it has none); the
    same object for the same reading object."""
    if reading.link_contacts is None and reading.palm_contact is None:
        return reading
    bare = _BARE.get((reading,))
    if bare is None:
        bare = replace(reading, link_contacts=None, palm_contact=None)
        _BARE.put((reading,), None, bare)
    return bare


def joined_bases(a: AnswerBasis | None, b: AnswerBasis | None) -> AnswerBasis | None:
    """What a sensed answer rests on: its own placements' and the unsensed search's (whose
    families it may have added); None when either is unknown."""
    if a is None or b is None:
        return None
    return AnswerBasis(a.verified + b.verified)


def add_sensed_families(
    result: SolveResult,
    unsensed: Sequence[Candidate],
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
) -> None:
    """Add to ``result`` (verified with ``reading``'s contact flags) the families of poses
    that only a search without the flags finds, in place.

    A grasp with two contacts leaves a family of poses, and the search finds it at its ends,
    where a third contact (the palm, another link) closes the curve.  A sensed reading that
    says that body is not touched rules out the ends, not the poses between them.  Each
    family of the ``unsensed`` candidates (traced without the flags) whose own candidate
    does not agree is sampled, and the middle one of its samples that agree becomes a
    candidate, unless it lies next to one ``result`` has; :func:`rank_answer` then traces its
    family again with the flags.  Without this, most sensed two-contact grasps had no
    candidate.
    """
    if not unsensed:
        return
    closing = options.closing_for(hand)
    rc = _ranking_of(hand, without_sensing(reading), options, None, SENSING_SAMPLES)
    sensed = request_state(hand, reading, options.joint_noise, closing)
    by_id = {o.id: o for o in objects}

    def agree(obj: ObjectModel, poses: list[Pose]) -> BoolArray:
        return verify_poses(sensed.ctx, obj.vertex_array, np.array([p.as_array() for p in poses]))

    with np.errstate(all="ignore"):
        ranked, _, _ = rank_candidates(rc, objects, list(unsensed))
    added = 0
    for c in ranked:
        if c.family is None or not c.family.samples or agree(by_id[c.object_id], [c.pose])[0]:
            continue  # an isolated pose, or one the sensed search verifies itself
        obj = by_id[c.object_id]
        samples = list(c.family.samples)
        ok = np.flatnonzero(agree(obj, samples))
        if not ok.size:
            continue
        pose = samples[int(ok[ok.size // 2])]
        # samples next to a kept candidate agree with it to the tolerance: it answers them
        spacing = sum(b.length for b in c.family.branches) / max(len(samples) - 1, 1)
        near = 1.5 * spacing + sensed.tol.distance
        if any(
            k.object_id == c.object_id and pose_equivalent(obj, k.pose, pose, near)
            for k in result.candidates
        ):
            continue
        contacts, _ = describe_pose(sensed.geo, obj.vertex_array, pose.as_array(), sensed.tol)
        result.candidates.append(replace(c, pose=pose, contacts=contacts, family=None))
        added += 1
    result.stats.verified_poses += added


def _ranking_of(
    hand: Hand,
    reading: GraspReading,
    options: SolveOptions,
    prior: Prior | None,
    family_samples: int,
) -> RankingContext:
    """The ranking context of ``reading`` at the declared noise, with its noise-floor twin
    (both request states memoised)."""
    closing = options.closing_for(hand)
    state = request_state(hand, reading, options.joint_noise, closing)
    floor = request_state(hand, reading, 0.0, closing)
    return ranking_context(
        hand,
        reading,
        state.tol,
        state.geo,
        state.ctx,
        closing,
        prior,
        family_samples,
        exact=(floor.tol, floor.ctx),
    )


def rank_answer(
    result: SolveResult,
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
    deadline: float = math.inf,
) -> None:
    """Give ``result``'s candidates their probabilities, families and determinacy, best
    first, and keep at most ``options.max_candidates`` (the probabilities are shares of
    every verified pose, so a cut answer's sum to less than 1).

    ``deadline`` (``time.perf_counter()`` seconds): no re-grasp advice is simulated after
    it (the other advice is geometry, about a millisecond)."""
    rc = _ranking_of(hand, reading, options, options.prior, options.family_samples)
    ranked, determinate, warnings = rank_candidates(rc, objects, result.candidates)
    result.candidates = ranked[: options.max_candidates]
    result.determinate = determinate
    result.warnings.extend(warnings)
    # a 3-D part's slices: each distinct placement of the part is a candidate of its own
    expand_images(result, objects, hand.scale, options.max_candidates)
    if result.ambiguous and options.disambiguation != "none":
        result.disambiguation = advise(
            hand,
            objects,
            reading,
            rc.tol,
            rc.geo,
            result.candidates,
            kind=options.disambiguation,
            deadline=deadline,
        )
    name_parts(result, objects)


def _add_stats(a: SolveStats, b: SolveStats) -> SolveStats:
    return SolveStats(
        expanded_nodes=a.expanded_nodes + b.expanded_nodes,
        expanded_paths=a.expanded_paths + b.expanded_paths,
        generated_poses=a.generated_poses + b.generated_poses,
        verified_poses=a.verified_poses + b.verified_poses,
        full_tree_paths=max(a.full_tree_paths, b.full_tree_paths),
        hypotheses=a.hypotheses + b.hypotheses,
    )


def _search(
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
    faces: FaceSet,
    deadline: float,
) -> SolveResult:
    """One interpretation-tree search over the given hand faces."""
    state = request_state(hand, reading, options.joint_noise, options.closing_for(hand))
    tol, geo, ctx = state.tol, state.geo, state.ctx
    anchors = anchor_bodies(hand, geo, reading)
    stats = SolveStats()
    complete = True
    searches: list[ObjectSearch] = []
    for obj in objects:
        if time.perf_counter() > deadline:  # building the tables is part of the budget
            complete = False
            break
        verts = obj.vertex_array
        hyps, pts = build_hypotheses(
            geo, verts, faces, anchors, tol.distance, orientation_slack(options.joint_noise)
        )
        n_faces = geo.n_bodies * (4 if faces == "all" else 1)
        stats.full_tree_paths = min(
            _MAX_TREE_PATHS,
            stats.full_tree_paths
            + full_tree_paths(n_faces, verts.shape[0], int(pts.position.shape[0]), verts.shape[0]),
        )
        stats.hypotheses += hyps.size
        searches.append(ObjectSearch(obj, verts, hyps, [], []))

    for search in searches:
        hyps = search.hyps
        if hyps.size < 3:
            continue
        if hyps.size > MAX_PAIRWISE_HYPOTHESES:
            complete = False
            continue  # other (smaller) objects may still be searched within the budget
        if time.perf_counter() > deadline:
            complete = False
            break
        adj = pair_consistency(hyps, slack=2.0 * tol.distance)
        start = 0
        n_generated = 0
        cut = False
        stop = hyps.n_anchor if hyps.n_anchor > 0 else hyps.size
        stats.expanded_nodes += stop
        while start < stop:
            if time.perf_counter() > deadline or stats.expanded_nodes >= options.max_nodes:
                cut = True
                break
            triples, start, pairs = consistent_triples(
                adj, hyps.theta_mask, hyps.n_anchor, start, _CHUNK_PAIRS
            )
            stats.expanded_nodes += pairs + triples.shape[0]
            stats.expanded_paths += triples.shape[0]
            # One chunk of pairs can hold tens of thousands of triples: place them in
            # slices, checking the deadline between slices.
            for lo in range(0, triples.shape[0], _CHUNK_TRIPLES):
                if lo > 0 and time.perf_counter() > deadline:
                    cut = True
                    break
                part = triples[lo : lo + _CHUNK_TRIPLES]
                slack = orientation_slack(options.joint_noise)
                poses, which = place_triples(hyps, part, tol, slack)
                search.poses.append(poses)
                search.triples.append(part[which])
                n_generated += poses.shape[0]
                if n_generated > _MAX_PLACEMENTS:
                    cut = True
                    break
            if cut:
                break
        if cut:
            complete = False
            break

    candidates: list[Candidate] = []
    # Verification may run a little past the search's deadline (the callers keep a margin for
    # it); past that, what is left unverified is dropped and the answer is incomplete.
    verify_until = deadline + VERIFY_GRACE * options.deadline_ms / 1000.0
    for search in searches:
        if not search.poses:
            continue
        poses = np.concatenate(search.poses)
        triples = np.concatenate(search.triples)
        stats.generated_poses += poses.shape[0]
        found = verify_and_rank(search, poses, triples, ctx, geo, tol, deadline=verify_until)
        stats.verified_poses += len(found)
        candidates.extend(found)
    if time.perf_counter() > verify_until:
        complete = False
    return SolveResult(
        candidates=candidates,  # every verified pose: :func:`rank_answer` ranks and cuts
        complete=complete,
        stats=stats,
        # a memory entry (docs/memory.md): what a re-solve of this reading must find again
        basis=basis_of(candidates, objects) if complete and options.mode == "memory" else None,
    )


def _unique_rows(poses: FloatArray, resolution: FloatArray) -> IntArray:
    """Indices of the first pose in each grid cell of size ``resolution`` (3,)."""
    if poses.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.round(poses / resolution).astype(np.int64)
    if keys.shape[0] <= _SMALL:  # a dict beats a sort on a few rows
        seen: dict[tuple[int, ...], int] = {}
        for i, key in enumerate(keys.tolist()):
            seen.setdefault(tuple(key), i)
        return np.array(list(seen.values()), dtype=np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first).astype(np.int64)


def hypothesis_residuals(hyps: Hypotheses, pose: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Row residuals (N,) of every hypothesis at ``pose`` and its segment parameter (N,)."""
    th = pose[2]
    c, s = math.cos(th), math.sin(th)
    vals = hyps.rows[..., 0] + hyps.rows[..., 1] * c + hyps.rows[..., 2] * s  # (N, 3)
    res = vals[:, 0] * pose[0] + vals[:, 1] * pose[1] - vals[:, 2]
    p = hyps.feature
    vx = c * p[:, 0] - s * p[:, 1] + pose[0]
    vy = s * p[:, 0] + c * p[:, 1] + pose[1]
    dx, dy = p[:, 0] - pose[0], p[:, 1] - pose[1]
    ox, oy = c * dx + s * dy, -s * dx + c * dy
    is_ve = hyps.kind == VE
    qx = np.where(is_ve, vx, ox)
    qy = np.where(is_ve, vy, oy)
    seg = hyps.seg_b - hyps.seg_a
    u = ((qx - hyps.seg_a[:, 0]) * seg[:, 0] + (qy - hyps.seg_a[:, 1]) * seg[:, 1]) / np.sum(
        seg * seg, axis=-1
    )
    return np.asarray(res), np.asarray(u)


def refine_pose(hyps: Hypotheses, members: IntArray, pose: FloatArray) -> FloatArray:
    """Gauss-Newton least squares of the contacts ``members`` from ``pose`` (3,)."""
    x = pose.astype(float).copy()
    rows = hyps.rows[members]
    for _ in range(4):
        c, s = math.cos(x[2]), math.sin(x[2])
        vals = rows[..., 0] + rows[..., 1] * c + rows[..., 2] * s  # (M, 3)
        dvals = -rows[..., 1] * s + rows[..., 2] * c
        r = vals[:, 0] * x[0] + vals[:, 1] * x[1] - vals[:, 2]
        J = np.stack(
            [vals[:, 0], vals[:, 1], dvals[:, 0] * x[0] + dvals[:, 1] * x[1] - dvals[:, 2]], axis=1
        )
        step, *_ = np.linalg.lstsq(J, -r, rcond=1e-10)
        x += step
        if np.max(np.abs(step)) < 1e-13:
            break
    return x


def verify_and_rank(
    search: ObjectSearch,
    poses: FloatArray,
    triples: IntArray,
    ctx: VerifyContext,
    geo: HandGeometry,
    tol: Tolerances,
    factor: FloatArray | None = None,
    deadline: float = math.inf,
) -> list[Candidate]:
    """Verify placements, merge equivalent ones, pick and score one pose per group.

    ``factor``: :func:`~graspose.core.simulation.grasp.contact_factor` of ``geo``, if known;
    ``deadline``: placements still unverified then are dropped (:func:`verify_polygons`).

    The placements that verify are put in a canonical order (by the contacts of their
    triples, then the pose), and only the first in each cell of the tolerance grid is kept.
    Neither this nor the groups then depend on the order the triples came in, or on
    placements that failed: a memory hit, which re-solves only the stored answer's triples
    and in another order, answers the same candidates as the search (``docs/memory.md``).

    Placements that put the object on the same points (within the tolerance)
    form one group: the same contacts seen through different triples, or the
    symmetric poses of a symmetric object.  A group's *support* is the union
    of its triples' hypotheses; its pose is the member that fits the support
    best, refined by least squares over the support when the joint noise is
    not zero.
    """
    scale = hand_arrays(ctx.hand).scale
    res_xy = max(tol.distance, 1e-7 * scale)
    polygons = world_from_object(search.vertices, poses)  # (P, V, 2)
    placed = placed_polygons(polygons) if poses.shape[0] <= _SMALL else None
    if placed is not None:
        ok = verify_placed(ctx, placed)
    else:
        ok = verify_polygons(ctx, polygons, deadline)
    kept = ok.ravel().nonzero()[0]
    describe = search.hyps.contact
    if kept.size > 1:
        memo: dict[int, tuple[Any, ...]] = {}

        def key(h: int) -> tuple[Any, ...]:
            k = memo.get(h)
            if k is None:
                k = memo[h] = contact_key(describe(h, geo))
            return k

        rows, kept_triples = poses[kept].tolist(), triples[kept].tolist()
        order = sorted(range(kept.size), key=lambda j: ([key(h) for h in kept_triples[j]], rows[j]))
        kept = kept[order]
        kept = kept[_unique_rows(poses[kept], np.array([res_xy, res_xy, res_xy / scale]))]
        poses, triples, polygons = poses[kept], triples[kept], polygons[kept]
    elif kept.size < ok.size:
        poses, triples, polygons = poses[ok], triples[ok], polygons[ok]
    n_v = search.vertices.shape[0]
    noisy = tol.distance > 1e-6 * scale
    found: list[
        tuple[FloatArray, float, tuple[Contact, ...], IntArray, IntArray, FloatArray, IntArray]
    ] = []
    eps = max(0.5 * tol.distance, 1e-6 * scale)
    mids = search.shape.mids if search.shape is not None else None
    for group in _group_equivalent(search.vertices, poses, eps, mids):
        if group.size > 1 or noisy:
            members = triples[group].ravel()
            if members.size <= _SMALL:
                support = np.array(sorted(set(members.tolist())), dtype=np.int64)
            else:
                support = np.unique(members)
        if group.size == 1:  # argmin of one fit
            best_i = int(group[0])
        else:
            fits = np.array([_rms(search.hyps, support, poses[g], tol) for g in group])
            # Of the members that fit best, the one turned least (then the first in the
            # canonical order): a tie (a symmetric part's images, exact data) must not go
            # by the fits' last bits or by the order the roots came in.
            tied = group[fits <= fits.min() + 1e-9 * scale]
            turn = np.abs(np.remainder(poses[tied, 2] + np.pi, 2 * np.pi) - np.pi)
            best_i = int(tied[int(np.argmin(np.round(turn, 9)))])
        pose = poses[best_i]
        polygon = polygons[best_i]
        edges = features = None
        if placed is not None:  # the placed polygon's edge data, from verification
            k = int(kept[best_i])
            rows = slice(k * n_v, (k + 1) * n_v)
            edges = (placed.nxt[k], placed.normals[k], placed.normal_dot_start[rows])
            if factor is not None:
                features = (placed.features[rows], factor)
        fitted = triples[best_i]  # the hypotheses the pose was computed from
        if noisy:
            refined = _robust_refine(search.hyps, support, pose, tol)
            if refined is not None:
                moved = world_from_object(search.vertices, refined[0])
                if verify_polygons(ctx, moved[None])[0]:
                    pose, polygon, edges, features = refined[0], moved, None, None
                    fitted = refined[1]
        contacts, score = _describe_polygon(geo, polygon, tol, edges, features)
        # Under noise the group's other interpretations of the same touch may be the one the
        # truth follows: their spread around the pose joins its covariance (without noise they
        # differ by float error only). Symmetric images of the pose (the same points through
        # other vertices) are the same placement: only members near it vertex by vertex count.
        spread = np.zeros((0, 3))
        if noisy and group.size > 1:
            same = np.max(norm2(polygons[group] - polygon[None]), axis=1) <= 2.0 * eps
            spread = poses[group[same]] - pose
            spread[:, 2] = (spread[:, 2] + math.pi) % (2 * math.pi) - math.pi
        found.append((pose, score, contacts, triples[best_i], fitted, spread, triples[group]))
    found.sort(key=lambda f: -f[1])
    out = []
    for pose, score, contacts, triple, fitted, spread, members in found:
        # the covariance of the estimate: the contacts it was fitted to carry the noise
        used = [describe(int(h), geo) for h in fitted.tolist()]
        jac = contact_jacobians(ctx.hand, geo, search.vertices, pose, used)
        cov = pose_covariance(jac, tol.sigma, scale)
        if cov is not None:
            cov = cov + spread.T @ spread
        out.append(
            Candidate(
                object_id=search.obj.id,
                pose=Pose(float(pose[0]), float(pose[1]), _wrap(float(pose[2]))),
                score=round(score, 6),
                contacts=contacts,
                triple=(
                    describe(int(triple[0]), geo),
                    describe(int(triple[1]), geo),
                    describe(int(triple[2]), geo),
                ),
                covariance=None if cov is None else _rows3(cov),
                members=tuple(
                    (describe(a, geo), describe(b, geo), describe(c, geo))
                    for a, b, c in _int_rows(members)
                ),
            )
        )
    return out


def _int_rows(rows: IntArray) -> list[tuple[int, int, int]]:
    """Hypothesis triples (T, 3) as tuples of ints."""
    return [(int(r[0]), int(r[1]), int(r[2])) for r in rows.tolist()]


def _rows3(cov: FloatArray) -> tuple[tuple[float, float, float], ...]:
    """A 3 x 3 covariance as a tuple of row tuples (the wire's list of three lists)."""
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in cov.tolist())


def describe_pose(
    geo: HandGeometry, vertices: FloatArray, pose: FloatArray, tol: Tolerances
) -> tuple[tuple[Contact, ...], float]:
    """The contacts at a pose and its score in (0, 1].

    The score depends on the pose alone (so a memory hit and a fresh solve
    score a pose alike): it grows with the number of contacts that hold and
    falls with their RMS gap relative to the noise the tolerance expects.
    """
    return _describe_polygon(geo, world_from_object(vertices, pose), tol)


def _describe_polygon(
    geo: HandGeometry,
    polygon: FloatArray,
    tol: Tolerances,
    edges: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    features: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[tuple[Contact, ...], float]:
    """:func:`describe_pose` of the object placed at ``polygon`` (V, 2), palm frame.

    ``edges``, ``features``: the placement's and the hand's
    data, as :func:`contacts_with_gaps` takes them.
    """
    found = contacts_with_gaps(geo, polygon, tol.distance, edges, features)
    contacts = _unique_contacts([c for c, _ in found])
    gaps = [g for _, g in found] or [0.0]
    sigma = max(tol.distance / 3.0, 1e-9 * max(float(np.abs(geo.corners).max()), 1.0))
    sq = np.array(gaps)
    rms = math.sqrt(float(np.add.reduce(sq * sq)) / len(gaps))  # as np.sqrt(np.mean(gaps**2))
    score = math.exp(-0.5 * (rms / sigma) ** 2) * (1.0 - 0.5 ** max(len(contacts) - 2, 0))
    return contacts, score


def _robust_refine(
    hyps: Hypotheses, support: IntArray, pose: FloatArray, tol: Tolerances
) -> tuple[FloatArray, IntArray] | None:
    """Least squares over the group's support contacts that hold at ``pose``.

    The support is the union of the hypotheses of the triples that generated
    the group, so a contact enters only if it took part in a verified
    placement; every hypothesis that merely passes near the pose would pull
    the fit toward spurious contacts (measured: recall at sigma = 0.003 fell
    from 99.5 % to 94 % on well-conditioned grasps).  None when three or fewer
    contacts hold (three fix the pose exactly: nothing to refine); else the refined
    pose and the hypotheses it was fitted to.
    """
    used = support[np.abs(hypothesis_residuals(hyps, pose)[0][support]) <= tol.distance]
    if used.size <= 3:
        return None
    return refine_pose(hyps, used, pose), used


def _rms(hyps: Hypotheses, members: IntArray, pose: FloatArray, tol: Tolerances) -> float:
    """RMS row residual of the hypotheses ``members`` at ``pose`` (only those within tol)."""
    res = hypothesis_residuals(hyps, pose)[0][members]
    res = res[np.abs(res) <= tol.distance]
    return float(np.sqrt(np.mean(res**2))) if res.size else tol.distance


def _group_equivalent(
    vertices: FloatArray, poses: FloatArray, eps: float, mids: FloatArray | None = None
) -> list[IntArray]:
    """Greedy groups of poses that put the object's vertices and edge midpoints on one set.

    ``mids`` are the edge midpoints (V, 2) when the caller has them.
    """
    if poses.shape[0] == 0:
        return []
    if poses.shape[0] == 1 and eps >= 0 and np.isfinite(poses).all():  # its own group
        return [np.zeros(1, dtype=np.int64)]
    if mids is None:
        mids = 0.5 * (vertices + np.concatenate([vertices[1:], vertices[:1]]))
    marks = world_from_object(np.concatenate([vertices, mids]), poses)  # (P, M, 2)
    unassigned = np.ones(poses.shape[0], dtype=bool)
    groups: list[IntArray] = []
    for seed in range(poses.shape[0]):
        if not unassigned[seed]:
            continue
        cand = unassigned.ravel().nonzero()[0]
        d = norm2(marks[cand][:, :, None] - marks[seed][None, None])
        same = (d.min(axis=2).max(axis=1) <= eps) & (d.min(axis=1).max(axis=1) <= eps)
        members = cand[same]
        unassigned[members] = False
        groups.append(members.astype(np.int64))
    return groups


def _wrap(theta: float) -> float:
    return (theta + math.pi) % (2 * math.pi) - math.pi


def _unique_contacts(contacts: list[Contact]) -> tuple[Contact, ...]:
    """The distinct contacts, first occurrences in order."""
    return tuple(dict.fromkeys(contacts))


# ----------------------------------------------------------------- memory hit path
