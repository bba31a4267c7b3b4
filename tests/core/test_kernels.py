"""The compiled placement kernel (``_kernels.c``) against numpy oracles written here.

The oracles are the numpy code the kernel replaced: the companion-matrix roots of each
triple's determinant (LAPACK's eigenvalues, where the kernel iterates Aberth-Ehrlich), and
the batched acceptance tests of a root (translation, residual, segments, orientation masks,
open sides).  They share no code with the kernel.  Roots agree to 1e-9 except at
near-double roots, which only a tolerance of about the square root of the float epsilon
determines (docs/kernels.md, "Numerical parity"); the tests say so where they allow it.

The blocked test's kernel is held to a pair-by-pair numpy oracle of the same rules.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.typing import NDArray

from graspose.core import kernels as compiled
from graspose.core.geometry.overlap import BodySet, overlap_any
from graspose.core.geometry.planar import (
    PlacedPolygons,
    placed_polygons,
    point_segment_distance,
    point_segment_max_distance,
    segment_segment_range,
    world_from_object,
)
from graspose.core.geometry.sweep import TOUCH_EPS, SweepRows, touches_before
from graspose.core.model import GraspReading, SolveOptions
from graspose.core.simulation.scenarios import Scenario, random_scenario
from graspose.core.solver import verify
from graspose.core.solver.hypotheses import (
    THETA_BINS,
    VE,
    Hypotheses,
    build_hypotheses,
    consistent_triples,
    pair_consistency,
)
from graspose.core.solver.placement import place_triples
from graspose.core.solver.pose3 import UNIT_CIRCLE_TOL, triple_roots
from graspose.core.solver.resolve import _table_for_triples
from graspose.core.solver.search import (
    anchor_bodies,
    object_shape,
    orientation_slack,
    request_state,
    solve,
)
from graspose.core.solver.verify import Tolerances

SEEDS = range(12)
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


def _scenario(seed: int) -> Scenario:
    rng = np.random.default_rng(1000 + seed)
    return random_scenario(
        rng, n_fingers=2 + seed % 2, n_links=2 + seed % 2, n_vertices=4 + seed % 4
    )


def _reading(sc: Scenario) -> GraspReading:
    g = sc.grasp
    return GraspReading(joint_angles=g.joint_angles, torque_flags=g.torque_flags)


def _search_rows(sc: Scenario, noise: float = 1e-3):  # type: ignore[no-untyped-def]
    """The hypotheses and every consistent triple of the scenario's search (faces all)."""
    state = request_state(sc.hand, _reading(sc), noise, sc.hand.closing)
    anchors = anchor_bodies(sc.hand, state.geo, _reading(sc))
    verts = sc.obj.vertex_array
    hyps, _ = build_hypotheses(
        state.geo, verts, "all", anchors, state.tol.distance, orientation_slack(noise)
    )
    adj = pair_consistency(hyps, slack=2.0 * state.tol.distance)
    triples, _, _ = consistent_triples(adj, hyps.theta_mask, hyps.n_anchor, 0, 10**9)
    return state, hyps, triples


# ---- the oracles -------------------------------------------------------------------------

_S = 2.0 * np.pi * np.arange(7) / 7


def _coefficients(rows: FloatArray) -> FloatArray:
    """(a0, a1, b1, a2, b2, a3, b3) of det [A(theta) | b(theta)], rows (N, 3, 3, 3), by DFT."""
    vals = rows[..., 0, None] + rows[..., 1, None] * np.cos(_S) + rows[..., 2, None] * np.sin(_S)
    d = np.linalg.det(np.moveaxis(vals, -1, 1))  # (N, 7)
    out = np.empty((rows.shape[0], 7))
    out[:, 0] = d.mean(axis=1)
    for k in (1, 2, 3):
        out[:, 2 * k - 1] = 2.0 / 7.0 * d @ np.cos(k * _S)
        out[:, 2 * k] = 2.0 / 7.0 * d @ np.sin(k * _S)
    return out


def _trig(cf: FloatArray, t: float) -> tuple[float, float]:
    """Value and derivative of the trigonometric polynomial ``cf`` (7,) at ``t``."""
    a, b, k = cf[1::2], cf[2::2], np.array([1.0, 2.0, 3.0])
    c, s = np.cos(k * t), np.sin(k * t)
    return float(cf[0] + a @ c + b @ s), float(k @ (b * c - a * s))


