"""Exact first-touch angles of rotating hand bodies against a static polygon.

A joint turning by ``delta`` carries a set of rectangles about its pivot.  The
first touch with the object happens when a body corner enters the object
through one of its edges, or an object vertex enters a body through one of the
body's edges.  Each such event solves ``K + A cos(delta) + B sin(delta) = 0``
in closed form, so the angle is exact to float precision (no stepping).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry import polygon_edge_normals
from graspose.core.kinematics import body_edge_normals

FloatArray = NDArray[np.float64]

TWO_PI = 2.0 * np.pi
#: A contact this close (m) at the start of a sweep counts as touching.
TOUCH_EPS = 1e-10
_ANGLE_EPS = 1e-12
_SEG_EPS = 1e-9


def _entering_roots(K: FloatArray, A: FloatArray, B: FloatArray, touch_eps: float) -> FloatArray:
    """Smallest delta >= 0 where ``f = K + A cos + B sin`` goes from > 0 to < 0 (inf if none).

    ``f(0) = K + A`` is the signed distance of the point to the edge line at the
    start; a start already on the line and moving inward (``f'(0) = B < 0``)
    returns 0.
    """
    rho = np.hypot(A, B)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = -K / rho
        alpha = np.arccos(np.clip(ratio, -1.0, 1.0))
    phi = np.arctan2(B, A)
    delta = np.mod(phi + alpha, TWO_PI)
    delta = np.where(delta > TWO_PI - _ANGLE_EPS, delta - TWO_PI, delta)
    ok = (rho > 0) & (np.abs(ratio) <= 1.0)
    delta = np.where(ok, np.maximum(delta, 0.0), np.inf)
    f0 = K + A
    start = (np.abs(f0) <= touch_eps) & (B < 0)
    return np.asarray(np.where(start, 0.0, delta))


def first_touch(
    moving: FloatArray,
    pivot: FloatArray,
    sense: float,
    polygon: FloatArray,
    delta_max: float,
    touch_eps: float = TOUCH_EPS,
) -> FloatArray:
    """First angle at which rotating bodies touch a static polygon.

    Parameters
    ----------
    moving : ndarray, shape (K, 4, 2)
        Corners of the rectangles carried by the joint (kinematics order).
    pivot : ndarray, shape (2,)
        The joint's position.
    sense : float
        +1 to turn counter-clockwise, -1 clockwise.
    polygon : ndarray, shape (..., V, 2)
        The object's vertices in the palm frame (CCW); leading axes batch over
        object placements.
    delta_max : float
        The joint's remaining travel (rad).

    Returns
    -------
    ndarray, shape (...)
        The first-touch turn angle in [0, delta_max], or ``inf`` when the joint
        reaches ``delta_max`` without touching.
    """
    pivot = np.asarray(pivot, dtype=float)
    poly = np.asarray(polygon, dtype=float)
    a = poly
    b = np.roll(poly, -1, axis=-2)
    m = polygon_edge_normals(poly)  # (..., V, 2)
    ab = b - a
    ab2 = np.sum(ab * ab, axis=-1)

    # Type 1: moving corners entering the object through an object edge.
    r = moving.reshape(-1, 2) - pivot  # (M, 2)
    perp_r = np.stack([-r[:, 1], r[:, 0]], axis=-1)
    K1 = np.sum(m * (pivot - a), axis=-1)[..., None, :]  # (..., 1, V)
    A1 = np.einsum("...vk,mk->...mv", m, r)
    B1 = sense * np.einsum("...vk,mk->...mv", m, perp_r)
    d1 = _entering_roots(K1, A1, B1, touch_eps)  # (..., M, V)
    d1 = np.where(d1 <= delta_max + _ANGLE_EPS, d1, np.inf)
    c1 = np.cos(sense * np.where(np.isfinite(d1), d1, 0.0))
    s1 = np.sin(sense * np.where(np.isfinite(d1), d1, 0.0))
    px = pivot[0] + c1 * r[:, 0, None] - s1 * r[:, 1, None]
    py = pivot[1] + s1 * r[:, 0, None] + c1 * r[:, 1, None]
    t1 = (
        (px - a[..., None, :, 0]) * ab[..., None, :, 0]
        + (py - a[..., None, :, 1]) * ab[..., None, :, 1]
    ) / ab2[..., None, :]
    d1 = np.where((t1 >= -_SEG_EPS) & (t1 <= 1 + _SEG_EPS), d1, np.inf)
    best = np.min(d1, axis=(-2, -1))

    # Type 2: object vertices entering a moving body through one of its edges.
    ea = moving.reshape(-1, 2)  # edge starts: corner k of each body
    eb = np.roll(moving, -1, axis=1).reshape(-1, 2)
    em = body_edge_normals(moving).reshape(-1, 2)
    eab = eb - ea
    eab2 = np.sum(eab * eab, axis=-1)
    rq = poly - pivot  # (..., V, 2)
    K2 = np.sum(em * (pivot - ea), axis=-1)  # (E,)
    A2 = np.einsum("...vk,ek->...ve", rq, em)
    perp_q = np.stack([-rq[..., 1], rq[..., 0]], axis=-1)
    B2 = -sense * np.einsum("...vk,ek->...ve", perp_q, em)
    d2 = _entering_roots(K2, A2, B2, touch_eps)  # (..., V, E)
    d2 = np.where(d2 <= delta_max + _ANGLE_EPS, d2, np.inf)
    c2 = np.cos(-sense * np.where(np.isfinite(d2), d2, 0.0))
    s2 = np.sin(-sense * np.where(np.isfinite(d2), d2, 0.0))
    qx = pivot[0] + c2 * rq[..., :, 0, None] - s2 * rq[..., :, 1, None]
    qy = pivot[1] + s2 * rq[..., :, 0, None] + c2 * rq[..., :, 1, None]
    t2 = ((qx - ea[:, 0]) * eab[:, 0] + (qy - ea[:, 1]) * eab[:, 1]) / eab2
    d2 = np.where((t2 >= -_SEG_EPS) & (t2 <= 1 + _SEG_EPS), d2, np.inf)
    best = np.minimum(best, np.min(d2, axis=(-2, -1)))
    return np.asarray(np.where(best <= delta_max + _ANGLE_EPS, np.minimum(best, delta_max), np.inf))


def first_touch_batch(
    moving: FloatArray,
    pivot: FloatArray,
    sense: FloatArray,
    polygon: FloatArray,
    delta_max: FloatArray,
    touch_eps: float = TOUCH_EPS,
) -> FloatArray:
    """:func:`first_touch` for J joints at once against P object placements.

    Parameters
    ----------
    moving : ndarray, shape (J, K, 4, 2)
        Bodies carried by each joint (pad by repeating a body).
    pivot : ndarray, shape (J, 2)
    sense : ndarray, shape (J,)
    polygon : ndarray, shape (P, V, 2)
    delta_max : ndarray, shape (J,)

    Returns
    -------
    ndarray, shape (J, P)
        First-touch angles in [0, delta_max], ``inf`` where the joint is free.
    """
    n_j = moving.shape[0]
    pts = moving.reshape(n_j, -1, 2)  # (J, M, 2)
    a = polygon
    b = np.roll(polygon, -1, axis=-2)
    m = polygon_edge_normals(polygon)  # (P, V, 2)
    ab = b - a
    ab2 = np.sum(ab * ab, axis=-1)  # (P, V)
    sj = sense[:, None, None, None]
    dmax = delta_max[:, None, None, None]
    cx, cy = pivot[:, 0, None, None, None], pivot[:, 1, None, None, None]

    # Type 1: body corners entering the object through an object edge, (J, P, M, V).
    r = pts - pivot[:, None, :]
    perp_r = np.stack([-r[..., 1], r[..., 0]], axis=-1)
    K1 = (np.einsum("pvk,jk->jpv", m, pivot) - np.sum(m * a, axis=-1))[:, :, None, :]
    A1 = np.einsum("pvk,jmk->jpmv", m, r)
    B1 = sj * np.einsum("pvk,jmk->jpmv", m, perp_r)
    d1 = _entering_roots(K1, A1, B1, touch_eps)
    d1 = np.where(d1 <= dmax + _ANGLE_EPS, d1, np.inf)
    ang = sj * np.where(np.isfinite(d1), d1, 0.0)
    c1, s1 = np.cos(ang), np.sin(ang)
    rx, ry = r[:, None, :, None, 0], r[:, None, :, None, 1]
    px = cx + c1 * rx - s1 * ry
    py = cy + s1 * rx + c1 * ry
    t1 = (
        (px - a[None, :, None, :, 0]) * ab[None, :, None, :, 0]
        + (py - a[None, :, None, :, 1]) * ab[None, :, None, :, 1]
    ) / ab2[None, :, None, :]
    d1 = np.where((t1 >= -_SEG_EPS) & (t1 <= 1 + _SEG_EPS), d1, np.inf)
    best = np.min(d1, axis=(-2, -1))

    # Type 2: object vertices entering a body through one of its edges, (J, P, V, E).
    ea = pts
    eb = np.roll(moving, -1, axis=2).reshape(n_j, -1, 2)
    em = body_edge_normals(moving).reshape(n_j, -1, 2)
    eab = eb - ea
    eab2 = np.sum(eab * eab, axis=-1)  # (J, E)
    rq = polygon[None] - pivot[:, None, None, :]  # (J, P, V, 2)
    perp_q = np.stack([-rq[..., 1], rq[..., 0]], axis=-1)
    K2 = np.sum(em * (pivot[:, None, :] - ea), axis=-1)[:, None, None, :]  # (J, 1, 1, E)
    A2 = np.einsum("jpvk,jek->jpve", rq, em)
    B2 = -sj * np.einsum("jpvk,jek->jpve", perp_q, em)
    d2 = _entering_roots(K2, A2, B2, touch_eps)
    d2 = np.where(d2 <= dmax + _ANGLE_EPS, d2, np.inf)
    ang2 = -sj * np.where(np.isfinite(d2), d2, 0.0)
    c2, s2 = np.cos(ang2), np.sin(ang2)
    qx_r, qy_r = rq[..., 0, None], rq[..., 1, None]
    qx = cx + c2 * qx_r - s2 * qy_r
    qy = cy + s2 * qx_r + c2 * qy_r
    t2 = (
        (qx - ea[:, None, None, :, 0]) * eab[:, None, None, :, 0]
        + (qy - ea[:, None, None, :, 1]) * eab[:, None, None, :, 1]
    ) / eab2[:, None, None, :]
    d2 = np.where((t2 >= -_SEG_EPS) & (t2 <= 1 + _SEG_EPS), d2, np.inf)
    best = np.minimum(best, np.min(d2, axis=(-2, -1)))
    limit = delta_max[:, None]
    return np.asarray(np.where(best <= limit + _ANGLE_EPS, np.minimum(best, limit), np.inf))
