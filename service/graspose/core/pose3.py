"""Poses from three contact hypotheses (DESIGN.md §4.2).

For a fixed rotation ``theta`` every hypothesis is linear in the translation
``t``.  A vertex-on-face hypothesis VE(v, face line ``n . p = d``) reads
``n . t = d - n . R v``; a point-on-edge hypothesis EV(h, edge line
``m . u = c`` in the object frame) reads ``(R m) . t = (R m) . h - c``.  Each
row ``[a_x, a_y | b]`` has entries ``alpha + beta cos(theta) + gamma sin(theta)``,
so the determinant of three rows is a trigonometric polynomial of degree <= 3.
Its 7 coefficients come from 7 samples (an exact DFT), its roots from the
companion matrix of a degree-6 polynomial in ``z = exp(i theta)``; real-theta
roots are polished by Newton and ``t`` follows by least squares.

Everything here is vectorised over a batch of triples.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

_N_SAMPLES = 7
_SAMPLE_THETA = 2.0 * np.pi * np.arange(_N_SAMPLES) / _N_SAMPLES
_BASIS = np.stack([np.ones(_N_SAMPLES), np.cos(_SAMPLE_THETA), np.sin(_SAMPLE_THETA)])  # (3, 7)
#: Roots this far off the unit circle still count as real-theta (near double roots under noise).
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


def _rows_at(rows: FloatArray, theta: FloatArray) -> FloatArray:
    """Evaluate row coefficients (..., 3, 3) at angles theta (...) -> (..., 3)."""
    return np.asarray(
        rows[..., 0]
        + rows[..., 1] * np.cos(theta)[..., None]
        + rows[..., 2] * np.sin(theta)[..., None]
    )


def _det3(m: FloatArray) -> FloatArray:
    """Determinants of (..., 3, 3) matrices, explicitly."""
    return np.asarray(
        m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
        - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
        + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
    )


def determinant_coefficients(triple_rows: FloatArray) -> FloatArray:
    """Trig coefficients (N, 7) = (a0, a1, b1, a2, b2, a3, b3) of ``det [A(theta) | b(theta)]``.

    Parameters
    ----------
    triple_rows : ndarray, shape (N, 3, 3, 3)
        Three hypothesis rows per triple (see :func:`ve_rows`).
    """
    vals = triple_rows @ _BASIS  # (N, 3 rows, 3 cols, 7)
    mats = np.moveaxis(vals, -1, 1)  # (N, 7, 3, 3)
    d = _det3(mats)  # (N, 7)
    k = np.arange(1, 4)
    cos_k = np.cos(np.outer(k, _SAMPLE_THETA))  # (3, 7)
    sin_k = np.sin(np.outer(k, _SAMPLE_THETA))
    a0 = d.mean(axis=1)
    ak = (2.0 / _N_SAMPLES) * d @ cos_k.T  # (N, 3)
    bk = (2.0 / _N_SAMPLES) * d @ sin_k.T
    out = np.empty((d.shape[0], 7))
    out[:, 0] = a0
    out[:, 1::2] = ak
    out[:, 2::2] = bk
    return out


def _trig_eval(coef: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Value and derivative of trig polynomials coef (..., 7) at theta (...)."""
    val = coef[..., 0].copy()
    der = np.zeros_like(val)
    for k in range(1, 4):
        a, b = coef[..., 2 * k - 1], coef[..., 2 * k]
        c, s = np.cos(k * theta), np.sin(k * theta)
        val = val + a * c + b * s
        der = der + k * (-a * s + b * c)
    return val, der


