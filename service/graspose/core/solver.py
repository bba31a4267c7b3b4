"""The constraint-based pose solver: search, generate, verify, rank (DESIGN.md §4).

:func:`solve` runs the interpretation-tree search for every object model of
the request (small-set recognition) and returns every verified pose, best
first.  :func:`resolve` re-solves stored contact triples exactly for new joint
angles (the memory's hit path) through the same verification.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError
from graspose.core.geometry import world_from_object
from graspose.core.hypotheses import (
    EV,
    VE,
    HandPoints,
    Hypotheses,
    build_hypotheses,
    consistent_triples,
    hand_points,
    hypothesis_table,
    pair_consistency,
    theta_bin,
)
from graspose.core.kinematics import (
    CORNER_NAMES,
    EDGE_NAMES,
    PALM_CORNER_NAMES,
    HandGeometry,
    hand_geometry,
)
from graspose.core.model import (
    Candidate,
    Contact,
    FaceSet,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    SolveOptions,
    SolveResult,
    SolveStats,
)
from graspose.core.pose3 import determinant_coefficients, determinant_roots, translations
from graspose.core.simulate import contacts_with_gaps
from graspose.core.verify import (
    Tolerances,
    VerifyContext,
    make_context,
    tolerances_for,
    verify_poses,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Consistent pairs expanded between deadline checks.
_CHUNK_PAIRS = 4000
#: Most raw placements kept for verification per object (beyond: complete=false).
_MAX_PLACEMENTS = 200_000


@dataclass
class _ObjectSearch:
    """Per-object search state."""

    obj: ObjectModel
    vertices: FloatArray
    hyps: Hypotheses
    poses: list[FloatArray]
    triples: list[IntArray]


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
    """Size of the fully expanded tree, ``(faces+1)^vertices * (edges+1)^points``."""
    return float(math.exp(n_vertices * math.log(n_faces + 1) + n_points * math.log(n_edges + 1)))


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
    if options.faces != "auto":
        result = _search(hand, objects, reading, options, options.faces, deadline)
    else:
        result = _search(hand, objects, reading, options, "inner", deadline)
        if not result.candidates and result.complete:
            wide = _search(hand, objects, reading, options, "all", deadline)
            wide.stats = _add_stats(result.stats, wide.stats)
            result = wide
    result.stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return result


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
    tol = tolerances_for(hand, options.joint_noise)
    geo = hand_geometry(hand, reading.joint_angles)
    ctx = make_context(hand, reading, tol)
    anchors = anchor_bodies(hand, geo, reading)
    stats = SolveStats()
    complete = True
    searches: list[_ObjectSearch] = []
    for obj in objects:
        verts = obj.vertex_array
        hyps, pts = build_hypotheses(
            geo, verts, faces, anchors, tol.distance, orientation_slack(options.joint_noise)
        )
        n_faces = geo.n_bodies * (4 if faces == "all" else 1)
        stats.full_tree_paths += full_tree_paths(
            n_faces, verts.shape[0], int(pts.position.shape[0]), verts.shape[0]
        )
        stats.hypotheses += hyps.size
        searches.append(_ObjectSearch(obj, verts, hyps, [], []))

    for search in searches:
        hyps = search.hyps
        if hyps.size < 3:
            continue
        adj = pair_consistency(hyps, slack=2.0 * tol.distance)
        start = 0
        n_generated = 0
        stop = hyps.n_anchor if hyps.n_anchor > 0 else hyps.size
        stats.expanded_nodes += stop
        while start < stop:
            if time.perf_counter() > deadline or stats.expanded_nodes >= options.max_nodes:
                complete = False
                break
            triples, start, pairs = consistent_triples(
                adj, hyps.theta_mask, hyps.n_anchor, start, _CHUNK_PAIRS
            )
            stats.expanded_nodes += pairs + triples.shape[0]
            stats.expanded_paths += triples.shape[0]
            if triples.shape[0] == 0:
                continue
            poses, which = place_triples(
                hyps, triples, search.vertices, tol, orientation_slack(options.joint_noise)
            )
            search.poses.append(poses)
            search.triples.append(triples[which])
            n_generated += poses.shape[0]
            if n_generated > _MAX_PLACEMENTS:
                complete = False
                break
        if not complete:
            break

    candidates: list[Candidate] = []
    for search in searches:
        if not search.poses:
            continue
        poses = np.concatenate(search.poses)
        triples = np.concatenate(search.triples)
        stats.generated_poses += poses.shape[0]
        found = _verify_and_rank(search, poses, triples, ctx, geo, tol)
        stats.verified_poses += len(found)
        candidates.extend(found)
    candidates.sort(key=lambda c: -c.score)
    return SolveResult(
        candidates=candidates[: options.max_candidates], complete=complete, stats=stats
    )


def place_triples(
    hyps: Hypotheses,
    triples: IntArray,
    vertices: FloatArray,
    tol: Tolerances,
    side_slack: float = math.inf,
) -> tuple[FloatArray, IntArray]:
    """Placements (P, 3) generated by hypothesis triples (T, 3), and the triple of each.

    A placement is a root of the triple's determinant whose translation solves
    all three rows, puts each contact on its segments (within tolerance) and
    keeps each contact's bodies on their open sides (within ``side_slack`` rad).
    """
    del vertices
    rows = hyps.rows[triples]  # (T, 3, 3, 3)
    coef = determinant_coefficients(rows)
    ref = np.max(np.abs(rows), axis=(1, 2, 3))
    theta_all, _degenerate = determinant_roots(coef, zero_tol=1e-12 * ref)
    ti, ri = np.nonzero(np.isfinite(theta_all))
    theta = theta_all[ti, ri]
    # orientation masks first: cheap and prunes most roots
    bins = theta_bin(theta)
    keep = np.ones(ti.size, dtype=bool)
    for m in range(3):
        keep &= hyps.theta_bits[triples[ti, m], bins]
    ti, theta = ti[keep], theta[keep]
    t, res, ok = translations(rows[ti], theta[:, None])
    t, res, ok = t[:, 0], res[:, 0], ok[:, 0]
    ok &= res <= tol.distance + 1e-12 * ref[ti]
    c, s = np.cos(theta), np.sin(theta)
    floor = -math.sin(min(side_slack, math.pi / 2))
    for m in range(3):
        h = triples[ti, m]
        is_ve = hyps.kind[h] == VE
        a, b, p = hyps.seg_a[h], hyps.seg_b[h], hyps.feature[h]
        seg = b - a
        seg_len2 = np.sum(seg * seg, axis=-1)
        # VE: vertex into the palm frame; EV: hand point into the object frame.
        vx = c * p[:, 0] - s * p[:, 1] + t[:, 0]
        vy = s * p[:, 0] + c * p[:, 1] + t[:, 1]
        dx = p[:, 0] - t[:, 0]
        dy = p[:, 1] - t[:, 1]
        qx = np.where(is_ve, vx, c * dx + s * dy)
        qy = np.where(is_ve, vy, -s * dx + c * dy)
        u = ((qx - a[:, 0]) * seg[:, 0] + (qy - a[:, 1]) * seg[:, 1]) / seg_len2
        margin = tol.distance / np.sqrt(seg_len2) + 1e-9
        ok &= (u >= -margin) & (u <= 1.0 + margin)
        # open sides: a . R(theta) b >= -sin(slack) for each stored pair
        sa, sb = hyps.side_a[h], hyps.side_b[h]
        dot = np.sum(sa * sb, axis=-1)
        crs = sa[..., 0] * sb[..., 1] - sa[..., 1] * sb[..., 0]
        ok &= np.all(c[:, None] * dot - s[:, None] * crs >= floor, axis=1)
    poses = np.stack([t[ok, 0], t[ok, 1], theta[ok]], axis=-1)
    return poses, ti[ok].astype(np.int64)


def _unique_rows(poses: FloatArray, resolution: FloatArray) -> IntArray:
    """Indices of the first pose in each grid cell of size ``resolution`` (3,)."""
    if poses.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.round(poses / resolution).astype(np.int64)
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


def _satisfied(hyps: Hypotheses, pose: FloatArray, tol: Tolerances) -> IntArray:
    res, u = hypothesis_residuals(hyps, pose)
    seg_len = np.linalg.norm(hyps.seg_b - hyps.seg_a, axis=-1)
    margin = tol.distance / seg_len + 1e-9
    good = (np.abs(res) <= tol.distance) & (u >= -margin) & (u <= 1 + margin)
    return np.nonzero(good)[0].astype(np.int64)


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


def _verify_and_rank(
    search: _ObjectSearch,
    poses: FloatArray,
    triples: IntArray,
    ctx: VerifyContext,
    geo: HandGeometry,
    tol: Tolerances,
) -> list[Candidate]:
    """Verify placements, merge equivalent ones, pick and score one pose per group.

    Placements that put the object on the same points (within the tolerance)
    form one group: the same contacts seen through different triples, or the
    symmetric poses of a symmetric object.  A group's *support* is the union
    of its triples' hypotheses; its pose is the member that fits the support
    best, refined by least squares over the support when the joint noise is
    not zero.
    """
    scale = ctx.hand.scale
    res_xy = max(tol.distance, 1e-7 * scale)
    first = _unique_rows(poses, np.array([res_xy, res_xy, res_xy / scale]))
    poses, triples = poses[first], triples[first]
    ok = verify_poses(ctx, search.vertices, poses)
    poses, triples = poses[ok], triples[ok]
    hyps = search.hyps
    noisy = tol.distance > 1e-6 * scale
    found: list[tuple[FloatArray, float, tuple[Contact, ...], IntArray]] = []
    for group in _group_equivalent(search.vertices, poses, max(0.5 * tol.distance, 1e-6 * scale)):
        support = np.unique(triples[group].ravel())
        fits = np.array([_rms(hyps, support, poses[g], tol) for g in group])
        best_i = int(group[int(np.argmin(fits))])
        pose = poses[best_i]
        if noisy:
            refined = _robust_refine(hyps, support, pose, tol)
            if refined is not None and verify_poses(ctx, search.vertices, refined[None])[0]:
                pose = refined
        contacts, score = describe_pose(geo, search.vertices, pose, tol)
        found.append((pose, score, contacts, triples[best_i]))
    found.sort(key=lambda f: -f[1])
    out = []
    for pose, score, contacts, triple in found:
        out.append(
            Candidate(
                object_id=search.obj.id,
                pose=Pose(float(pose[0]), float(pose[1]), _wrap(float(pose[2]))),
                score=round(score, 6),
                contacts=contacts,
                triple=(
                    hyps.contact(int(triple[0]), geo),
                    hyps.contact(int(triple[1]), geo),
                    hyps.contact(int(triple[2]), geo),
                ),
            )
        )
    return out


def describe_pose(
    geo: HandGeometry, vertices: FloatArray, pose: FloatArray, tol: Tolerances
) -> tuple[tuple[Contact, ...], float]:
    """The contacts at a pose and its score in (0, 1].

    The score depends on the pose alone (so a memory hit and a fresh solve
    score a pose alike): it grows with the number of contacts that hold and
    falls with their RMS gap relative to the noise the tolerance expects.
    """
    polygon = world_from_object(vertices, pose)
    found = contacts_with_gaps(geo, polygon, tol.distance)
    contacts = _unique_contacts([c for c, _ in found])
    gaps = np.array([g for _, g in found]) if found else np.zeros(1)
    sigma = max(tol.distance / 3.0, 1e-9 * max(float(np.max(np.abs(geo.corners))), 1.0))
    rms = float(np.sqrt(np.mean(gaps**2)))
    score = math.exp(-0.5 * (rms / sigma) ** 2) * (1.0 - 0.5 ** max(len(contacts) - 2, 0))
    return contacts, score


def _robust_refine(
    hyps: Hypotheses, support: IntArray, pose: FloatArray, tol: Tolerances
) -> FloatArray | None:
    """Least squares over the group's support contacts that hold at ``pose``.

    The support is the union of the hypotheses of the triples that generated
    the group, so a contact enters only if it took part in a verified
    placement; every hypothesis that merely passes near the pose would pull
    the fit toward spurious contacts (measured: recall at sigma = 0.003 fell
    from 99.5 % to 94 % on well-conditioned grasps).  None when three or fewer
    contacts hold (three fix the pose exactly: nothing to refine).
    """
    used = support[np.abs(hypothesis_residuals(hyps, pose)[0][support]) <= tol.distance]
    if used.size <= 3:
        return None
    return refine_pose(hyps, used, pose)


def _rms(hyps: Hypotheses, members: IntArray, pose: FloatArray, tol: Tolerances) -> float:
    """RMS row residual of the hypotheses ``members`` at ``pose`` (only those within tol)."""
    res = hypothesis_residuals(hyps, pose)[0][members]
    res = res[np.abs(res) <= tol.distance]
    return float(np.sqrt(np.mean(res**2))) if res.size else tol.distance


def _group_equivalent(vertices: FloatArray, poses: FloatArray, eps: float) -> list[IntArray]:
    """Greedy groups of poses that put the object's vertices and edge midpoints on one set."""
    if poses.shape[0] == 0:
        return []
    mids = 0.5 * (vertices + np.roll(vertices, -1, axis=0))
    marks = world_from_object(np.vstack([vertices, mids]), poses)  # (P, M, 2)
    unassigned = np.ones(poses.shape[0], dtype=bool)
    groups: list[IntArray] = []
    for seed in range(poses.shape[0]):
        if not unassigned[seed]:
            continue
        cand = np.nonzero(unassigned)[0]
        d = np.linalg.norm(marks[cand][:, :, None] - marks[seed][None, None], axis=-1)
        same = (d.min(axis=2).max(axis=1) <= eps) & (d.min(axis=1).max(axis=1) <= eps)
        members = cand[same]
        unassigned[members] = False
        groups.append(members.astype(np.int64))
    return groups


