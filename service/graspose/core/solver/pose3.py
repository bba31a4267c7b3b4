"""Poses from three contact hypotheses (docs/solver.md).

For a fixed rotation ``theta`` every hypothesis is linear in the translation
``t``.  A vertex-on-face hypothesis VE(v, face line ``n . p = d``) reads
``n . t = d - n . R v``; a point-on-edge hypothesis EV(h, edge line
``m . u = c`` in the object frame) reads ``(R m) . t = (R m) . h - c``.  Each
row ``[a_x, a_y | b]`` has entries ``alpha + beta cos(theta) + gamma sin(theta)``,
so the determinant of three rows is a trigonometric polynomial of degree <= 3.
Its 7 coefficients come from 7 samples (an exact DFT), its roots from a degree-6
polynomial in ``z = exp(i theta)`` (Aberth-Ehrlich iteration); real-theta roots
are polished by Newton and ``t`` follows by least squares.

The rows are built here; the roots and translations are the compiled kernel's
(``_kernels.c``, :mod:`~graspose.core.kernels`), one implementation for
one triple and for thousands.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from graspose.core.kernels import kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Roots this far off the unit circle still count as real-theta (near double roots under
#: noise); the kernel's ``UNIT_CIRCLE_TOL``.
UNIT_CIRCLE_TOL = 2e-2


def ve_rows(vertex: FloatArray, normal: FloatArray, offset: FloatArray) -> FloatArray:
    """Row coefficients (N, 3, 3) of VE hypotheses.

    Parameters
    ----------
    vertex : ndarray, shape (N, 2)
        Object vertex in the object frame.
    normal : ndarray, shape (N, 2)
        Unit normal of the hand face line, pointing away from the hand body.
    offset : ndarray, shape (N,)
        ``d`` in ``n . p = d``.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        ``rows[i, col, k]``: column ``col`` (t_x, t_y, rhs) coefficient of
        basis ``k`` (1, cos, sin).
    """
    n = vertex.shape[0]
    rows = np.zeros((n, 3, 3))
    rows[:, 0, 0] = normal[:, 0]
    rows[:, 1, 0] = normal[:, 1]
    rows[:, 2, 0] = offset
    rows[:, 2, 1] = -(normal[:, 0] * vertex[:, 0] + normal[:, 1] * vertex[:, 1])
    rows[:, 2, 2] = -(normal[:, 1] * vertex[:, 0] - normal[:, 0] * vertex[:, 1])
    return rows


def ev_rows(point: FloatArray, normal: FloatArray, offset: FloatArray) -> FloatArray:
    """Row coefficients (N, 3, 3) of EV hypotheses.

    Parameters
    ----------
    point : ndarray, shape (N, 2)
        Hand point in the palm frame.
    normal : ndarray, shape (N, 2)
        Outward unit normal ``m`` of the object edge, object frame.
    offset : ndarray, shape (N,)
        ``c`` in ``m . u = c`` (object frame).
    """
    n = point.shape[0]
    rows = np.zeros((n, 3, 3))
    mx, my = normal[:, 0], normal[:, 1]
    # R m = (mx cos - my sin, mx sin + my cos)
    rows[:, 0, 1] = mx
    rows[:, 0, 2] = -my
    rows[:, 1, 1] = my
    rows[:, 1, 2] = mx
    rows[:, 2, 0] = -offset
    rows[:, 2, 1] = mx * point[:, 0] + my * point[:, 1]
    rows[:, 2, 2] = -my * point[:, 0] + mx * point[:, 1]
    return rows


def triple_roots(
    triple_rows: FloatArray, rel_zero_tol: float = 1e-12
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
    """Every real-theta pose of each triple, with its translation and residual.

    Parameters
    ----------
    triple_rows : ndarray, shape (N, 3, 3, 3)
        Three hypothesis rows per triple (see :func:`ve_rows`).
    rel_zero_tol : float
        A determinant whose coefficients are all below this share of the triple's largest
        row entry is identically zero.

    Returns
    -------
    theta : ndarray, shape (N, 6)
        Root angles in [-pi, pi), finite ones first, NaN after.
    t : ndarray, shape (N, 6, 2)
        Least-squares translation at each root.
    residual : ndarray, shape (N, 6)
        Largest absolute row residual (metres: rows have unit normals); inf where not ``ok``.
    ok : ndarray of bool, shape (N, 6)
        A finite root and a well-conditioned 2x2 system.
    degenerate : ndarray of bool, shape (N,)
        The determinant is identically zero (the triple does not fix the pose).
    """
    rows = np.ascontiguousarray(triple_rows, dtype=np.float64)
    if rows.ndim != 4 or rows.shape[1:] != (3, 3, 3):
        raise ValueError(f"triple_rows must have shape (N, 3, 3, 3), got {rows.shape}")
    n = rows.shape[0]
    theta = np.empty((n, 6))
    t = np.empty((n, 6, 2))
    residual = np.empty((n, 6))
    ok = np.empty((n, 6), dtype=bool)
    degenerate = np.empty(n, dtype=bool)
    kernels.roots(rows, float(rel_zero_tol), theta, t, residual, ok, degenerate)
    return theta, t, residual, ok, degenerate
