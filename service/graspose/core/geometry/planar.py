"""Small, vectorised planar geometry helpers.

Arrays of points have shape (..., 2).  Angles are radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


TWO_PI = 2.0 * np.pi


def mod_two_pi(x: NDArray[np.floating[Any]]) -> FloatArray:
    """``np.mod(x, 2 pi)``, bit for bit, for ``x`` in [-2 pi, 4 pi) (and NaN).

    The float ``mod`` is a slow library call; on this range it is one add.
    """
    return np.asarray(np.where(x < 0.0, x + TWO_PI, np.where(x >= TWO_PI, x - TWO_PI, x + 0.0)))


@dataclass(frozen=True)
class PolygonArrays:
    """Arrays derived from a polygon's vertices (V, 2), computed once per object.

    Attributes
    ----------
    vertices : ndarray, shape (V, 2)
    to_prev, to_next : ndarray, shape (V, 2)
        Unit directions from each vertex to its neighbours.
    normals : ndarray, shape (V, 2)
        Outward unit normals of the edges ``v_i -> v_{i+1}``.
    mids : ndarray, shape (V, 2)
        Edge midpoints.
    """

    vertices: FloatArray
    to_prev: FloatArray
    to_next: FloatArray
    normals: FloatArray
    mids: FloatArray


def polygon_arrays(vertices: FloatArray) -> PolygonArrays:
    """The :class:`PolygonArrays` of a CCW polygon (V, 2)."""
    nxt = np.concatenate([vertices[1:], vertices[:1]])
    prev = np.concatenate([vertices[-1:], vertices[:-1]])
    to_prev = prev - vertices
    to_next = nxt - vertices
    to_prev /= np.linalg.norm(to_prev, axis=1, keepdims=True)
    to_next /= np.linalg.norm(to_next, axis=1, keepdims=True)
    normals = polygon_edge_normals(vertices, nxt)
    return PolygonArrays(
        vertices=vertices,
        to_prev=to_prev,
        to_next=to_next,
        normals=normals,
        mids=0.5 * (vertices + nxt),
    )


#: Columns of :attr:`PlacedPolygons.features`.
F_X, F_M, F_D, F_MX, F_DX, F_DXX, F_D2, F_ONE = 0, 2, 4, 6, 7, 8, 9, 10
N_FEATURES = 11


@dataclass(frozen=True)
class PlacedPolygons:
    """Object placements in the palm frame and the edge data the verification tests share.

    P placements of a V-vertex polygon; the ``*_f`` arrays are the same data
    flattened to (P V, ...) rows for matrix products.

    Attributes
    ----------
    points : ndarray, shape (P, V, 2)
        Vertices; edge ``v`` runs from vertex ``v`` to ``v + 1``.
    nxt : ndarray, shape (P, V, 2)
        Each edge's end vertex.
    direction : ndarray, shape (P, V, 2)
        ``nxt - points``.
    length2 : ndarray, shape (P, V)
        Squared edge lengths.
    normals : ndarray, shape (P, V, 2)
        Outward unit edge normals (:func:`polygon_edge_normals`).
    points_f, direction_f, normals_f : ndarray, shape (P V, 2)
    normal_dot_start : ndarray, shape (P V,)
        ``normal . start`` of each edge.
    features : ndarray, shape (P V, N_FEATURES)
        Per vertex / edge, the columns ``x_x, x_y, m_x, m_y, d_x, d_y, m . x,
        d . x, d x x, |d|^2, 1`` (vertex / edge start ``x``, edge normal ``m``,
        edge direction ``d``): every quantity the verification tests need that
        is bilinear in (object feature, hand feature) is ``features @ factor``
        for a factor matrix (N_FEATURES, columns) prepared per request.
    """

    points: FloatArray
    nxt: FloatArray
    direction: FloatArray
    length2: FloatArray
    normals: FloatArray
    points_f: FloatArray
    direction_f: FloatArray
    normals_f: FloatArray
    normal_dot_start: FloatArray
    features: FloatArray

    @property
    def size(self) -> int:
        return int(self.points.shape[0])

    def take(self, index: NDArray[np.int64]) -> PlacedPolygons:
        """The placements ``index`` (n,)."""
        return placed_polygons(self.points[index], self.nxt[index], self.normals[index])


def placed_polygons(
    points: FloatArray, nxt: FloatArray | None = None, normals: FloatArray | None = None
) -> PlacedPolygons:
    """:class:`PlacedPolygons` of placements (P, V, 2); ``nxt``/``normals`` if known."""
    if nxt is None:
        nxt = np.concatenate([points[:, 1:], points[:, :1]], axis=1)
    if normals is None:
        normals = polygon_edge_normals(points, nxt)
    d = nxt - points
    n_pv = points.shape[0] * points.shape[1]
    feat = np.empty((n_pv, N_FEATURES))
    feat[:, F_X : F_X + 2] = points.reshape(n_pv, 2)
    feat[:, F_M : F_M + 2] = normals.reshape(n_pv, 2)
    feat[:, F_D : F_D + 2] = d.reshape(n_pv, 2)
    pf, nf, df = feat[:, F_X : F_X + 2], feat[:, F_M : F_M + 2], feat[:, F_D : F_D + 2]
    # m . x, d . x, d x x = (d_y, -d_x) . x and |d|^2, in two products (the tests use
    # them only through the prefilters and the root coefficients, not bit for bit)
    pairs = np.empty((n_pv, 4, 2))
    pairs[:, 0] = nf
    pairs[:, 1] = df
    pairs[:, 2, 0] = -df[:, 1]  # d x x = d_x x_y - d_y x_x
    pairs[:, 2, 1] = df[:, 0]
    pairs[:, 3] = df
    rhs = np.empty((n_pv, 4, 2))
    rhs[:, :3] = pf[:, None, :]
    rhs[:, 3] = df
    np.einsum("ikj,ikj->ik", pairs, rhs, out=feat[:, F_MX : F_D2 + 1])
    feat[:, F_ONE] = 1.0
    return PlacedPolygons(
        points=points,
        nxt=nxt,
        direction=d,
        length2=feat[:, F_D2].reshape(points.shape[:2]),
        normals=normals,
        points_f=pf,
        direction_f=df,
        normals_f=nf,
        normal_dot_start=feat[:, F_MX],
        features=feat,
    )


def world_from_object(vertices: FloatArray, pose: FloatArray) -> FloatArray:
    """Object-frame points (..., V, 2) to the palm frame under poses (..., 3) = (x, y, theta)."""
    pose = np.asarray(pose, dtype=float)
    c = np.cos(pose[..., 2])[..., None]
    s = np.sin(pose[..., 2])[..., None]
    vx, vy = vertices[..., 0], vertices[..., 1]
    x = c * vx - s * vy + pose[..., 0, None]
    out = np.empty((*x.shape, 2))
    out[..., 0] = x
    np.add(s * vx + c * vy, pose[..., 1, None], out=out[..., 1])
    return out


def cross2(a: FloatArray, b: FloatArray) -> FloatArray:
    """z component of the cross product of (..., 2) vectors."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from points ``p`` to segments ``a -> b`` (broadcasting, shape (...))."""
    ax, ay = a[..., 0], a[..., 1]
    abx = b[..., 0] - ax
    aby = b[..., 1] - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-300)
    px, py = p[..., 0], p[..., 1]
    t = np.clip(((px - ax) * abx + (py - ay) * aby) / denom, 0.0, 1.0)
    ex = px - (ax + t * abx)
    ey = py - (ay + t * aby)
    return np.asarray(np.sqrt(ex * ex + ey * ey))