def _wrap(theta: float) -> float:
    return (theta + math.pi) % (2 * math.pi) - math.pi


def _unique_contacts(contacts: list[Contact]) -> tuple[Contact, ...]:
    seen: list[Contact] = []
    for c in contacts:
        if c not in seen:
            seen.append(c)
    return tuple(seen)


# ----------------------------------------------------------------- memory hit path


def _hypothesis_from_contact(
    contact: Contact, geo: HandGeometry, vertices: FloatArray
) -> tuple[int, int, int, int]:
    """(kind, body, face_or_corner, vertex_or_edge) of a stored contact descriptor."""
    if contact.kind in ("vertex_on_palm", "vertex_on_link"):
        body = 0 if contact.kind == "vertex_on_palm" else _body_of(contact, geo)
        face = EDGE_NAMES.index(contact.face or "inner")
        if contact.vertex is None or not 0 <= contact.vertex < vertices.shape[0]:
            raise InvalidInputError("contact.vertex", "out of range", contact.vertex)
        return VE, body, face, contact.vertex
    if contact.kind in ("palm_point_on_edge", "link_point_on_edge"):
        if contact.kind == "palm_point_on_edge":
            body, names = 0, PALM_CORNER_NAMES
        else:
            body, names = _body_of(contact, geo), CORNER_NAMES
        if contact.end not in names:
            raise InvalidInputError("contact.end", "unknown body corner", contact.end)
        if contact.edge is None or not 0 <= contact.edge < vertices.shape[0]:
            raise InvalidInputError("contact.edge", "out of range", contact.edge)
        return EV, body, names.index(contact.end), contact.edge
    raise InvalidInputError("contact.kind", "unknown contact kind", contact.kind)