def _oracle_roots(rows: FloatArray) -> list[tuple[list[float], list[bool]]]:
    """Per triple: its real-theta roots (companion-matrix eigenvalues, 3 guarded Newton steps),
    and whether each is simple (|f'| not tiny against the rows' scale)."""
    out = []
    for r, cf in zip(rows, _coefficients(rows), strict=True):
        scale = np.abs(cf).max()
        if scale <= 1e-12 * np.abs(r).max():
            out.append(([], []))
            continue
        c = np.empty(7, dtype=complex)  # c_k of z^(k+3), k = -3..3
        c[3] = cf[0]
        for k in (1, 2, 3):
            c[3 + k] = 0.5 * (cf[2 * k - 1] - 1j * cf[2 * k])
            c[3 - k] = 0.5 * (cf[2 * k - 1] + 1j * cf[2 * k])
        high = max((k for k in (1, 2, 3) if abs(c[3 + k]) > 1e-12 * scale), default=0)
        if not high:
            out.append(([], []))
            continue
        z = np.roots(c[3 - high : 3 + high + 1][::-1])
        roots, simple = [], []
        for zi in z[np.abs(np.abs(z) - 1.0) <= UNIT_CIRCLE_TOL]:
            t0 = t = float(np.angle(zi))
            for _ in range(3):
                val, der = _trig(cf, t)
                t -= min(max(val / der if abs(der) > 1e-300 else 0.0, -0.05), 0.05)
            t = t if abs(t - t0) < 0.1 else t0
            roots.append(math.remainder(t, 2 * math.pi))
            simple.append(abs(_trig(cf, t)[1]) > 1e-3 * np.abs(r).max() ** 3)
        out.append((roots, simple))
    return out


def _oracle_accepts(
    hyps: Hypotheses, triple: NDArray[np.int64], pose: FloatArray, tol: Tolerances, slack: float
) -> bool:
    """The placement tests of one root ``pose`` of ``triple``, in numpy."""
    tx, ty, th = pose
    c, s = math.cos(th), math.sin(th)
    rows = hyps.rows[triple]  # (3, 3, 3)
    vals = rows[..., 0] + rows[..., 1] * c + rows[..., 2] * s
    residual = np.abs(vals[:, :2] @ [tx, ty] - vals[:, 2]).max()
    if residual > tol.distance + 1e-12 * np.abs(rows).max():
        return False
    b = int(np.floor(np.mod(th, 2 * np.pi) / (2 * np.pi / THETA_BINS))) % THETA_BINS
    floor = -math.sin(min(slack, math.pi / 2))
    for h in triple:
        a, e, p = hyps.seg_a[h], hyps.seg_b[h], hyps.feature[h]
        if hyps.theta_bits.shape[1] and not hyps.theta_bits[h, b]:
            return False
        rot = np.array([[c, -s], [s, c]])
        q = rot @ p + [tx, ty] if hyps.kind[h] == VE else rot.T @ (p - [tx, ty])
        seg = e - a
        u = (q - a) @ seg / (seg @ seg)
        margin = tol.distance / math.sqrt(seg @ seg) + 1e-9
        if not -margin <= u <= 1.0 + margin:
            return False
        for sa, sb in zip(hyps.side_a[h], hyps.side_b[h], strict=True):
            if sa @ rot @ sb < floor:  # a . R(theta) b on the open side
                return False
    return True


# ---- the tests ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_roots_match_the_companion_matrix(seed: int) -> None:
    _state, hyps, triples = _search_rows(_scenario(seed))
    rows = hyps.rows[triples[:300]]
    theta, _t, _res, _ok, degenerate = triple_roots(rows)
    simple_roots = 0
    for i, (roots, simple) in enumerate(_oracle_roots(rows)):
        mine = theta[i][np.isfinite(theta[i])]
        assert mine.size == len(roots), (i, mine, roots)
        for root, is_simple in zip(roots, simple, strict=True):
            gap = np.abs(np.remainder(mine - root + np.pi, 2 * np.pi) - np.pi).min()
            # a near-double root is only fixed to about sqrt(eps); a simple root to the bit
            assert gap <= (1e-9 if is_simple else 3e-2), (i, root, mine)
            simple_roots += is_simple
        if degenerate[i]:
            assert mine.size == 0
    assert simple_roots > 100


@pytest.mark.parametrize("seed", SEEDS)
def test_placements_are_the_roots_the_oracle_accepts(seed: int) -> None:
    state, hyps, triples = _search_rows(_scenario(seed))
    slack = orientation_slack(1e-3)
    part = triples[:400]
    poses, which = place_triples(hyps, part, state.tol, slack)
    theta, t, _res, ok, _degenerate = triple_roots(hyps.rows[part])
    expected = [
        (i, np.array([*t[i, q], theta[i, q]]))
        for i, q in zip(*np.isfinite(theta).nonzero(), strict=True)
        if ok[i, q]
        and _oracle_accepts(hyps, part[i], np.array([*t[i, q], theta[i, q]]), state.tol, slack)
    ]
    assert [i for i, _ in expected] == which.tolist()
    for (_, pose), got in zip(expected, poses, strict=True):
        assert np.array_equal(pose, got)
    assert poses.shape[0] > 0
    # without the table's masks, the kernel evaluates each open side's arc itself: a mask is
    # conservative, so every placement the masks let through is still placed
    bare = Hypotheses(**{**hyps.__dict__, "theta_bits": np.zeros((hyps.size, 0), dtype=bool)})
    unmasked, which_u = place_triples(bare, part, state.tol, slack)
    pairs = {(int(i), tuple(p)) for i, p in zip(which_u, unmasked, strict=True)}
    assert {(int(i), tuple(p)) for i, p in zip(which, poses, strict=True)} <= pairs