def determinant_roots(
    coef: FloatArray, zero_tol: FloatArray | float, rel_zero: float = 1e-12
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Real roots theta of trig polynomials.

    Parameters
    ----------
    coef : ndarray, shape (N, 7)
    zero_tol : float or ndarray, shape (N,)
        A polynomial whose coefficients are all below this is identically zero.
    rel_zero : float
        Leading coefficients below ``rel_zero * max|coef|`` are dropped.

    Returns
    -------
    theta : ndarray, shape (N, 6)
        Root angles in [-pi, pi) (NaN where there is none).
    degenerate : ndarray of bool, shape (N,)
        True where the polynomial is identically zero (the triple does not fix the pose).
    """
    n = coef.shape[0]
    theta = np.full((n, 6), np.nan)
    scale = np.max(np.abs(coef), axis=1)
    degenerate = scale <= zero_tol
    # complex coefficients c_k of z^(k+3), k = -3..3
    c = np.zeros((n, 7), dtype=complex)
    c[:, 3] = coef[:, 0]
    for k in range(1, 4):
        a, b = coef[:, 2 * k - 1], coef[:, 2 * k]
        c[:, 3 + k] = 0.5 * (a - 1j * b)
        c[:, 3 - k] = 0.5 * (a + 1j * b)
    mag = np.abs(c) > rel_zero * scale[:, None]
    high = np.where(mag[:, 6], 3, np.where(mag[:, 5], 2, np.where(mag[:, 4], 1, 0)))
    high = np.where(degenerate, 0, high)
    for deg in (1, 2, 3):
        sel = np.nonzero(high == deg)[0]
        if sel.size == 0:
            continue
        poly = c[sel][:, 3 - deg : 3 + deg + 1][:, ::-1]  # highest power first, degree 2*deg
        m = 2 * deg
        comp = np.zeros((sel.size, m, m), dtype=complex)
        comp[:, 0, :] = -poly[:, 1:] / poly[:, 0:1]
        comp[:, np.arange(1, m), np.arange(m - 1)] = 1.0
        z = np.linalg.eigvals(comp)  # (S, m)
        on_circle = np.abs(np.abs(z) - 1.0) <= UNIT_CIRCLE_TOL
        theta[sel, :m] = np.where(on_circle, np.angle(z), np.nan)
    # Newton polish, guarded: keep the eigenvalue root if Newton wanders off.
    t = theta.copy()
    cf = np.broadcast_to(coef[:, None, :], (n, 6, 7))
    for _ in range(3):
        val, der = _trig_eval(cf, np.nan_to_num(t))
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(np.abs(der) > 1e-300, val / der, 0.0)
        t = t - np.clip(step, -0.05, 0.05)
    theta = np.where(np.abs(t - theta) < 0.1, t, theta)
    return np.mod(theta + np.pi, 2 * np.pi) - np.pi, degenerate


def translations(
    triple_rows: FloatArray, theta: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Least-squares translation for each triple at each root.

    Parameters
    ----------
    triple_rows : ndarray, shape (N, 3, 3, 3)
    theta : ndarray, shape (N, R)

    Returns
    -------
    t : ndarray, shape (N, R, 2)
    residual : ndarray, shape (N, R)
        Largest absolute row residual (metres: rows have unit normals).
    ok : ndarray of bool, shape (N, R)
        Finite root and a well-conditioned 2x2 system.
    """
    th = np.nan_to_num(theta)
    vals = _rows_at(triple_rows[:, None], th[..., None])  # (N, R, 3 rows, 3)
    A = vals[..., :2]
    b = vals[..., 2]
    ata = np.einsum("...ri,...rj->...ij", A, A)
    atb = np.einsum("...ri,...r->...i", A, b)
    det = ata[..., 0, 0] * ata[..., 1, 1] - ata[..., 0, 1] * ata[..., 1, 0]
    ok = np.isfinite(theta) & (det > 1e-10)
    safe = np.where(ok, det, 1.0)
    tx = (ata[..., 1, 1] * atb[..., 0] - ata[..., 0, 1] * atb[..., 1]) / safe
    ty = (ata[..., 0, 0] * atb[..., 1] - ata[..., 1, 0] * atb[..., 0]) / safe
    t = np.stack([tx, ty], axis=-1)
    res = np.max(np.abs(np.einsum("...ri,...i->...r", A, t) - b), axis=-1)
    return t, res, ok
