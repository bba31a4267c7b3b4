"""Exact first-touch angles of rotating hand bodies against a static polygon.

A joint turning by ``delta`` carries a set of rectangles about its pivot.  The
first touch with the object happens when a body corner enters the object
through one of its edges, or an object vertex enters a body through one of the
body's edges.  Each such event solves ``K + A cos(delta) + B sin(delta) = 0``
in closed form, so the angle is exact to float precision (no stepping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import body_edge_normals
from graspose.core.geometry.planar import (
    F_D,
    F_D2,
    F_DX,
    F_M,
    F_MX,
    F_ONE,
    F_X,
    N_FEATURES,
    TWO_PI,
    PlacedPolygons,
    mod_two_pi,
    polygon_edge_normals,
)
from graspose.core.kernels import contiguous, kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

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
    delta = mod_two_pi(phi + alpha)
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


@dataclass(frozen=True)
class SweepRows:
    """The moving features of a set of joint sweeps, flattened to R rows.

    Rows ``[0, n_corner)`` are body corners (they enter the object through an
    object edge); rows ``[n_corner, R)`` are body edges (an object vertex
    enters the body through them).  Every row carries its joint's pivot, turn
    sense and limit, so all joints are tested in one pass.  The root and
    segment coefficients are bilinear in (object feature, row): they are
    ``features @ factor`` (:class:`~graspose.core.geometry.planar.PlacedPolygons`).

    Attributes
    ----------
    n_corner : int
    limit : ndarray, shape (R,)
        A first touch below this angle (rad) counts.
    roots : ndarray, shape (N_FEATURES, 3R)
        Columns ``3 r + (0, 1, 2)``: ``K, A, B`` of row r's crossing function
        ``K + A cos(delta) + B sin(delta)`` (signed distance of the rotating
        point to the line, ``delta`` the joint's turn).
    segment : ndarray, shape (N_FEATURES, 4R)
        Columns ``4 r + (0, 1, 2, 3)``: ``G, U, W, L`` with ``(q(delta) - a) . d
        = G + U cos(delta) + W sin(delta)`` and ``L = |d|^2`` for the segment
        ``a -> a + d`` the point crosses.
    """

    n_corner: int
    limit: FloatArray
    roots: FloatArray
    segment: FloatArray

    @property
    def size(self) -> int:
        return int(self.limit.shape[0])


def sweep_rows(
    bodies: FloatArray,
    owner: list[int],
    pivot: FloatArray,
    sense: FloatArray,
    limit: FloatArray,
    normals: FloatArray | None = None,
) -> SweepRows:
    """Flatten joints' moving bodies into :class:`SweepRows`.

    Parameters
    ----------
    bodies : ndarray, shape (N, 4, 2)
        The bodies the joints carry.
    owner : list of int
        The joint (0..J-1) of each body.
    pivot : ndarray, shape (J, 2)
    sense : ndarray, shape (J,)
    limit : ndarray, shape (J,)
    normals : ndarray, shape (N, 4, 2), optional
        :func:`~graspose.core.geometry.kinematics.body_edge_normals` of ``bodies``, if known.
    """
    owner4 = np.repeat(np.array(owner, dtype=np.int64), 4)  # joint of each corner / edge
    corners = bodies.reshape(-1, 2)
    piv = pivot[owner4]
    sen = sense[owner4]
    lim = limit[owner4]
    r1 = corners.shape[0]
    n_r = 2 * r1
    # corners: the point rel = corner - pivot turns by sense * delta about the pivot
    rel = corners - piv
    prx, pry = sen * -rel[:, 1], sen * rel[:, 0]  # sense * perp(rel)
    # body edges: in the body frame the vertex turns by -sense * delta about the pivot
    eb = np.concatenate([bodies[:, 1:], bodies[:, :1]], axis=1).reshape(-1, 2)
    n = (body_edge_normals(bodies) if normals is None else normals).reshape(-1, 2)
    d = eb - corners
    dp = piv - corners
    sig = -sen
    cn = piv[:, 0] * n[:, 0] + piv[:, 1] * n[:, 1]
    c_rot_n = piv[:, 0] * n[:, 1] - piv[:, 1] * n[:, 0]  # pivot . rot(n), rot(u) = (u_y, -u_x)
    cd = piv[:, 0] * d[:, 0] + piv[:, 1] * d[:, 1]
    c_rot_d = piv[:, 0] * d[:, 1] - piv[:, 1] * d[:, 0]
    one = np.ones(r1)
    # (feature, block, values) of the corner columns, then of the edge columns:
    # K, A, B (blocks 0-2), G, U, W, |d|^2 (blocks 3-6), as in the class docstring
    corner_part = [
        (F_M, 0, piv[:, 0]),  # K: m . pivot - m . x
        (F_M + 1, 0, piv[:, 1]),
        (F_MX, 0, -one),
        (F_M, 1, rel[:, 0]),  # A: m . rel
        (F_M + 1, 1, rel[:, 1]),
        (F_M, 2, prx),  # B: sense m . perp(rel)
        (F_M + 1, 2, pry),
        (F_D, 3, piv[:, 0]),  # G: d . pivot - d . x
        (F_D + 1, 3, piv[:, 1]),
        (F_DX, 3, -one),
        (F_D, 4, rel[:, 0]),  # U: d . rel
        (F_D + 1, 4, rel[:, 1]),
        (F_D, 5, prx),  # W: sense d . perp(rel)
        (F_D + 1, 5, pry),
        (F_D2, 6, one),  # |d|^2 of the object edge
    ]
    edge_part = [
        (F_ONE, 0, n[:, 0] * dp[:, 0] + n[:, 1] * dp[:, 1]),  # K: n . (pivot - start)
        (F_X, 1, n[:, 0]),  # A: (x - pivot) . n
        (F_X + 1, 1, n[:, 1]),
        (F_ONE, 1, -cn),
        (F_X, 2, sig * n[:, 1]),  # B: -sense (x - pivot) . rot(n)
        (F_X + 1, 2, -sig * n[:, 0]),
        (F_ONE, 2, -sig * c_rot_n),
        (F_ONE, 3, d[:, 0] * dp[:, 0] + d[:, 1] * dp[:, 1]),  # G: d . (pivot - start)
        (F_X, 4, d[:, 0]),  # U: (x - pivot) . d
        (F_X + 1, 4, d[:, 1]),
        (F_ONE, 4, -cd),
        (F_X, 5, sig * d[:, 1]),  # W: -sense (x - pivot) . rot(d)
        (F_X + 1, 5, -sig * d[:, 0]),
        (F_ONE, 5, -sig * c_rot_d),
        (F_ONE, 6, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]),  # |d|^2 of the body edge
    ]
    f = np.zeros((N_FEATURES, n_r, 7))  # (feature, row, block): the factors' final layout
    for part, cols in ((corner_part, slice(0, r1)), (edge_part, slice(r1, n_r))):
        for feature, block, values in part:
            f[feature, cols, block] = values
    return SweepRows(
        n_corner=r1,
        limit=np.concatenate([lim, lim]),
        roots=np.ascontiguousarray(f[:, :, :3]).reshape(N_FEATURES, 3 * n_r),
        segment=np.ascontiguousarray(f[:, :, 3:]).reshape(N_FEATURES, 4 * n_r),
    )


def touches_before(
    rows: SweepRows, placed: PlacedPolygons, touch_eps: float = TOUCH_EPS
) -> BoolArray:
    """Whether any row's sweep touches each object placement below the row's limit, (P,).

    The test of :func:`first_touch` reduced to the question verification asks (a first
    touch below ``limit``) for many placements: the same entering roots and segment test,
    every coefficient bilinear in the placement's features (``features . roots``,
    ``features . segment``).  Only (row, object feature) pairs whose line the point's
    circle can reach go through the trigonometry: a root exists where ``|K| <= hypot(A, B)``
    or the point starts on the line (``|K + A| <= touch_eps``), tested squared and widened
    relatively (float error) and absolutely (the start case: the largest ``2 rho eps + eps^2
    - 1e-9 rho^2`` over ``rho`` is ``eps^2 (1e9 + 1)``).  A root just short of a full turn
    wraps to 0; a point starting on the line and moving inward enters at 0.  The compiled
    kernel (``_kernels.c``) does the tests for one placement or thousands.
    """
    n_p, n_v = placed.size, placed.points.shape[1]
    out = np.zeros(n_p, dtype=bool)
    if n_p == 0 or rows.size == 0:
        return out
    kernels.touched(
        contiguous(placed.features),
        n_v,
        placed.features.shape[1],
        contiguous(rows.roots),
        contiguous(rows.segment),
        contiguous(rows.limit),
        float(touch_eps),
        out,
    )
    return out