@pytest.mark.parametrize("seed", SEEDS)
def test_stored_triples_replace_every_candidate(seed: int) -> None:
    # The memory hit's table of just the stored contacts places each verified candidate's
    # triples back at its pose.
    sc = _scenario(seed)
    reading = _reading(sc)
    result = solve(sc.hand, [sc.obj], reading, SolveOptions(joint_noise=1e-6))
    assert result.candidates, "the scenario's solve found no candidate"
    state = request_state(sc.hand, reading, 1e-6, sc.hand.closing)
    for cand in result.candidates:
        table, tri = _table_for_triples(
            state.geo, state.points(), state.corner_points(), object_shape(sc.obj), cand.members
        )
        poses, _ = place_triples(table, tri, state.tol, orientation_slack(1e-6))
        pose = np.array([cand.pose.x, cand.pose.y, cand.pose.theta])
        gap = np.abs(poses - pose)
        gap[:, 2] = np.abs(np.remainder(gap[:, 2] + np.pi, 2 * np.pi) - np.pi)
        assert np.any(np.all(gap <= [1e-6, 1e-6, 1e-5], axis=1)), (cand.pose, poses)


def test_the_kernel_refuses_bad_shapes_and_indices() -> None:
    state, hyps, _triples = _search_rows(_scenario(0))
    tol = state.tol
    with pytest.raises(IndexError, match="outside"):
        place_triples(hyps, np.array([[0, 1, hyps.size]]), tol)
    with pytest.raises(ValueError, match=r"\(N, 3, 3, 3\)"):
        triple_roots(np.zeros((2, 3, 3)))
    empty, which = place_triples(hyps, np.zeros((0, 3), dtype=np.int64), tol)
    assert empty.shape == (0, 3) and which.shape == (0,)


def test_a_stale_build_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(compiled.kernels, "SOURCE_SHA256", "0" * 64)
    with pytest.raises(ImportError, match=r"older than _kernels\.c"):
        compiled.check_build(compiled.kernels)


def _oracle_blocked(rows: verify.BlockRows, placed: PlacedPolygons, tol: Tolerances) -> bool:
    """:func:`verify.all_blocked` of one placement, pair by pair in numpy."""
    n_v = placed.points.shape[1]
    pts, nxt, nrm = placed.points[0], placed.nxt[0], placed.normals[0]
    blocked = np.zeros(rows.n_joints, dtype=bool)
    slack = math.asin(min(1.0, tol.direction))

    def cone(corner: int, vertex: int) -> bool:
        here, prev_, next_ = pts[vertex], pts[(vertex - 1) % n_v], pts[(vertex + 1) % n_v]
        body = corner - corner % 4
        c = rows.corner[corner]
        gens = [
            prev_ - here,
            next_ - here,
            c - rows.corner[body + (corner % 4 + 1) % 4],
            c - rows.corner[body + (corner % 4 - 1) % 4],
        ]
        if np.cross(gens[1], gens[0]) < 0:  # a reflex vertex
            return True
        v = rows.velocity[corner]
        if not v.any():
            return False
        phis = [math.atan2(float(np.cross(v, g)), float(v @ g)) for g in gens]
        left = [ph for ph in phis if ph >= -slack]
        right = [ph for ph in phis if ph <= slack]
        return bool(left and right and min(left) - max(right) <= math.pi)

    def dist(p: FloatArray, a: FloatArray, b: FloatArray) -> float:
        t = np.clip((p - a) @ (b - a) / max((b - a) @ (b - a), 1e-300), 0.0, 1.0)
        return float(np.linalg.norm(p - (a + t * (b - a))))

    res = tol.resolution
    for j in range(rows.n_corner):
        h, v, speed = rows.corner[j], rows.velocity[j], rows.speed[j]
        j_next = j - j % 4 + (j % 4 + 1) % 4
        for k in range(n_v):
            a, b, m = pts[k], nxt[k], nrm[k]
            # (i) body corner j near object edge k, moving into the object
            near = dist(h, a, b) <= tol.distance and speed > res
            if near and -(v @ m) >= -tol.direction * speed:
                at_a, at_b = np.linalg.norm(a - h) <= res, np.linalg.norm(b - h) <= res
                if not (at_a or at_b) or cone(j, k if at_a else (k + 1) % n_v):
                    blocked[rows.joint[j]] = True
            # (ii) object vertex k near body edge j, the edge moving toward it
            rq = a - rows.pivot[j]
            vq = rows.sense[j] * np.array([-rq[1], rq[0]])
            sq = float(np.linalg.norm(vq))
            start, end = rows.start[j], rows.end[j]
            near = dist(a, start, end) <= tol.distance and sq > res
            if near and vq @ rows.normal[j] >= -tol.direction * sq:
                at_a = np.linalg.norm(start - a) <= res
                at_b = np.linalg.norm(rows.corner[j_next] - a) <= res
                if not (at_a or at_b) or cone(j if at_a else j_next, k):
                    blocked[rows.joint[j]] = True
    return bool(blocked.all())


