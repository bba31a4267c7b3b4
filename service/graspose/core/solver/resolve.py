"""The memory hit's exact re-solve: stored contact triples placed again for a new reading.

:func:`resolve` rebuilds, for each stored ``(object id, contact triple)``, the hypotheses
those contacts name at the query's joint angles, places the triple in closed form
(:mod:`.placement`) and verifies and ranks the poses exactly as a fresh solve does
(:func:`.search.verify_and_rank`, :func:`.search.rank_answer`), so a hit can only answer
poses the search would also find (``docs/memory.md``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import cast

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import InvalidInputError
from graspose.core.geometry.kinematics import (
    CORNER_NAMES,
    EDGE_NAMES,
    PALM_CORNER_NAMES,
    HandGeometry,
    hand_arrays,
)
from graspose.core.geometry.planar import PolygonArrays
from graspose.core.model import (
    Candidate,
    Contact,
    GraspReading,
    Hand,
    ObjectModel,
    SolveOptions,
    SolveResult,
    SolveStats,
    basis_of,
)
from graspose.core.solver.hypotheses import EV, VE, HandPoints, Hypotheses, hypothesis_table
from graspose.core.solver.placement import place_triples
from graspose.core.solver.search import (
    ObjectSearch,
    add_sensed_families,
    joined_bases,
    object_shape,
    orientation_slack,
    rank_answer,
    request_state,
    verify_and_rank,
    without_sensing,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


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


def _parsed_contact(
    contact: Contact,
    geo: HandGeometry,
    vertices: FloatArray,
    memo: dict[object, object],
) -> tuple[int, int, int, int]:
    """:func:`_hypothesis_from_contact`, remembered per hand in ``memo`` (contacts are
    frozen values; the answer depends on the hand's fingers and the object's size)."""
    try:
        key = ("contact", contact, vertices.shape[0])
        hit = memo.get(key)
    except TypeError:  # an unhashable field: parse every time
        return _hypothesis_from_contact(contact, geo, vertices)
    if hit is None:
        hit = _hypothesis_from_contact(contact, geo, vertices)
        memo[key] = hit
    return cast(tuple[int, int, int, int], hit)


def _table_for_triples(
    geo: HandGeometry,
    pts: HandPoints,
    point_of: dict[tuple[int, int], int],
    shape: PolygonArrays,
    triples: Sequence[tuple[Contact, Contact, Contact]],
    memo: dict[object, object] | None = None,
) -> tuple[Hypotheses, IntArray]:
    """A hypothesis table holding just the stored triples' contacts, and their index rows.

    ``pts`` are every hand point (none left out as buried) and ``point_of`` maps a body
    corner to its point (:func:`~graspose.core.solver.hypotheses.corner_points`).  The
    table carries no orientation masks (:func:`place_triples` evaluates them at the roots
    it finds).
    """
    vertices = shape.vertices
    ve: list[tuple[int, int, int]] = []
    ev: list[tuple[int, int]] = []
    ve_at: dict[tuple[int, int, int], int] = {}
    ev_at: dict[tuple[int, int], int] = {}
    keys: list[list[tuple[int, int]]] = []  # per triple: (kind, index within its kind)
    for triple in triples:
        key: list[tuple[int, int]] = []
        for contact in triple:
            try:
                if memo is None:
                    kind, body, part, feature = _hypothesis_from_contact(contact, geo, vertices)
                else:
                    kind, body, part, feature = _parsed_contact(contact, geo, vertices, memo)
            except InvalidInputError:
                break
            if kind == VE:
                item = (feature, body, part)
                if item not in ve_at:
                    ve_at[item] = len(ve)
                    ve.append(item)
                key.append((VE, ve_at[item]))
            else:
                # the first hand point at the body corner's position
                point = point_of.get((body, part))
                if point is None:
                    break
                ev_item = (point, feature)
                if ev_item not in ev_at:
                    ev_at[ev_item] = len(ev)
                    ev.append(ev_item)
                key.append((EV, ev_at[ev_item]))
        else:
            keys.append(key)
    table = hypothesis_table(
        geo,
        vertices,
        pts,
        np.array(ve, dtype=np.int64).reshape(-1, 3),
        np.array(ev, dtype=np.int64).reshape(-1, 2),
        0.0,
        shape,
        masks=False,
    )
    n_ve = len(ve)
    tri = np.array(
        [[i if k == VE else n_ve + i for k, i in row] for row in keys], dtype=np.int64
    ).reshape(-1, 3)
    return table, tri


def _verified(
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    options: SolveOptions,
    entries: Sequence[tuple[str, tuple[Contact, Contact, Contact]]],
    stats: SolveStats,
) -> list[Candidate]:
    """The stored triples placed for ``reading`` and verified as a fresh solve verifies."""
    state = request_state(hand, reading, options.joint_noise, options.closing_for(hand))
    tol, geo, ctx = state.tol, state.geo, state.ctx
    by_id = {o.id: o for o in objects}
    candidates: list[Candidate] = []
    grouped: dict[str, list[tuple[Contact, Contact, Contact]]] = {}
    for object_id, triple in entries:
        if object_id in by_id:
            grouped.setdefault(object_id, []).append(triple)
    slack = orientation_slack(options.joint_noise)
    for object_id, triples in grouped.items():
        obj = by_id[object_id]
        shape = object_shape(obj)
        verts = shape.vertices
        table, tri = _table_for_triples(
            geo, state.points(), state.corner_points(), shape, triples, hand_arrays(hand).memo
        )
        if tri.shape[0] == 0:
            continue
        poses, which = place_triples(table, tri, tol, slack)
        stats.generated_poses += poses.shape[0]
        search = ObjectSearch(obj, verts, table, [], [], shape)
        found = verify_and_rank(
            search,
            poses,
            tri[which],
            ctx,
            geo,
            tol,
            state.contact_factor(),
        )
        stats.verified_poses += len(found)
        candidates.extend(found)
    return candidates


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
    stats = SolveStats()
    candidates = _verified(hand, objects, reading, options, entries, stats)
    basis = basis_of(candidates, objects)
    result = SolveResult(
        candidates=candidates, complete=True, stats=stats, source="memory", basis=basis
    )
    bare = without_sensing(reading)
    if bare is not reading:  # as a fresh solve: the families only an unsensed search finds
        unsensed = _verified(hand, objects, bare, options, entries, SolveStats())
        add_sensed_families(result, unsensed, hand, objects, reading, options)
        result.basis = joined_bases(basis, basis_of(unsensed, objects))
    rank_answer(result, hand, objects, reading, options)
    stats.solve_ms = (time.perf_counter() - t0) * 1000.0
    return result
