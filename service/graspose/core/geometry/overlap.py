"""Overlap between the object polygon and the hand's rectangular bodies."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import body_edge_normals, norm2
from graspose.core.geometry.planar import (
    F_D,
    F_DXX,
    F_ONE,
    F_X,
    N_FEATURES,
    PlacedPolygons,
    placed_polygons,
    points_in_polygon,
    segments_intersect,
)
from graspose.core.kernels import contiguous, kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def inset_bodies(corners: FloatArray, inset: float) -> tuple[FloatArray, BoolArray]:
    """Shrink rectangles (B, 4, 2) by ``inset`` on every side (grow them when negative).

    Returns
    -------
    corners : ndarray, shape (B, 4, 2)
    alive : ndarray of bool, shape (B,)
        False where the inset consumed the whole body.
    """
    c0, c1, c3 = corners[:, 0], corners[:, 1], corners[:, 3]
    e1 = c1 - c0
    e3 = c3 - c0
    length = norm2(e1)
    width = norm2(e3)
    du = inset * (e1 / length[:, None])
    dv = inset * (e3 / width[:, None])
    out = np.empty(corners.shape)
    np.add(c0 + du, dv, out=out[:, 0])
    np.add(c1 - du, dv, out=out[:, 1])
    np.subtract(corners[:, 2] - du, dv, out=out[:, 2])
    np.subtract(c3 + du, dv, out=out[:, 3])
    alive = (length > 2 * inset) & (width > 2 * inset)
    return out, alive


def bodies_overlap(polygon: FloatArray, corners: FloatArray, inset: float = 0.0) -> BoolArray:
    """Whether each object placement's interior meets each (inset) hand body.

    Parameters
    ----------
    polygon : ndarray, shape (..., V, 2)
        Object vertices in the palm frame.
    corners : ndarray, shape (B, 4, 2)
        Hand bodies.
    inset : float
        Tolerance (m): bodies are shrunk by it first, so contact and float
        error never count as overlap.

    Returns
    -------
    ndarray of bool, shape (..., B)
    """
    body, alive = inset_bodies(corners, inset)
    normals = body_edge_normals(body)  # (B, 4, 2)
    poly = np.asarray(polygon, dtype=float)
    # (a) object vertices strictly inside a body.
    rel = poly[..., :, None, None, :] - body[:, :, :]  # (..., V, B, 4, 2)
    side = np.sum(rel * normals, axis=-1)  # (..., V, B, 4)
    vert_in = np.any(np.all(side < 0, axis=-1), axis=-2)  # (..., B)
    # (b) body corners inside the object.
    flat = body.reshape(-1, 2)
    lead = poly.shape[:-2]
    pts = np.broadcast_to(flat, (*lead, flat.shape[0], 2))
    corner_in = points_in_polygon(pts, poly).reshape(*lead, body.shape[0], 4).any(axis=-1)
    # (c) edges crossing.
    pa = poly[..., :, None, None, :]
    pb = np.roll(poly, -1, axis=-2)[..., :, None, None, :]
    ba = body[:, :, :]
    bb = np.roll(body, -1, axis=1)
    cross = segments_intersect(pa, pb, ba, bb).any(axis=(-3, -1))  # (..., B)
    return np.asarray((vert_in | corner_in | cross) & alive)


@dataclass(frozen=True)
class BodySet:
    """Hand bodies prepared for :func:`overlap_any` (B bodies left after the inset).

    Edge ``4 b + k`` of body ``b`` runs from its corner ``k`` to corner ``k + 1``.

    Attributes
    ----------
    body : ndarray, shape (B, 4, 2)
        Inset corners.
    factor : ndarray, shape (N_FEATURES, 8B)
        With :attr:`~graspose.core.geometry.planar.PlacedPolygons.features`: first
        ``n . x - n . corner`` for each body edge (signed distance of each
        object vertex to its line), then ``d x (corner - x)`` for each body
        corner (the side of the object edge ``x -> x + d`` it lies on).
    corner_y : ndarray, shape (4B,)
    next_corner : ndarray, shape (4B,)
        Index of the next corner of the same body.
    """

    body: FloatArray
    factor: FloatArray
    corner_y: FloatArray
    next_corner: NDArray[np.int64]


def body_set(corners: FloatArray, inset: float) -> BodySet:
    """Bodies (B, 4, 2) inset by ``inset``, those the inset consumed left out."""
    body, alive = inset_bodies(corners, inset)
    body = body[alive]
    return body_set_of(body, body_edge_normals(body))


def body_set_of(body: FloatArray, edge_normals: FloatArray) -> BodySet:
    """The :class:`BodySet` of bodies (B, 4, 2) with their edge normals (B, 4, 2)."""
    normals = edge_normals.reshape(-1, 2)
    pts = body.reshape(-1, 2)
    n_e = pts.shape[0]
    factor = np.zeros((N_FEATURES, 2 * n_e))
    factor[F_X, :n_e] = normals[:, 0]
    factor[F_X + 1, :n_e] = normals[:, 1]
    factor[F_ONE, :n_e] = -(normals[:, 0] * pts[:, 0] + normals[:, 1] * pts[:, 1])
    factor[F_D, n_e:] = pts[:, 1]
    factor[F_D + 1, n_e:] = -pts[:, 0]
    factor[F_DXX, n_e:] = -1.0
    k = np.arange(n_e)
    return BodySet(
        body=body,
        factor=factor,
        corner_y=pts[:, 1].copy(),
        next_corner=(k // 4 * 4 + (k + 1) % 4).astype(np.int64),
    )


def overlap_any(bodies: BodySet, placed: PlacedPolygons) -> BoolArray:
    """Whether each object placement's interior meets any prepared body, (P,).

    The three tests of :func:`bodies_overlap` (an object vertex strictly inside
    a body, a body corner inside the object by crossing number, a proper edge
    crossing), every coefficient bilinear in the placement's features
    (``features . factor``):

    * ``side = n . x - offset`` is each vertex's signed distance to each body
      edge line;
    * an object edge and a body edge cross properly when the edge's ends lie
      strictly on both sides of the body edge line (``side`` at ``v`` and
      ``v + 1``) and the body edge's ends strictly on both sides of the object
      edge line (``d x (corner - x)``);
    * a body corner's ray crosses an object edge that straddles it when
      ``d x (corner - x)`` has the sign of ``d_y``.

    The compiled kernel (``_kernels.c``) does the tests for one placement or thousands.
    """
    n_p = placed.size
    hit = np.zeros(n_p, dtype=bool)
    if bodies.corner_y.shape[0] == 0 or n_p == 0:
        return hit
    kernels.overlaps(
        contiguous(placed.features),
        placed.points.shape[1],
        placed.features.shape[1],
        contiguous(bodies.factor),
        contiguous(bodies.corner_y),
        np.ascontiguousarray(bodies.next_corner, dtype=np.int64),
        contiguous(placed.points_f[:, 1]),
        contiguous(placed.nxt.reshape(-1, 2)[:, 1]),
        contiguous(placed.direction_f[:, 1]),
        hit,
    )
    return hit


def any_overlap(polygon: FloatArray, corners: FloatArray, inset: float = 0.0) -> BoolArray:
    """Whether each object placement (P, V, 2) meets any (inset) hand body; shape (P,).

    The same test as :func:`bodies_overlap` reduced over bodies.
    """
    poly = np.asarray(polygon, dtype=float)
    return overlap_any(body_set(corners, inset), placed_polygons(poly))