def _blocked_case(seed: int):  # type: ignore[no-untyped-def]
    """A scenario's request state, and the truth with 59 poses near it, placed."""
    sc = _scenario(seed)
    state = request_state(sc.hand, _reading(sc), 1e-3, sc.hand.closing)
    assert state.ctx.blocks is not None
    rng = np.random.default_rng(seed)
    truth = np.array([sc.pose.x, sc.pose.y, sc.pose.theta])
    # the truth and poses near it: the blocked test has contacts to judge there
    poses = truth + rng.normal(0.0, [2e-4, 2e-4, 2e-3], size=(60, 3))
    poses[0] = truth
    return state, sc.obj.vertex_array, poses


@pytest.mark.parametrize("seed", SEEDS)
def test_blocked_matches_a_pairwise_oracle(seed: int) -> None:
    state, verts, poses = _blocked_case(seed)
    placed = placed_polygons(world_from_object(verts, poses))
    together = verify.all_blocked(state.ctx.blocks, placed, state.tol)
    one_by_one = [
        _oracle_blocked(
            state.ctx.blocks, placed_polygons(world_from_object(verts, p[None])), state.tol
        )
        for p in poses
    ]
    assert together.tolist() == one_by_one
    assert together[0], "the true pose must be blocked"


def test_the_blocked_cases_have_both_answers() -> None:
    # the poses near the truth must give both outcomes, or the comparison proves little
    mixed = 0
    for seed in SEEDS:
        state, verts, poses = _blocked_case(seed)
        placed = placed_polygons(world_from_object(verts, poses))
        share = verify.all_blocked(state.ctx.blocks, placed, state.tol).mean()
        mixed += 0.0 < share < 1.0
    assert mixed >= len(SEEDS) // 2


def test_the_blocked_kernel_refuses_bad_shapes() -> None:
    sc = _scenario(0)
    state = request_state(sc.hand, _reading(sc), 1e-3, sc.hand.closing)
    rows = state.ctx.blocks
    assert rows is not None
    placed = placed_polygons(world_from_object(sc.obj.vertex_array, np.zeros((2, 3))))
    wrong = dataclasses.replace(rows, joint=rows.joint + rows.n_joints)
    with pytest.raises(IndexError, match="joint"):
        verify.all_blocked(wrong, placed, state.tol)
    short = dataclasses.replace(rows, sense=rows.sense[:-1])
    with pytest.raises(ValueError, match="sense"):
        verify.all_blocked(short, placed, state.tol)


# ---- the early-touch sweep: the numpy implementation the kernel replaced, as its oracle ----


