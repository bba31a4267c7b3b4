"""Poses from three contact hypotheses (docs/solver.md).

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

import math

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.planar import SCALAR_TRIG, TWO_PI, mod_two_pi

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


def _det3_samples(v: list[list[list[float]]]) -> list[float]:
    """:func:`_det3` of the 3x3 matrices ``v[:][:][k]`` (rows, cols, samples), on floats."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = v
    return [
        a00 * (a11 * a22 - a12 * a21)
        - a01 * (a10 * a22 - a12 * a20)
        + a02 * (a10 * a21 - a11 * a20)
        for a00, a01, a02, a10, a11, a12, a20, a21, a22 in zip(
            m00, m01, m02, m10, m11, m12, m20, m21, m22, strict=True
        )
    ]


_K = np.arange(1, 4)
_COS_K = np.cos(np.outer(_K, _SAMPLE_THETA))  # (3, 7)
_SIN_K = np.sin(np.outer(_K, _SAMPLE_THETA))
_K_FLOAT = np.array([1.0, 2.0, 3.0])


def determinant_coefficients(triple_rows: FloatArray) -> FloatArray:
    """Trig coefficients (N, 7) = (a0, a1, b1, a2, b2, a3, b3) of ``det [A(theta) | b(theta)]``.

    Parameters
    ----------
    triple_rows : ndarray, shape (N, 3, 3, 3)
        Three hypothesis rows per triple (see :func:`ve_rows`).
    """
    vals = triple_rows @ _BASIS  # (N, 3 rows, 3 cols, 7)
    if vals.shape[0] <= 8:  # the determinants on floats (numpy's per-call overhead dominates)
        d = np.array([_det3_samples(v) for v in vals.tolist()]).reshape(-1, _N_SAMPLES)
    else:
        d = _det3(vals.transpose(0, 3, 1, 2))  # (N, 7)
    a0 = np.add.reduce(d, axis=1) / _N_SAMPLES  # d.mean(axis=1)
    ak = (2.0 / _N_SAMPLES) * d @ _COS_K.T  # (N, 3)
    bk = (2.0 / _N_SAMPLES) * d @ _SIN_K.T
    out = np.empty((d.shape[0], 7))
    out[:, 0] = a0
    out[:, 1::2] = ak
    out[:, 2::2] = bk
    return out