def _body_of(contact: Contact, geo: HandGeometry) -> int:
    f, link = contact.finger, contact.link
    if f is None or link is None or not 0 <= f < len(geo.finger_bodies):
        raise InvalidInputError("contact.finger", "out of range", f)
    if not 0 <= link < geo.finger_bodies[f].size:
        raise InvalidInputError("contact.link", "out of range", link)
    return int(geo.finger_bodies[f][link])


def _table_for_triples(
    geo: HandGeometry,
    vertices: FloatArray,
    pts: HandPoints,
    triples: Sequence[tuple[Contact, Contact, Contact]],
    slack: float,
) -> tuple[Hypotheses, IntArray]:
    """A hypothesis table holding just the stored triples' contacts, and their index rows."""
    scale = float(np.max(np.abs(geo.corners))) or 1.0
    ve: list[tuple[int, int, int]] = []
    ev: list[tuple[int, int]] = []
    keys: list[list[tuple[int, int]]] = []  # per triple: (kind, index within its kind)
    for triple in triples:
        row: list[tuple[int, int]] = []
        for contact in triple:
            try:
                kind, body, part, feature = _hypothesis_from_contact(contact, geo, vertices)
            except InvalidInputError:
                break
            if kind == VE:
                item = (feature, body, part)
                if item not in ve:
                    ve.append(item)
                row.append((VE, ve.index(item)))
            else:
                at = np.linalg.norm(pts.position - geo.corners[body, part], axis=1) <= 1e-9 * scale
                if not np.any(at):
                    break
                ev_item = (int(np.argmax(at)), feature)
                if ev_item not in ev:
                    ev.append(ev_item)
                row.append((EV, ev.index(ev_item)))
        else:
            keys.append(row)
    table = hypothesis_table(
        geo,
        vertices,
        pts,
        np.array(ve, dtype=np.int64).reshape(-1, 3),
        np.array(ev, dtype=np.int64).reshape(-1, 2),
        slack,
    )
    n_ve = len(ve)
    tri = np.array(
        [[i if k == VE else n_ve + i for k, i in row] for row in keys], dtype=np.int64
    ).reshape(-1, 3)
    return table, tri