def _oracle_early_roots(
    K: FloatArray, A: FloatArray, B: FloatArray, limit: FloatArray, touch_eps: float
) -> tuple[FloatArray, BoolArray]:
    """The entering roots of :func:`_entering_roots` below ``limit`` (n,) (each > 0).

    Returns the roots (those marked early are exact; the rest are not
    meaningful) and which ones are below the limit.  The same roots as
    :func:`_entering_roots`: a root just short of a full turn wraps to 0, a
    point starting on the line and moving inward enters at 0.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = -K / np.hypot(A, B)
        raw = np.arctan2(B, A) + np.arccos(ratio)  # in [-pi, 2 pi]
    delta = np.where(raw < 0.0, raw + 2 * np.pi, raw)
    wrap = delta > 2 * np.pi - 1e-12  # just short of a full turn: 0
    start = (np.abs(K + A) <= touch_eps) & (B < 0)
    early = start | ((np.abs(ratio) <= 1.0) & ((delta < limit) | wrap))
    return np.where(start | wrap, 0.0, delta), early


def _oracle_touched(
    rows: SweepRows, placed: PlacedPolygons, touch_eps: float = TOUCH_EPS
) -> BoolArray:
    """Whether any row's sweep touches each object placement below the row's limit, (P,).

    The test of :func:`first_touch` reduced to the question verification asks (a
    first touch below ``limit``) for many placements: the same entering roots and
    segment test, with every coefficient from one matrix product.  Only (row, object
    feature) pairs whose line the point's circle can reach go through the
    trigonometry.
    """
    n_p = placed.size
    n_v = placed.points.shape[1]
    n_r = rows.size
    kab = (placed.features @ rows.roots).reshape(-1, n_r, 3)  # (P V, R, 3)
    k_, a_, b_ = kab[..., 0], kab[..., 1], kab[..., 2]
    # A root exists where |K| <= hypot(A, B), or where the point starts on the line
    # (|K + A| <= touch_eps, so |K| <= hypot(A, B) + touch_eps).  The squared test,
    # widened relatively (float error) and absolutely (the start case: the largest
    # 2 rho eps + eps^2 - 1e-9 rho^2 over rho is eps^2 (1e9 + 1)), keeps every such
    # pair; the exact test follows.
    slack = touch_eps * touch_eps * (1e9 + 1.0) * 2.0
    reach = (a_ * a_ + b_ * b_) * (1.0 + 1e-9) + slack
    at = (k_ * k_ <= reach).ravel().nonzero()[0]  # pv * R + col
    if at.size == 0:
        return np.zeros(n_p, dtype=bool)
    col = at % n_r
    k_a_b = np.ascontiguousarray(kab.reshape(-1, 3)[at].T)  # (3, n)
    delta, early = _oracle_early_roots(k_a_b[0], k_a_b[1], k_a_b[2], rows.limit[col], touch_eps)
    at, delta = at[early], delta[early]
    if at.size == 0:
        return np.zeros(n_p, dtype=bool)
    # segment test at the root: (q - a) . d = G + U cos(delta) + W sin(delta), over |d|^2
    pv = at // n_r
    if placed.features.shape[0] <= 64:
        guwl = (placed.features @ rows.segment).reshape(-1, 4)[at]  # (n, 4)
    else:  # many placements: only the candidates' rows
        cols = (at % n_r)[:, None] * 4 + np.arange(4)[None, :]  # (n, 4)
        guwl = np.einsum("ni,ink->nk", placed.features[pv], rows.segment[:, cols])
    g, u, w, ab2 = guwl.T
    t = (g + np.cos(delta) * u + np.sin(delta) * w) / ab2
    hit = (t >= -1e-9) & (t <= 1 + 1e-9)
    out = np.zeros(n_p, dtype=bool)
    out[pv[hit] // n_v] = True
    return out


def _sweep_case(seed: int):  # type: ignore[no-untyped-def]
    """A scenario whose reading has sweeping joints, and poses around its truth, placed."""
    rng = np.random.default_rng(3000 + seed)
    sc = random_scenario(rng, n_fingers=2 + seed % 2, n_links=2 + seed % 2, n_vertices=4 + seed % 4)
    state = request_state(sc.hand, _reading(sc), 1e-3, sc.hand.closing)
    truth = np.array([sc.pose.x, sc.pose.y, sc.pose.theta])
    poses = truth + rng.normal(0.0, [3e-3, 3e-3, 5e-2], size=(80, 3))
    poses[0] = truth
    return state, placed_polygons(world_from_object(sc.obj.vertex_array, poses))


@pytest.mark.parametrize("seed", SEEDS)
def test_touched_matches_the_numpy_sweep(seed: int) -> None:
    state, placed = _sweep_case(seed)
    rows = state.ctx.sweeps
    if rows is None:
        pytest.skip("no joint of this reading sweeps")
    got = touches_before(rows, placed)
    assert got.tolist() == _oracle_touched(rows, placed).tolist()
    assert not got[0], "the true pose is never touched early"


def test_the_sweep_cases_have_both_answers() -> None:
    mixed = 0
    for seed in SEEDS:
        state, placed = _sweep_case(seed)
        if state.ctx.sweeps is not None:
            share = touches_before(state.ctx.sweeps, placed).mean()
            mixed += 0.0 < share < 1.0
    assert mixed >= len(SEEDS) // 2


# ---- consistent triples: the numpy loop the kernel replaced, as its oracle --------------------


def _oracle_triples(
    adj: BoolArray,
    masks: NDArray[np.uint64],
    n_anchor: int,
    start: int,
    chunk_pairs: int,
) -> tuple[IntArray, int, int]:
    """Triples (i < j < k), pairwise consistent, from first index ``start`` on.

    When ``n_anchor > 0`` the smallest index must be an anchor (``i < n_anchor``):
    every path includes a contact known to exist.  The three orientation masks
    (N, 2) must share a bin.

    Returns
    -------
    triples : ndarray, shape (T, 3)
    next_start : int
        First ``i`` not yet processed (== N or n_anchor when done).
    pairs : int
        Consistent pairs expanded.
    """
    n = adj.shape[0]
    stop = n_anchor if n_anchor > 0 else n
    upper = np.triu(adj, 1)
    out: list[IntArray] = []
    pairs = 0
    i = start
    while i < stop and pairs < chunk_pairs:
        js = upper[i].nonzero()[0]
        pairs += js.size
        if js.size:
            common = upper[js] & upper[i][None, :]  # (J, N): k adjacent to both, k > j
            jj, kk = common.nonzero()
            if jj.size:
                j_idx = js[jj]
                mi = masks[i]
                shared = ((masks[j_idx, 0] & masks[kk, 0] & mi[0]) != 0) | (
                    (masks[j_idx, 1] & masks[kk, 1] & mi[1]) != 0
                )
                if np.any(shared):
                    out.append(
                        np.stack([np.full(int(shared.sum()), i), j_idx[shared], kk[shared]], axis=1)
                    )
        i += 1
    triples = np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)
    return triples.astype(np.int64), i, pairs


@pytest.mark.parametrize("seed", SEEDS)
def test_triples_match_the_numpy_rows(seed: int) -> None:
    state, hyps, _ = _search_rows(_scenario(seed))
    adj = pair_consistency(hyps, slack=2.0 * state.tol.distance)
    for n_anchor in (hyps.n_anchor, 0):
        for chunk in (10**9, 7, 150):  # everything at once, and in chunks of whole rows
            start, got, want = 0, [], []
            stop = n_anchor if n_anchor > 0 else hyps.size
            while start < stop:
                mine, after, pairs = consistent_triples(
                    adj, hyps.theta_mask, n_anchor, start, chunk
                )
                ref, ref_after, ref_pairs = _oracle_triples(
                    adj, hyps.theta_mask, n_anchor, start, chunk
                )
                assert (after, pairs) == (ref_after, ref_pairs)
                assert np.array_equal(mine, ref)
                got.append(mine)
                want.append(ref)
                start = after
            assert sum(t.shape[0] for t in got) > 0


def test_a_row_with_more_triples_than_the_first_buffer_is_done_whole() -> None:
    # a complete graph of 60 hypotheses with one shared bin: row 0 alone has 1,711 triples
    n = 60
    adj = ~np.eye(n, dtype=bool)
    masks = np.zeros((n, 2), dtype=np.uint64)
    masks[:, 1] = np.uint64(1)
    mine, after, pairs = consistent_triples(adj, masks, 0, 0, 1)
    ref, ref_after, ref_pairs = _oracle_triples(adj, masks, 0, 0, 1)
    assert (after, pairs) == (ref_after, ref_pairs) == (1, n - 1)
    assert np.array_equal(mine, ref) and mine.shape == ((n - 1) * (n - 2) // 2, 3)
    everything, after, _ = consistent_triples(adj, masks, 0, 0, 10**9)
    assert after == n and everything.shape[0] == n * (n - 1) * (n - 2) // 6  # over 4,096


# ---- overlap: the numpy code the kernel replaced, as its oracle --------------------------------


def _oracle_overlap(bodies: BodySet, placed: PlacedPolygons) -> BoolArray:
    """Whether each object placement's interior meets any prepared body, (P,).

    The three tests of :func:`bodies_overlap` (an object vertex strictly inside
    a body, a body corner inside the object by crossing number, a proper edge
    crossing) with every coefficient from one matrix product:

    * ``side = n . x - offset`` is each vertex's signed distance to each body
      edge line;
    * an object edge and a body edge cross properly when the edge's ends lie
      strictly on both sides of the body edge line (``side`` at ``v`` and
      ``v + 1``) and the body edge's ends strictly on both sides of the object
      edge line (``d x (corner - x)``);
    * a body corner's ray crosses an object edge that straddles it when
      ``d x (corner - x)`` has the sign of ``d_y``.
    """
    n_p = placed.size
    hit = np.zeros(n_p, dtype=bool)
    n_e = bodies.corner_y.shape[0]
    if n_e == 0 or n_p == 0:
        return hit
    n_v = placed.points.shape[1]
    both = placed.features @ bodies.factor  # (P V, 2E)
    side, cross = both[:, :n_e], both[:, n_e:]
    neg = (side < 0).reshape(n_p, n_v, n_e // 4, 4)
    hit |= neg.all(axis=-1).reshape(n_p, -1).any(axis=1)
    if hit.all():
        return hit
    side3 = side.reshape(n_p, n_v, n_e)
    side_end = np.concatenate([side3[:, 1:], side3[:, :1]], axis=1).reshape(-1, n_e)
    crossing = (side * side_end < 0) & (cross * cross[:, bodies.next_corner] < 0)
    hit |= crossing.reshape(n_p, -1).any(axis=1)
    # body corners inside the object (crossing number of a ray in +x)
    y0 = placed.points_f[:, 1:2]
    y1 = placed.nxt.reshape(-1, 2)[:, 1:2]
    straddle = (y0 > bodies.corner_y) != (y1 > bodies.corner_y)  # (P V, H)
    ray = straddle & (cross * placed.direction_f[:, 1:2] > 0)
    inside = ray.reshape(n_p, n_v, n_e).sum(axis=1) % 2 == 1
    hit |= inside.any(axis=1)
    return hit


@pytest.mark.parametrize("seed", SEEDS)
def test_overlap_matches_the_numpy_tests(seed: int) -> None:
    # the final bodies (inset by the tolerance) against the truth and poses around it, near
    # enough that some overlap and some do not
    rng = np.random.default_rng(5000 + seed)
    sc = _scenario(seed)
    state = request_state(sc.hand, _reading(sc), 1e-3, sc.hand.closing)
    bodies = state.ctx.overlap
    assert bodies is not None
    truth = np.array([sc.pose.x, sc.pose.y, sc.pose.theta])
    poses = truth + rng.normal(0.0, [2e-3, 2e-3, 3e-2], size=(120, 3))
    poses[0] = truth
    placed = placed_polygons(world_from_object(sc.obj.vertex_array, poses))
    got = overlap_any(bodies, placed)
    assert got.tolist() == _oracle_overlap(bodies, placed).tolist()
    assert not got[0], "the true pose overlaps no inset body"
    assert got.any() and not got.all()


# ---- pair pruning: the numpy code the kernel replaced, as its oracle --------------------------


def _oracle_pairs(h: Hypotheses, slack: float) -> BoolArray:
    """Pairwise distance-interval test (N, N), tabulated per feature with numpy."""
    n = h.size
    ok = np.zeros((n, n), dtype=bool)
    is_ve = h.kind == VE
    i_ve = is_ve.nonzero()[0]
    i_ev = (~is_ve).nonzero()[0]
    face_key = h.body * 4 + h.face
    _, f_first, f_inv = np.unique(face_key[i_ve], return_index=True, return_inverse=True)
    fa, fb = h.seg_a[i_ve][f_first], h.seg_b[i_ve][f_first]
    _, v_first, v_inv = np.unique(h.vertex[i_ve], return_index=True, return_inverse=True)
    vpos = h.feature[i_ve][v_first]
    _, p_first, p_inv = np.unique(h.point[i_ev], return_index=True, return_inverse=True)
    ppos = h.feature[i_ev][p_first]
    _, e_first, e_inv = np.unique(h.edge[i_ev], return_index=True, return_inverse=True)
    ea, eb = h.seg_a[i_ev][e_first], h.seg_b[i_ev][e_first]
    if i_ve.size:
        d = np.linalg.norm(vpos[:, None] - vpos[None], axis=-1)[np.ix_(v_inv, v_inv)]
        lo, hi = segment_segment_range(fa[:, None], fb[:, None], fa[None], fb[None])
        lo, hi = lo[np.ix_(f_inv, f_inv)], hi[np.ix_(f_inv, f_inv)]
        ok[np.ix_(i_ve, i_ve)] = (d >= lo - slack) & (d <= hi + slack)
    if i_ev.size:
        d = np.linalg.norm(ppos[:, None] - ppos[None], axis=-1)[np.ix_(p_inv, p_inv)]
        lo, hi = segment_segment_range(ea[:, None], eb[:, None], ea[None], eb[None])
        lo, hi = lo[np.ix_(e_inv, e_inv)], hi[np.ix_(e_inv, e_inv)]
        ok[np.ix_(i_ev, i_ev)] = (d >= lo - slack) & (d <= hi + slack)
    if i_ve.size and i_ev.size:
        lo1 = point_segment_distance(vpos[:, None], ea[None], eb[None])[np.ix_(v_inv, e_inv)]
        hi1 = point_segment_max_distance(vpos[:, None], ea[None], eb[None])[np.ix_(v_inv, e_inv)]
        lo2 = point_segment_distance(ppos[None], fa[:, None], fb[:, None])[np.ix_(f_inv, p_inv)]
        hi2 = point_segment_max_distance(ppos[None], fa[:, None], fb[:, None])[np.ix_(f_inv, p_inv)]
        cross = np.maximum(lo1, lo2) <= np.minimum(hi1, hi2) + slack
        ok[np.ix_(i_ve, i_ev)] = cross
        ok[np.ix_(i_ev, i_ve)] = cross.T
    m = h.theta_mask
    ok &= ((m[:, None, 0] & m[None, :, 0]) | (m[:, None, 1] & m[None, :, 1])) != 0
    np.fill_diagonal(ok, False)
    return ok


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("noise", [1e-3, 0.0])
def test_pairs_match_the_numpy_tables(seed: int, noise: float) -> None:
    state, hyps, _ = _search_rows(_scenario(seed), noise)
    for slack in (2.0 * state.tol.distance, 0.0, 1e-3):
        mine = pair_consistency(hyps, slack)
        assert mine.dtype == np.bool_ and mine.shape == (hyps.size, hyps.size)
        assert np.array_equal(mine, _oracle_pairs(hyps, slack))
        assert mine.any() and not mine.all()


def test_pairs_of_one_kind_only() -> None:
    state, hyps, _ = _search_rows(_scenario(0))
    for keep in (hyps.kind == VE, hyps.kind != VE):
        part = hyps.take(np.flatnonzero(keep))
        assert part.size == int(keep.sum()) > 0
        slack = 2.0 * state.tol.distance
        assert np.array_equal(pair_consistency(part, slack), _oracle_pairs(part, slack))


def test_the_pairs_kernel_refuses_bad_indices() -> None:
    z = np.zeros(0, dtype=np.int64)
    pt = np.zeros((1, 2))
    masks = np.ones((1, 2), dtype=np.uint64)
    out = np.zeros((1, 1), dtype=bool)
    with pytest.raises(IndexError, match="v_of"):
        compiled.kernels.pairs(
            np.zeros(1, dtype=np.int64), z, np.array([3]), np.zeros(1, dtype=np.int64),
            z, z, pt, pt, pt, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)),
            masks, 0.0, out,
        )  # fmt: skip
    with pytest.raises(ValueError, match="out"):
        compiled.kernels.pairs(
            z, z, z, z, z, z, pt, pt, pt, pt, pt, pt, masks, 0.0, np.zeros((2, 2), dtype=bool)
        )


# ---- counts the caller gives: a product that overflows is refused, never read past ------------


def _blocked_call(n_v: int, points: int, n_joints: int = 2) -> None:
    rows = np.zeros((8, 2))
    compiled.kernels.blocked(
        rows, rows, np.ones(8), rows, rows, rows, np.ones(8), np.arange(8) // 4 % 2,
        n_joints, np.zeros((points, 2)), np.zeros((points, 2)), np.zeros((points, 2)), n_v,
        -1.0, 0.5, 1e-3, np.zeros(1, dtype=np.uint8),
    )  # fmt: skip


@pytest.mark.parametrize("n_v, points", [(2**60, 0), (4 + 2**60, 4)])
def test_blocked_refuses_a_vertex_count_whose_size_overflows(n_v: int, points: int) -> None:
    # 2 * n_v doubles wrap to the buffers' real size in 64 bits: read far past them before
    with pytest.raises(ValueError, match="overflow"):
        _blocked_call(n_v, points)


def test_blocked_refuses_no_vertices_or_joints_with_a_message() -> None:
    for n_v, n_joints in ((0, 2), (4, 0)):
        with pytest.raises(ValueError, match="positive"):
            _blocked_call(n_v, 4, n_joints)  # was a SystemError: NULL without an exception


@pytest.mark.parametrize("n_v, n_f", [(2 + 2**61, 1), (1, 2**61)])
def test_touched_refuses_counts_whose_size_overflows(n_v: int, n_f: int) -> None:
    with pytest.raises(ValueError, match="overflow"):
        compiled.kernels.touched(
            np.zeros((2, 1)), n_v, n_f, np.zeros((1, 3)), np.zeros((1, 4)), np.zeros(1), 1e-9,
            np.zeros(1, dtype=np.uint8),
        )  # fmt: skip


@pytest.mark.parametrize("n_v, n_f, p", [(2**61, 1, 1), (1, 2**61, 1), (1 + 2**58, 1, 8)])
def test_overlaps_refuses_counts_whose_size_overflows(n_v: int, n_f: int, p: int) -> None:
    # the last wrapped the scratch size too, and wrote 2**63 bytes away
    next_corner = np.array([1, 2, 3, 0], dtype=np.int64)
    with pytest.raises(ValueError, match="overflow"):
        compiled.kernels.overlaps(
            np.zeros((p, 1)), n_v, n_f, np.zeros((1, 8)), np.zeros(4), next_corner,
            np.zeros(p), np.zeros(p), np.zeros(p), np.zeros(p, dtype=np.uint8),
        )  # fmt: skip