def _trig_eval(coef: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Value and derivative of trig polynomials coef (..., 7) at theta (...).

    The terms are summed in the order ``a0 + a1 cos + b1 sin + a2 cos 2t + ...``
    (the derivative likewise), one harmonic after the other.
    """
    a, b = coef[..., 1::2], coef[..., 2::2]  # (..., 3)
    kt = theta[..., None] * _K_FLOAT
    c, s = np.cos(kt), np.sin(kt)
    ac, bs = a * c, b * s
    val = coef[..., 0] + ac[..., 0] + bs[..., 0] + ac[..., 1] + bs[..., 1] + ac[..., 2] + bs[..., 2]
    dk = (-a * s + b * c) * _K_FLOAT
    der = dk[..., 0] + dk[..., 1] + dk[..., 2]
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
    c = np.empty((n, 7), dtype=complex)
    c[:, 3] = coef[:, 0]
    a, b = coef[:, 1::2], coef[:, 2::2]  # (N, 3): k = 1..3
    c[:, 4:] = 0.5 * (a - 1j * b)
    c[:, 2::-1] = 0.5 * (a + 1j * b)
    mag = np.abs(c) > rel_zero * scale[:, None]
    high = np.where(mag[:, 6], 3, np.where(mag[:, 5], 2, np.where(mag[:, 4], 1, 0)))
    high = np.where(degenerate, 0, high)
    for deg in (1, 2, 3):
        sel = (high == deg).ravel().nonzero()[0]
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
    # Newton polish of the real-theta roots, guarded: keep the eigenvalue root if
    # Newton wanders off.
    ri, ci = np.isfinite(theta).nonzero()
    if ri.size:
        t0 = theta[ri, ci]
        cf = coef[ri]
        if ri.size <= _SMALL:
            t = _polish_small(cf, t0)
        else:
            t = t0
            with np.errstate(divide="ignore", invalid="ignore"):
                for _ in range(3):
                    val, der = _trig_eval(cf, t)
                    step = np.where(np.abs(der) > 1e-300, val / der, 0.0)
                    # np.clip(step, -0.05, 0.05), without its wrapper
                    t = t - np.minimum(np.maximum(step, -0.05), 0.05)
        theta[ri, ci] = np.where(np.abs(t - t0) < 0.1, t, t0)
    # np.mod(theta + pi, 2 pi) - pi: the argument lies in [-0.15, 2 pi + 0.15]
    return mod_two_pi(theta + np.pi) - np.pi, degenerate


_SUB = {m: (np.arange(1, m), np.arange(m - 1)) for m in (2, 4, 6)}


def few_roots(coef: FloatArray, zero_tol: FloatArray, rel_zero: float = 1e-12) -> list[list[float]]:
    """:func:`determinant_roots` for a few polynomials, as lists of the finite roots.

    The same numpy calls build the companion matrices, find their eigenvalues
    and give every cosine and sine; the bookkeeping and the Newton steps run
    on Python floats in the same order, so the roots are the same to the last
    bit.

    Parameters
    ----------
    coef : ndarray, shape (N, 7)
    zero_tol : ndarray, shape (N,)

    Returns
    -------
    list of list of float
        Per polynomial, its real-theta roots in [-pi, pi), in eigenvalue order.
    """
    n = coef.shape[0]
    coef_l = coef.tolist()
    tol_l = zero_tol.tolist()
    c = np.empty((n, 7), dtype=complex)
    c[:, 3] = coef[:, 0]
    a, b = coef[:, 1::2], coef[:, 2::2]
    c[:, 4:] = 0.5 * (a - 1j * b)
    c[:, 2::-1] = 0.5 * (a + 1j * b)
    groups: dict[int, list[int]] = {}
    for i, (row, zt) in enumerate(zip(coef_l, tol_l, strict=True)):
        scale = max(abs(x) for x in row)
        if scale <= zt:  # identically zero: the triple does not fix the pose
            continue
        # |c_k| = |a_k - i b_k| / 2: the highest harmonic that is not negligible
        thr = rel_zero * scale
        high = next((k for k in (3, 2, 1) if 0.5 * math.hypot(row[2 * k - 1], row[2 * k]) > thr), 0)
        if high:
            groups.setdefault(high, []).append(i)
    found: list[list[float]] = [[] for _ in range(n)]
    for deg in (1, 2, 3):
        sel = groups.get(deg)
        if not sel:
            continue
        m = 2 * deg
        rows = c[sel] if len(sel) < n else c
        # the companion matrix of c_{3+deg} z^(2 deg) + ... + c_{3-deg}, highest power first
        comp = np.zeros((len(sel), m, m), dtype=complex)
        comp[:, 0, :] = (
            -rows[:, 3 + deg - 1 : 3 - deg - 1 if deg < 3 else None : -1]
            / rows[:, 3 + deg : 3 + deg + 1]
        )
        comp[:, _SUB[m][0], _SUB[m][1]] = 1.0
        z = np.linalg.eigvals(comp)
        on_circle = (np.abs(np.abs(z) - 1.0) <= UNIT_CIRCLE_TOL).tolist()
        angle = np.arctan2(z.imag, z.real).tolist()  # np.angle(z)
        for i, on, ang in zip(sel, on_circle, angle, strict=True):
            found[i] = [t for t, o in zip(ang, on, strict=True) if o]
    owner = [i for i, r in enumerate(found) for _ in r]
    if not owner:
        return found
    t0 = [t for r in found for t in r]
    if SCALAR_TRIG:
        t = [_polish_one(coef_l[i], ts) for i, ts in zip(owner, t0, strict=True)]
    else:
        t = _polish_small(coef[owner], np.array(t0)).tolist()
    out: list[list[float]] = [[] for _ in range(n)]
    for i, tp, ts in zip(owner, t, t0, strict=True):
        th = tp if abs(tp - ts) < 0.1 else ts
        x = th + np.pi  # np.mod(theta + pi, 2 pi) - pi, for x in [-2 pi, 4 pi)
        x = x + TWO_PI if x < 0.0 else (x - TWO_PI if x >= TWO_PI else x + 0.0)
        out[i].append(x - np.pi)
    return out


#: Root counts up to this are polished in plain floats (numpy's per-call overhead dominates).
_SMALL = 24


def _polish_small(coef: FloatArray, theta: FloatArray) -> FloatArray:
    """Three guarded Newton steps on roots theta (n,) of trig polynomials coef (n, 7).

    The arithmetic of :func:`_trig_eval` and the batched loop, in the same
    order, on Python floats (IEEE doubles, like numpy's); only the cosines and
    sines come from numpy.
    """
    if SCALAR_TRIG:
        pairs = zip(coef.tolist(), theta.tolist(), strict=True)
        return np.array([_polish_one(cf, tv) for cf, tv in pairs])
    t = theta
    rows = coef.tolist()
    for _ in range(3):
        kt = t[:, None] * _K_FLOAT
        cos_l, sin_l = np.cos(kt).tolist(), np.sin(kt).tolist()
        nxt = []
        for tv, cf, cs, sn in zip(t.tolist(), rows, cos_l, sin_l, strict=True):
            val = cf[0]
            der = 0.0
            for k in range(3):
                a, b = cf[2 * k + 1], cf[2 * k + 2]
                c, s = cs[k], sn[k]
                val = val + a * c + b * s
                der = der + (k + 1) * (-a * s + b * c)
            step = val / der if abs(der) > 1e-300 else 0.0
            nxt.append(tv - min(max(step, -0.05), 0.05))
        t = np.array(nxt)
    return t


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
    th = np.where(np.isnan(theta), 0.0, theta)  # np.nan_to_num (roots are never infinite)
    vals = _rows_at(triple_rows[:, None], th[..., None])  # (N, R, 3 rows, 3)
    A = vals[..., :2]
    b = vals[..., 2]
    ata = np.einsum("...ri,...rj->...ij", A, A)
    atb = np.einsum("...ri,...r->...i", A, b)
    det = ata[..., 0, 0] * ata[..., 1, 1] - ata[..., 0, 1] * ata[..., 1, 0]
    ok = np.isfinite(theta) & (det > 1e-10)
    safe = np.where(ok, det, 1.0)
    t = np.empty((*det.shape, 2))
    np.divide(ata[..., 1, 1] * atb[..., 0] - ata[..., 0, 1] * atb[..., 1], safe, out=t[..., 0])
    np.divide(ata[..., 0, 0] * atb[..., 1] - ata[..., 1, 0] * atb[..., 0], safe, out=t[..., 1])
    res = np.abs(np.einsum("...ri,...i->...r", A, t) - b).max(axis=-1)
    return t, res, ok


def _polish_one(cf: list[float], t: float) -> float:
    """:func:`_polish_small` of one root, cosines from :mod:`math` (``SCALAR_TRIG``)."""
    a1, b1, a2, b2, a3, b3 = cf[1:]
    for _ in range(3):
        t2, t3 = t * 2.0, t * 3.0
        c1, s1, c2, s2, c3, s3 = (
            math.cos(t),
            math.sin(t),
            math.cos(t2),
            math.sin(t2),
            math.cos(t3),
            math.sin(t3),
        )
        val = cf[0] + a1 * c1 + b1 * s1
        val = val + a2 * c2 + b2 * s2
        val = val + a3 * c3 + b3 * s3
        der = 0.0 + 1 * (-a1 * s1 + b1 * c1)
        der = der + 2 * (-a2 * s2 + b2 * c2)
        der = der + 3 * (-a3 * s3 + b3 * c3)
        step = val / der if abs(der) > 1e-300 else 0.0
        t = t - min(max(step, -0.05), 0.05)
    return t
