"""Overlap between the object polygon and the hand's rectangular bodies."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry import points_in_polygon, segments_intersect
from graspose.core.kinematics import body_edge_normals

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
    length = np.linalg.norm(c1 - c0, axis=-1)
    width = np.linalg.norm(c3 - c0, axis=-1)
    u = (c1 - c0) / length[:, None]
    v = (c3 - c0) / width[:, None]
    du = inset * u
    dv = inset * v
    out = np.stack(
        [
            corners[:, 0] + du + dv,
            corners[:, 1] - du + dv,
            corners[:, 2] - du - dv,
            corners[:, 3] + du - dv,
        ],
        axis=1,
    )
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


def any_overlap(polygon: FloatArray, corners: FloatArray, inset: float = 0.0) -> BoolArray:
    """Whether each object placement (P, V, 2) meets any (inset) hand body; shape (P,).

    The same test as :func:`bodies_overlap` reduced over bodies, staged so the
    cheap vertex-containment test settles most placements before the edge
    crossings are computed.
    """
    body, alive = inset_bodies(corners, inset)
    body = body[alive]
    poly = np.asarray(polygon, dtype=float)
    n_p = poly.shape[0]
    hit = np.zeros(n_p, dtype=bool)
    if body.shape[0] == 0 or n_p == 0:
        return hit
    normals = body_edge_normals(body)  # (B, 4, 2)
    offsets = np.sum(normals * body, axis=-1)  # (B, 4)
    side = np.einsum("pvk,bek->pvbe", poly, normals) - offsets  # (P, V, B, 4)
    hit |= np.any(np.all(side < 0, axis=-1), axis=(1, 2))
    rest = np.nonzero(~hit)[0]
    if rest.size:
        flat = body.reshape(-1, 2)
        pts = np.broadcast_to(flat, (rest.size, flat.shape[0], 2))
        hit[rest] |= points_in_polygon(pts, poly[rest]).any(axis=-1)
    rest = np.nonzero(~hit)[0]
    if rest.size:
        pa = poly[rest][:, :, None, None, :]
        pb = np.roll(poly[rest], -1, axis=-2)[:, :, None, None, :]
        hit[rest] |= segments_intersect(pa, pb, body, np.roll(body, -1, axis=1)).any(axis=(1, 2, 3))
    return hit