def resolve(
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
    entries: Sequence[tuple[str, tuple[Contact, Contact, Contact]]],
) -> SolveResult:
    """Re-solve stored ``(object_id, contact triple)`` entries exactly for ``reading``.

    Each triple's pose is recomputed in closed form for the query's joint
    angles and goes through the same verification as a fresh solve.  Entries
    naming an unknown object or an impossible contact are skipped.
    """
    t0 = time.perf_counter()
    tol = tolerances_for(hand, options.joint_noise)
    geo = hand_geometry(hand, reading.joint_angles)
    ctx = make_context(hand, reading, tol)
    by_id = {o.id: o for o in objects}
    stats = SolveStats()
    candidates: list[Candidate] = []
    grouped: dict[str, list[tuple[Contact, Contact, Contact]]] = {}
    for object_id, triple in entries:
        if object_id in by_id:
            grouped.setdefault(object_id, []).append(triple)
    pts = hand_points(geo, math.inf)
    slack = orientation_slack(options.joint_noise)
    for object_id, triples in grouped.items():
        obj = by_id[object_id]
        verts = obj.vertex_array
        table, tri = _table_for_triples(geo, verts, pts, triples, slack)
        if tri.shape[0] == 0:
            continue
        poses, which = place_triples(table, tri, verts, tol, slack)
        stats.generated_poses += poses.shape[0]
        search = _ObjectSearch(obj, verts, table, [], [])
        found = _verify_and_rank(search, poses, tri[which], ctx, geo, tol)
        stats.verified_poses += len(found)
        candidates.extend(found)
    candidates.sort(key=lambda c: -c.score)
    stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return SolveResult(
        candidates=candidates[: options.max_candidates],
        complete=True,
        stats=stats,
        source="memory",
    )
