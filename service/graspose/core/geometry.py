"""Small, vectorised planar geometry helpers.

Arrays of points have shape (..., 2).  Angles are radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def rotation_matrix(theta: float) -> FloatArray:
    """The 2x2 rotation ``R(theta)``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def world_from_object(vertices: FloatArray, pose: FloatArray) -> FloatArray:
    """Object-frame points (..., V, 2) to the palm frame under poses (..., 3) = (x, y, theta)."""
    pose = np.asarray(pose, dtype=float)
    c = np.cos(pose[..., 2])[..., None]
    s = np.sin(pose[..., 2])[..., None]
    x = c * vertices[..., 0] - s * vertices[..., 1] + pose[..., 0, None]
    y = s * vertices[..., 0] + c * vertices[..., 1] + pose[..., 1, None]
    return np.stack([x, y], axis=-1)


def left_normal(d: FloatArray) -> FloatArray:
    """The left normal of direction vectors (..., 2) (not normalised)."""
    return np.stack([-d[..., 1], d[..., 0]], axis=-1)


def cross2(a: FloatArray, b: FloatArray) -> FloatArray:
    """z component of the cross product of (..., 2) vectors."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from points ``p`` to segments ``a -> b`` (broadcasting, shape (...))."""
    ab = b - a
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / denom, 0.0, 1.0)
    foot = a + t[..., None] * ab
    return np.asarray(np.linalg.norm(p - foot, axis=-1))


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


def points_in_polygon(points: FloatArray, polygon: FloatArray) -> BoolArray:
    """Crossing-number test of points (..., P, 2) against polygons (..., V, 2).

    Points on the boundary may go either way; callers inset by a tolerance.
    """
    px = points[..., :, None, 0]
    py = points[..., :, None, 1]
    ax = polygon[..., None, :, 0]
    ay = polygon[..., None, :, 1]
    bx = np.roll(polygon, -1, axis=-2)[..., None, :, 0]
    by = np.roll(polygon, -1, axis=-2)[..., None, :, 1]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = ax + (py - ay) * (bx - ax) / (by - ay)
    crossing = straddle & (px < xc)
    return np.asarray(np.count_nonzero(crossing, axis=-1) % 2 == 1)


def polygon_edge_normals(polygon: FloatArray) -> FloatArray:
    """Outward unit normals (..., V, 2) of the edges ``v_i -> v_{i+1}`` of CCW polygons."""
    d = np.roll(polygon, -1, axis=-2) - polygon
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    return np.asarray(n / np.linalg.norm(n, axis=-1, keepdims=True))


def interior_angles(polygon: FloatArray) -> FloatArray:
    """Interior angle (rad) at each vertex of a CCW polygon (V, 2); > pi means reflex."""
    prev = np.roll(polygon, 1, axis=0)
    nxt = np.roll(polygon, -1, axis=0)
    d_in = polygon - prev
    d_out = nxt - polygon
    turn = np.arctan2(cross2(d_in, d_out), np.sum(d_in * d_out, axis=-1))
    return np.asarray(np.pi - turn)