def point_segment_max_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Largest distance from points ``p`` to points of segments ``a -> b``."""
    return np.asarray(np.maximum(np.linalg.norm(p - a, axis=-1), np.linalg.norm(p - b, axis=-1)))


def segments_intersect(p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray) -> BoolArray:
    """Whether segments p1->p2 and q1->q2 properly cross (broadcasting)."""
    d1 = cross2(q2 - q1, p1 - q1)
    d2 = cross2(q2 - q1, p2 - q1)
    d3 = cross2(p2 - p1, q1 - p1)
    d4 = cross2(p2 - p1, q2 - p1)
    return np.asarray((d1 * d2 < 0) & (d3 * d4 < 0))


def segment_segment_range(
    a1: FloatArray, b1: FloatArray, a2: FloatArray, b2: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Min and max distance between points of two segments (broadcasting).

    Returns
    -------
    dmin, dmax : ndarray
        Shape of the broadcast inputs without the last axis.
    """
    dmin = np.minimum(
        np.minimum(point_segment_distance(a1, a2, b2), point_segment_distance(b1, a2, b2)),
        np.minimum(point_segment_distance(a2, a1, b1), point_segment_distance(b2, a1, b1)),
    )
    dmin = np.where(segments_intersect(a1, b1, a2, b2), 0.0, dmin)
    dmax = np.maximum(
        np.maximum(np.linalg.norm(a1 - a2, axis=-1), np.linalg.norm(a1 - b2, axis=-1)),
        np.maximum(np.linalg.norm(b1 - a2, axis=-1), np.linalg.norm(b1 - b2, axis=-1)),
    )
    return dmin, dmax


def points_in_polygon(
    points: FloatArray, polygon: FloatArray, nxt: FloatArray | None = None
) -> BoolArray:
    """Crossing-number test of points (..., P, 2) against polygons (..., V, 2).

    Points on the boundary may go either way; callers inset by a tolerance.
    ``nxt`` is the polygon rolled by one vertex, (..., V, 2), when the caller
    has it.
    """
    if nxt is None:
        nxt = np.roll(polygon, -1, axis=-2)
    px = points[..., :, None, 0]
    py = points[..., :, None, 1]
    ax = polygon[..., None, :, 0]
    ay = polygon[..., None, :, 1]
    bx = nxt[..., None, :, 0]
    by = nxt[..., None, :, 1]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = ax + (py - ay) * (bx - ax) / (by - ay)
    crossing = straddle & (px < xc)
    return np.asarray(np.count_nonzero(crossing, axis=-1) % 2 == 1)


def polygon_edge_normals(polygon: FloatArray, nxt: FloatArray | None = None) -> FloatArray:
    """Outward unit normals (..., V, 2) of the edges ``v_i -> v_{i+1}`` of CCW polygons.

    ``nxt`` is the polygon rolled by one vertex, (..., V, 2), when the caller has it.
    """
    if nxt is None:
        nxt = np.concatenate([polygon[..., 1:, :], polygon[..., :1, :]], axis=-2)
    dx = nxt[..., 0] - polygon[..., 0]
    dy = nxt[..., 1] - polygon[..., 1]
    length = np.sqrt(dy * dy + dx * dx)  # |(dy, -dx)|
    out = np.empty((*dx.shape, 2))
    np.divide(dy, length, out=out[..., 0])
    np.divide(-dx, length, out=out[..., 1])
    return out


def interior_angles(polygon: FloatArray) -> FloatArray:
    """Interior angle (rad) at each vertex of a CCW polygon (V, 2); > pi means reflex."""
    prev = np.roll(polygon, 1, axis=0)
    nxt = np.roll(polygon, -1, axis=0)
    d_in = polygon - prev
    d_out = nxt - polygon
    turn = np.arctan2(cross2(d_in, d_out), np.sum(d_in * d_out, axis=-1))
    return np.asarray(np.pi - turn)
