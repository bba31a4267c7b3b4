"""Contact hypotheses and the interpretation-tree search over them (docs/solver.md).

A hypothesis is one of

* **VE** — object vertex ``v`` lies on hand body edge ``(body, k)`` (``k = 0`` is
  the body's inner contact face);
* **EV** — hand point (a body corner; corners 0 and 1 are the face end points)
  lies on object edge ``e``.

The tree assigns hypotheses one at a time.  Every pair on a path must pass a
distance-interval test that never rejects a true pair (inflated by the
tolerance the declared joint noise implies); once three hypotheses are on a
path the pose is fixed (:mod:`graspose.core.solver.pose3`) and the remaining features
are checked at the pose by the verifier instead of being branched on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import (
    HandGeometry,
    body_contact,
    norm2,
)
from graspose.core.geometry.planar import (
    PolygonArrays,
    interior_angles,
    polygon_arrays,
)
from graspose.core.kernels import contiguous, kernels
from graspose.core.model import Contact, FaceSet
from graspose.core.solver.pose3 import ev_rows, ve_rows

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

VE = 0
EV = 1


@dataclass(frozen=True)
class HandPoints:
    """Distinct body corners of the hand that can touch an object edge.

    Attributes
    ----------
    position : ndarray, shape (P, 2)
    body, corner : ndarray, shape (P,)
        The first body corner found at that position (kinematics numbering).
    incident : ndarray, shape (P, 4, 2)
        Unit directions of the body edges leaving the point (zero padded).
    primary : ndarray of bool, shape (P,)
        Face end points (corners 0 and 1).
    """

    position: FloatArray
    body: IntArray
    corner: IntArray
    incident: FloatArray
    primary: BoolArray


def hand_points(geo: HandGeometry, buried: float) -> HandPoints:
    """Distinct body corners not buried deeper than ``buried`` (m) inside another body.

    Corners that coincide (a knuckle is corner 1 of one link and corner 0 of
    the next) are merged; ``incident`` keeps the edge directions of both.
    """
    return _hand_points(geo, buried)[0]


def _hand_points(geo: HandGeometry, buried: float) -> tuple[HandPoints, BoolArray]:
    """:func:`hand_points` and the coincidence matrix (4B, 4B) of the body corners."""
    corners = geo.corners
    scale = float(np.max(np.abs(corners))) or 1.0
    flat = corners.reshape(-1, 2)  # (4B, 2), row b*4 + k
    n_flat = flat.shape[0]
    prev_c = np.concatenate([corners[:, 3:], corners[:, :3]], axis=1)  # roll by +1
    next_c = np.concatenate([corners[:, 1:], corners[:, :1]], axis=1)  # roll by -1
    d_prev = (prev_c - corners).reshape(-1, 2)
    d_next = (next_c - corners).reshape(-1, 2)
    d_prev /= norm2(d_prev)[:, None]
    d_next /= norm2(d_next)[:, None]
    # Merge coincident corners (a knuckle is corner 1 of one link and corner 0 of the next).
    same = norm2(flat[:, None] - flat[None]) <= 1e-9 * scale
    first = np.argmax(same, axis=1).tolist()  # first corner at the same position
    groups: dict[int, list[int]] = {}
    for i, r in enumerate(first):
        groups.setdefault(r, []).append(i)
    reps_l = [r for r in range(n_flat) if first[r] == r]
    # incident edge directions: both members' previous edges, then their next edges
    pick: list[int] = []
    for rep in reps_l:
        m = groups[rep]
        if len(m) >= 2:
            pick += [m[0], m[1], n_flat + m[0], n_flat + m[1]]
        else:
            pick += [m[0], n_flat + m[0], 2 * n_flat, 2 * n_flat]
    source = np.concatenate([d_prev, d_next, np.zeros((1, 2))])
    incident = source[pick].reshape(-1, 4, 2)
    reps = np.array(reps_l, dtype=np.int64)
    position = flat[reps]
    body = reps // 4
    corner = reps % 4
    primary = corner <= 1
    if buried == math.inf:  # nothing is buried deeper than that
        return (
            HandPoints(
                position=position, body=body, corner=corner, incident=incident, primary=primary
            ),
            same,
        )
    # A corner strictly inside another body can never touch the object.
    rel = position[:, None, None, :] - corners[None]  # (P, B, 4, 2)
    normals = geo.normals  # (B, 4, 2)
    side = rel[..., 0] * normals[None, ..., 0] + rel[..., 1] * normals[None, ..., 1]
    depth = -np.max(side, axis=-1)  # (P, B) > 0 inside
    keep = ~np.any(depth > buried, axis=1)
    return (
        HandPoints(
            position=position[keep],
            body=body[keep],
            corner=corner[keep],
            incident=incident[keep],
            primary=primary[keep],
        ),
        same,
    )


#: Rotation bins of the orientation masks (two 64-bit words).
THETA_BINS = 128
_BIN_WIDTH = 2.0 * np.pi / THETA_BINS
_BIN_CENTRES = (np.arange(THETA_BINS) + 0.5) * _BIN_WIDTH
_BIN_TRIG = np.stack([np.cos(_BIN_CENTRES), np.sin(_BIN_CENTRES)])  # (2, THETA_BINS)


def arc_mask(a: FloatArray, b: FloatArray, slack: float) -> BoolArray:
    """Bins of theta where ``a . R(theta) b >= -sin(slack)`` for unit vectors (..., 2).

    ``a . R(theta) b = cos(theta - phi)``: a half circle centred on ``phi``,
    widened by ``slack`` and by half a bin so the mask is conservative.  Zero
    vectors (padding) allow every bin.  A bin centre ``c`` lies within ``half`` of
    ``phi`` exactly when ``cos(c - phi) >= cos(half)``, and ``cos(c - phi)`` of every
    pair and bin is one matrix product (``cos phi, sin phi`` against the centres').

    Returns
    -------
    ndarray of bool, shape (..., THETA_BINS)
    """
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
    crs = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # a . perp(b) == -crs
    half = 0.5 * np.pi + slack + 0.5 * _BIN_WIDTH
    lead = dot.shape
    if half >= np.pi:  # the arc is the whole circle
        return np.ones((*lead, THETA_BINS), dtype=bool)
    size = np.hypot(dot, crs)
    padding = size == 0
    unit = np.stack([dot, -crs], axis=-1) / np.where(padding, 1.0, size)[..., None]  # cos, sin
    inside = unit.reshape(-1, 2) @ _BIN_TRIG >= math.cos(half)  # (n, THETA_BINS)
    return np.asarray(inside.reshape(*lead, THETA_BINS) | padding[..., None])


def pack_mask(mask: BoolArray) -> NDArray[np.uint64]:
    """Pack (..., THETA_BINS) booleans into (..., 2) 64-bit words."""
    packed = np.packbits(mask, axis=-1)  # (..., 16) bytes
    return np.ascontiguousarray(packed).view(np.uint64)


_ALL_BINS = np.uint64(np.iinfo(np.uint64).max)


@dataclass(frozen=True)
class Hypotheses:
    """The hypothesis table of one (hand shape, object) pair, in search order.

    All arrays have length N.  ``rows`` are the pose3 row coefficients.
    """

    kind: IntArray
    vertex: IntArray  # VE: object vertex; EV: -1
    body: IntArray  # hand body of the face (VE) or point (EV)
    face: IntArray  # VE: body edge 0..3; EV: -1
    corner: IntArray  # EV: body corner 0..3; VE: -1
    point: IntArray  # EV: index into HandPoints; VE: -1
    edge: IntArray  # EV: object edge; VE: -1
    rows: FloatArray  # (N, 3, 3)
    seg_a: FloatArray  # (N, 2) VE: hand face start; EV: object edge start (object frame)
    seg_b: FloatArray  # (N, 2)
    feature: FloatArray  # (N, 2) VE: object vertex (object frame); EV: hand point (palm frame)
    primary: BoolArray
    theta_mask: NDArray[np.uint64]  # (N, 2) orientations the contact allows
    side_a: FloatArray  # (N, 4, 2) the contact needs a . R(theta) b >= 0 for each pair
    side_b: FloatArray  # (N, 4, 2)
    theta_bits: BoolArray  # (N, THETA_BINS) the same, unpacked
    n_anchor: int  # the first n_anchor hypotheses touch the anchor body set

    @property
    def size(self) -> int:
        return int(self.kind.shape[0])

    def take(self, index: IntArray) -> Hypotheses:
        return Hypotheses(
            kind=self.kind[index],
            vertex=self.vertex[index],
            body=self.body[index],
            face=self.face[index],
            corner=self.corner[index],
            point=self.point[index],
            edge=self.edge[index],
            rows=self.rows[index],
            seg_a=self.seg_a[index],
            seg_b=self.seg_b[index],
            feature=self.feature[index],
            primary=self.primary[index],
            theta_mask=self.theta_mask[index],
            side_a=self.side_a[index],
            side_b=self.side_b[index],
            theta_bits=self.theta_bits[index],
            n_anchor=0,
        )

    def contact(self, i: int, geo: HandGeometry) -> Contact:
        """The wire description of hypothesis ``i``."""
        b = int(self.body[i])
        if self.kind[i] == VE:
            return body_contact(geo, b, int(self.vertex[i]), int(self.face[i]), None, None)
        return body_contact(geo, b, None, None, int(self.corner[i]), int(self.edge[i]))


def build_hypotheses(
    geo: HandGeometry,
    vertices: FloatArray,
    faces: FaceSet,
    anchor_bodies: set[int],
    buried: float,
    orientation_slack: float,
) -> tuple[Hypotheses, HandPoints]:
    """Every admissible VE and EV hypothesis, anchors first, then primary ones.

    Parameters
    ----------
    geo : HandGeometry
        The measured hand shape.
    vertices : ndarray, shape (V, 2)
        Object polygon (object frame, CCW).
    faces : {"all", "inner"}
        Which hand body edges and corners may touch.
    anchor_bodies : set of int
        Bodies known to touch the object (e.g. a finger's last link whose joint
        stopped on the object); every path must include one of them.
    buried : float
        Body corners deeper than this (m) inside another body are skipped.
    orientation_slack : float
        Widening (rad) of each hypothesis' admissible orientations: a vertex on
        a face needs both of its edges on the face's open side, a hand point on
        an edge needs the hand's edges at that point on the edge's outer side.
    """
    n_v = vertices.shape[0]
    convex = interior_angles(vertices) <= np.pi + 1e-6
    n_b = geo.corners.shape[0]
    tips = {int(bodies[-1]) for bodies in geo.finger_bodies if bodies.size}
    # "inner": every inner face and its end points, and each fingertip's end cap and distal
    # outer corner (a fingertip closing over a part's edge touches it there)
    faces_of = {b: range(4) if faces == "all" else range(2 if b in tips else 1) for b in range(n_b)}
    # VE: (vertex, body, face)
    ve = [(v, b, k) for b in range(n_b) for k in faces_of[b] for v in range(n_v) if convex[v]]
    pts = hand_points(geo, buried)
    if faces == "all":
        point_ok = np.ones(pts.position.shape[0], dtype=bool)
    else:
        fingertip_outer = np.isin(pts.body, list(tips)) & (pts.corner == 2)
        point_ok = pts.primary | fingertip_outer
    ev = [(p, e) for p in point_ok.nonzero()[0] for e in range(n_v)]
    table = hypothesis_table(
        geo,
        vertices,
        pts,
        np.array(ve, dtype=np.int64).reshape(-1, 3),
        np.array(ev, dtype=np.int64).reshape(-1, 2),
        orientation_slack,
    )
    anchored = (
        np.isin(table.body, list(anchor_bodies))
        if anchor_bodies
        else np.zeros(table.size, dtype=bool)
    )
    # Search order: anchors, then primary, then the rest (stable within groups).
    order = np.lexsort((np.arange(table.size), ~table.primary, ~anchored))
    ordered = table.take(order)
    return (
        Hypotheses(**{**ordered.__dict__, "n_anchor": int(np.count_nonzero(anchored))}),
        pts,
    )


def hypothesis_table(
    geo: HandGeometry,
    vertices: FloatArray,
    pts: HandPoints,
    ve: IntArray,
    ev: IntArray,
    orientation_slack: float,
    shape: PolygonArrays | None = None,
    masks: bool = True,
) -> Hypotheses:
    """The hypothesis table for chosen VE rows ``(vertex, body, face)`` (n, 3) and
    EV rows ``(point, edge)`` (m, 2), in that order.

    ``shape`` holds the polygon's derived arrays when the caller has them.
    Without ``masks`` the orientation masks are left empty (``theta_bits`` has
    no bins, ``theta_mask`` is all ones): the placement kernel then evaluates
    them at each root, and the table cannot feed the search (a memory hit's
    table of its stored contacts is built so).
    """
    n_v = vertices.shape[0]
    n_ve, n_ev = ve.shape[0], ev.shape[0]
    n = n_ve + n_ev
    kind = np.array([VE] * n_ve + [EV] * n_ev, dtype=np.int64)
    vertex = np.full(n, -1, dtype=np.int64)
    body = np.full(n, -1, dtype=np.int64)
    face = np.full(n, -1, dtype=np.int64)
    corner = np.full(n, -1, dtype=np.int64)
    point = np.full(n, -1, dtype=np.int64)
    edge = np.full(n, -1, dtype=np.int64)
    seg_a = np.zeros((n, 2))
    seg_b = np.zeros((n, 2))
    feature = np.zeros((n, 2))
    primary = np.zeros(n, dtype=bool)
    rows = np.zeros((n, 3, 3))
    side_a = np.zeros((n, 4, 2))
    side_b = np.zeros((n, 4, 2))
    if shape is None:
        shape = polygon_arrays(vertices)
    to_prev, to_next = shape.to_prev, shape.to_next
    if n_ve:
        arr = ve
        vertex[:n_ve], body[:n_ve], face[:n_ve] = arr[:, 0], arr[:, 1], arr[:, 2]
        seg_a[:n_ve] = geo.corners[arr[:, 1], arr[:, 2]]
        seg_b[:n_ve] = geo.corners[arr[:, 1], (arr[:, 2] + 1) % 4]
        feature[:n_ve] = vertices[arr[:, 0]]
        normal = geo.normals[arr[:, 1], arr[:, 2]]
        sa_ve = seg_a[:n_ve]
        offset = normal[:, 0] * sa_ve[:, 0] + normal[:, 1] * sa_ve[:, 1]
        rows[:n_ve] = ve_rows(feature[:n_ve], normal, offset)
        primary[:n_ve] = arr[:, 2] == 0
        side_a[:n_ve, 0] = side_a[:n_ve, 1] = normal
        side_b[:n_ve, 0] = to_prev[arr[:, 0]]
        side_b[:n_ve, 1] = to_next[arr[:, 0]]
    if n_ev:
        arr = ev
        sl = slice(n_ve, n)
        point[sl], edge[sl] = arr[:, 0], arr[:, 1]
        body[sl] = pts.body[arr[:, 0]]
        corner[sl] = pts.corner[arr[:, 0]]
        seg_a[sl] = vertices[arr[:, 1]]
        seg_b[sl] = vertices[(arr[:, 1] + 1) % n_v]
        feature[sl] = pts.position[arr[:, 0]]
        m = shape.normals[arr[:, 1]]
        offset = m[:, 0] * seg_a[sl, 0] + m[:, 1] * seg_a[sl, 1]
        rows[sl] = ev_rows(feature[sl], m, offset)
        primary[sl] = pts.primary[arr[:, 0]]
        side_a[sl] = pts.incident[arr[:, 0]]
        side_b[sl] = m[:, None, :]
    if masks:
        bits = np.all(arc_mask(side_a, side_b, orientation_slack), axis=1)
        packed = pack_mask(bits)
    else:
        bits = np.zeros((n, 0), dtype=bool)
        packed = np.full((n, 2), _ALL_BINS, dtype=np.uint64)
    return Hypotheses(
        kind=kind,
        vertex=vertex,
        body=body,
        face=face,
        corner=corner,
        point=point,
        edge=edge,
        rows=rows,
        seg_a=seg_a,
        seg_b=seg_b,
        feature=feature,
        primary=primary,
        theta_mask=packed,
        side_a=side_a,
        side_b=side_b,
        theta_bits=bits,
        n_anchor=0,
    )


def corner_points(geo: HandGeometry, pts: HandPoints) -> dict[tuple[int, int], int]:
    """``(body, corner)`` to the first of the hand points ``pts`` at that body corner's
    position (within ``1e-9`` of the hand's extent); corners with none are absent.

    A stored contact names a body corner; the table's EV rows name hand points.
    """
    flat = geo.corners.reshape(-1, 2)
    scale = float(np.abs(geo.corners).max()) or 1.0
    at = norm2(pts.position[None] - flat[:, None]) <= 1e-9 * scale  # (4B, P)
    if not at.shape[1]:
        return {}
    first = np.argmax(at, axis=1).tolist()
    hits = np.any(at, axis=1).tolist()
    return {(k // 4, k % 4): p for k, (h, p) in enumerate(zip(hits, first, strict=True)) if h}


def pair_consistency(h: Hypotheses, slack: float) -> BoolArray:
    """Pairwise distance-interval test (N, N); ``slack`` widens every interval.

    * VE-VE: ``|v1 - v2|`` within the distance range between the two hand faces.
    * EV-EV: ``|h1 - h2|`` within the distance range between the two object edges.
    * VE-EV: the ranges ``dist(v, e)`` (object frame) and ``dist(h, face)``
      (palm frame) overlap.

    Distances are tabulated per distinct feature (vertex, face, point, edge) and then
    indexed, so the cost grows with the features, not the hypotheses.  The two
    orientation masks must also share a bin.  The compiled kernel (``_kernels.c``) makes
    the tables and the (N, N) test; here each hypothesis gets its features' numbers.
    """
    n = h.size
    is_ve = h.kind == VE
    i_ve = is_ve.nonzero()[0]
    i_ev = (~is_ve).nonzero()[0]
    # VE features: object vertex (feature) and hand face (seg) per hypothesis.
    f_first, f_inv = _distinct(h.body[i_ve] * 4 + h.face[i_ve])
    v_first, v_inv = _distinct(h.vertex[i_ve])
    # EV features: hand point (feature) and object edge (seg).
    p_first, p_inv = _distinct(h.point[i_ev])
    e_first, e_inv = _distinct(h.edge[i_ev])
    ve_seg_a, ve_seg_b = h.seg_a[i_ve], h.seg_b[i_ve]
    ev_seg_a, ev_seg_b = h.seg_a[i_ev], h.seg_b[i_ev]
    out = np.empty((n, n), dtype=bool)
    kernels.pairs(
        np.ascontiguousarray(i_ve, dtype=np.int64),
        np.ascontiguousarray(i_ev, dtype=np.int64),
        np.ascontiguousarray(v_inv, dtype=np.int64),
        np.ascontiguousarray(f_inv, dtype=np.int64),
        np.ascontiguousarray(p_inv, dtype=np.int64),
        np.ascontiguousarray(e_inv, dtype=np.int64),
        contiguous(h.feature[i_ve][v_first]),
        contiguous(ve_seg_a[f_first]),
        contiguous(ve_seg_b[f_first]),
        contiguous(h.feature[i_ev][p_first]),
        contiguous(ev_seg_a[e_first]),
        contiguous(ev_seg_b[e_first]),
        np.ascontiguousarray(h.theta_mask, dtype=np.uint64),
        float(slack),
        out,
    )
    return out


def _distinct(ids: IntArray) -> tuple[IntArray, IntArray]:
    """Each distinct id's first position, and each entry's distinct-id number."""
    _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


def consistent_triples(
    adj: BoolArray,
    masks: NDArray[np.uint64],
    n_anchor: int,
    start: int,
    chunk_pairs: int,
) -> tuple[IntArray, int, int]:
    """Triples (i < j < k), pairwise consistent, from first index ``start`` on.

    When ``n_anchor > 0`` the smallest index must be an anchor (``i < n_anchor``):
    every path includes a contact known to exist.  The three orientation masks
    (N, 2) must share a bin.  Rows ``i`` are taken whole until the consistent pairs
    expanded reach ``chunk_pairs``.  The compiled kernel (``_kernels.c``) walks the rows.

    Returns
    -------
    triples : ndarray, shape (T, 3)
        By ``i``, then ``j``, then ``k``.
    next_start : int
        First ``i`` not yet processed (== N or n_anchor when done).
    pairs : int
        Consistent pairs expanded.
    """
    n = adj.shape[0]
    if adj.shape != (n, n) or masks.shape != (n, 2):
        raise ValueError(f"adj must be (N, N) and masks (N, 2), got {adj.shape}, {masks.shape}")
    table = np.ascontiguousarray(adj, dtype=bool).view(np.uint8)
    words = np.ascontiguousarray(masks, dtype=np.uint64)
    stop = n_anchor if n_anchor > 0 else n
    parts: list[IntArray] = []
    pairs, i, room = 0, start, 4096
    while i < stop and pairs < chunk_pairs:
        out = np.empty((room, 3), dtype=np.int64)
        count, after, done = kernels.triples(table, words, n_anchor, i, chunk_pairs - pairs, out)
        if count:
            parts.append(out[:count])
        pairs += done
        if after == i:  # row i alone has more triples than the room: more room
            room *= 4
        i = after
    if not parts:
        return np.zeros((0, 3), dtype=np.int64), i, pairs
    return (parts[0] if len(parts) == 1 else np.concatenate(parts)), i, pairs
