"""Verification of generated poses (docs/solver.md), vectorised over candidate poses.

A pose survives when

1. the object overlaps no hand body deeper than the tolerance;
2. (``sequential`` closing only) every joint's sweep from its lower limit to
   its measured angle (proximal joints at their measured angles, distal joints
   at their lower limits — the state of the hand when that joint moved) meets
   no object before the measured angle ("no early block");
3. a joint flagged ``true`` is blocked: some near contact of the links it
   carries moves into the object as the joint turns further.  For
   ``sequential`` closing this is tested in the hand's state when the joint
   stopped (distal joints still at their lower limits); for ``simultaneous``
   closing, where the part may slide on an unknown path, in the final
   configuration.  A joint flagged ``false`` sits at its upper limit;
   ``null`` accepts either;
4. given link / palm contact flags agree with the contacts at the pose.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import (
    HandArrays,
    HandGeometry,
    body_edge_normals,
    hand_arrays,
    hand_geometry,
    link_corners_rows,
    norm2,
    padded_angles,
)
from graspose.core.geometry.overlap import BodySet, body_set_of, inset_bodies, overlap_any
from graspose.core.geometry.planar import (
    F_M,
    F_MX,
    F_ONE,
    F_X,
    N_FEATURES,
    PlacedPolygons,
    placed_polygons,
    point_segment_distance,
    point_segment_distance_1,
    world_from_object,
)
from graspose.core.geometry.sweep import SweepRows, sweep_rows, touches_before
from graspose.core.model import (
    JOINT_NOISE_FLOOR,
    ClosingStrategy,
    GraspReading,
    Hand,
    effective_noise,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Placements verified per batch (bounds the temporaries).
_CHUNK = 64


@dataclass(frozen=True)
class Tolerances:
    """Tolerances derived from the declared joint noise.

    Attributes
    ----------
    distance : float
        Contact / penetration tolerance (m).
    angle : float
        Joint-angle tolerance (rad), e.g. for "at the upper limit".
    direction : float
        Slack on the sign of a contact's approach velocity (cosine units).
    sigma : float
        The joint noise they derive from (rad): the declared one, floored.
    resolution : float
        Below this distance (m) two features coincide, whatever the declared noise:
        the distance tolerance at the noise floor.  A contact this close to a
        joint's pivot cannot block the joint (turning it does not move the contact),
        and a body corner this close to an object vertex is a corner-on-vertex
        contact (:func:`_corner_vertex_blocks`).
    """

    distance: float
    angle: float
    direction: float
    sigma: float
    resolution: float


def tolerances_for(hand: Hand, joint_noise: float) -> Tolerances:
    """Tolerances at declared joint noise ``joint_noise`` (rad, one sigma).

    ``sigma`` is the declared noise floored at
    :data:`~graspose.core.model.JOINT_NOISE_FLOOR`.  The distance tolerance is
    3 sigma of the displacement of the farthest fingertip,
    ``sigma * sqrt(sum_i r_i^2)`` with ``r_i`` the lever from joint ``i`` to the
    tip; the angle tolerance is 4 sigma.
    """
    memo = hand_arrays(hand).memo
    key = ("tolerances", joint_noise)
    hit = memo.get(key)
    if isinstance(hit, Tolerances):
        return hit
    lever = 0.0
    for f in hand.fingers:
        lengths = np.array([lk.length for lk in f.links])
        r = np.cumsum(lengths[::-1])[::-1]  # distance bound from joint i to the tip
        lever = max(lever, float(np.sqrt(np.sum(r * r))))
    sigma = effective_noise(joint_noise)
    tol = Tolerances(
        distance=3.0 * sigma * lever,
        angle=4.0 * sigma,
        direction=1e-6 + 3.0 * sigma,
        sigma=sigma,
        resolution=3.0 * JOINT_NOISE_FLOOR * lever,
    )
    memo[key] = tol
    return tol


@dataclass(frozen=True)
class JointTable:
    """Every joint's state when it moved, stacked for batched tests (J joints).

    Bodies are padded to the longest finger by repeating a body, which changes
    no minimum or "any" below.

    Attributes
    ----------
    pivot : ndarray, shape (J, 2)
    sense : ndarray, shape (J,)
    travel : ndarray, shape (J,)
        Measured angle minus lower limit.
    start : ndarray, shape (J, K, 4, 2)
        Bodies carried by the joint at its lower limit, inset by the tolerance.
    stopped : ndarray, shape (J, K, 4, 2)
        The same bodies at the measured angle (not inset).
    sweep : ndarray of bool, shape (J,)
        The joint travelled and has bodies left after the inset.
    need_block : ndarray of bool, shape (J,)
        The joint must be blocked at its angle (flag true, or null below the limit).
    impossible : bool
        Some joint flagged false is not at its upper limit: no pose explains it.
    """

    pivot: FloatArray
    sense: FloatArray
    travel: FloatArray
    start: FloatArray
    stopped: FloatArray
    sweep: BoolArray
    need_block: BoolArray
    impossible: bool


@dataclass(frozen=True)
class _JointBodies:
    """The unpadded bodies behind a :class:`JointTable`.

    Attributes
    ----------
    start : ndarray, shape (N, 4, 2)
        Candidate start bodies (inset ones, then raw ones).
    stopped : ndarray, shape (M, 4, 2)
    start_sel, stop_sel : list of list of int
        Per joint, its bodies' rows in ``start`` (inset and alive, or all raw
        when none is alive) and in ``stopped``.
    """

    start: FloatArray
    stopped: FloatArray
    start_sel: list[list[int]]
    stop_sel: list[list[int]]


def _joint_rows(
    hand: Hand,
    reading: GraspReading,
    tol: Tolerances,
    arrays: HandArrays | None = None,
    extra: FloatArray | None = None,
    closing: ClosingStrategy = "sequential",
) -> tuple[JointTable, _JointBodies, tuple[FloatArray, BoolArray] | None]:
    """The :class:`JointTable`, the unpadded bodies of each joint, and ``extra``
    bodies (E, 4, 2) inset by the tolerance (with their "alive" flags), if given.

    ``closing`` decides the joints' states: ``sequential`` as each joint moved
    and stopped; ``simultaneous`` has no sweeps, and every joint stopped in the
    final configuration."""
    ha = arrays if arrays is not None else hand_arrays(hand)
    k_max = ha.k_max
    q = padded_angles(ha, reading.joint_angles)  # (F, K)
    lo = ha.lower
    # row j: joints before j measured, joint j and beyond at their lower limits
    # (start); joint j measured too (stopped) -- or, closing simultaneously, every joint
    rows = np.where(_measured_mask(k_max, closing), q[:, None, :], lo[:, None, :])  # (F, 2K, K)
    corners = link_corners_rows(ha, rows)  # (F, 2K, K, 4, 2)
    c_start = corners[:, :k_max].reshape(-1, 4, 2)  # row (f, j, body i) at (f * K + j) * K + i
    c_stop = corners[:, k_max:].reshape(-1, 4, 2)
    n_flat = c_start.shape[0]
    if extra is None:
        inner, alive = inset_bodies(c_start, tol.distance)
        extra_inset = None
    else:  # one inset for both
        both, alive_both = inset_bodies(np.concatenate([c_start, extra]), tol.distance)
        inner, alive = both[:n_flat], alive_both[:n_flat]
        extra_inset = (both[n_flat:], alive_both[n_flat:])
    source = np.concatenate([inner, c_start])  # inset bodies, then the raw ones
    alive_l = alive.tolist()
    at_upper = (q >= ha.upper - tol.angle).tolist()
    travel_all = (q - lo).tolist()
    start_idx: list[int] = []
    stop_idx: list[int] = []
    pivot_idx: list[int] = []
    start_sel: list[list[int]] = []
    stop_sel: list[list[int]] = []
    travels: list[float] = []
    sweeps: list[bool] = []
    needs: list[bool] = []
    senses: list[float] = []
    impossible = False
    angle = tol.angle
    for f, n in enumerate(ha.n_links):
        flex = float(hand.fingers[f].flex)
        flags = reading.torque_flags[f]
        for j in range(n):
            base = (f * k_max + j) * k_max
            every = list(range(base + j, base + n))
            live = [i for i in every if alive_l[i]]
            # the inset bodies still alive, or (none alive: the joint does not sweep) the raw ones
            sel = live or [n_flat + i for i in every]
            start_idx += sel + sel[-1:] * (k_max - len(sel))
            stop_idx += every + every[-1:] * (k_max - len(every))
            start_sel.append(sel)
            stop_sel.append(every)
            pivot_idx.append(base + j)
            senses.append(flex)
            travel = travel_all[f][j]
            travels.append(travel)
            sweeps.append(travel > angle and bool(live) and closing == "sequential")
            flag = flags[j]
            upper = at_upper[f][j]
            needs.append(flag is True or (flag is None and not upper))
            impossible |= flag is False and not upper
    n_j = len(travels)
    table = JointTable(
        pivot=c_start[pivot_idx, 0],
        sense=np.array(senses),
        travel=np.array(travels),
        start=source[start_idx].reshape(n_j, k_max, 4, 2),
        stopped=c_stop[stop_idx].reshape(n_j, k_max, 4, 2),
        sweep=np.array(sweeps, dtype=bool),
        need_block=np.array(needs, dtype=bool),
        impossible=bool(impossible),
    )
    return table, _JointBodies(source, c_stop, start_sel, stop_sel), extra_inset


def _measured_mask(k: int, closing: ClosingStrategy) -> BoolArray:
    """Which joints (columns, K) are at their measured angle in the start rows (K) and the
    stopped rows (K) of a finger, shape (2K, K)."""
    stopped = np.tri(k, k, 0, dtype=bool) if closing == "sequential" else np.ones((k, k), bool)
    return np.concatenate([np.tri(k, k, -1, dtype=bool), stopped])


@dataclass(frozen=True)
class BlockRows:
    """The bodies of the joints that must be blocked, flattened to R rows.

    Rows ``[0, n_corner)`` are body corners (tested against object edges),
    rows ``[n_corner, R)`` body edges (tested against object vertices).

    Attributes
    ----------
    n_corner : int
    joint : ndarray, shape (R,)
        The joint (0..J-1) of each row.
    n_joints : int
    factor : ndarray, shape (N_FEATURES, R)
        With :attr:`~graspose.core.geometry.planar.PlacedPolygons.features`, each row's
        signed distance to the line it is tested against: a corner's to each
        object edge line, an object vertex's to a body edge line.
    corner : ndarray, shape (n_corner, 2)
    velocity : ndarray, shape (n_corner, 2)
        The corner's velocity per unit joint rate.
    speed : ndarray, shape (n_corner,)
    start, end : ndarray, shape (R - n_corner, 2)
        Body edge ends.
    normal : ndarray, shape (R - n_corner, 2)
        Outward body edge normal.
    pivot : ndarray, shape (R - n_corner, 2)
    sense : ndarray, shape (R - n_corner,)
    """

    n_corner: int
    joint: NDArray[np.int64]
    n_joints: int
    factor: FloatArray
    corner: FloatArray
    velocity: FloatArray
    speed: FloatArray
    start: FloatArray
    end: FloatArray
    normal: FloatArray
    pivot: FloatArray
    sense: FloatArray
    _lists: list[_BlockLists] = field(default_factory=list, compare=False, repr=False)

    def lists(self) -> _BlockLists:
        """The per-row data as Python lists (built once)."""
        if not self._lists:
            corner_rows = np.concatenate(
                [self.corner, self.velocity, self.speed[:, None]], axis=1
            ).tolist()
            edge_rows = np.concatenate(
                [self.start, self.end, self.pivot, self.sense[:, None], self.normal], axis=1
            ).tolist()
            self._lists.append(_BlockLists(self.joint.tolist(), corner_rows, edge_rows))
        return self._lists[0]


@dataclass(frozen=True)
class _BlockLists:
    """:class:`BlockRows`' per-row data as lists.

    Attributes
    ----------
    joint : list of int, (R,)
    corner_rows : list, (n_corner, 5)
        ``corner_x, corner_y, velocity_x, velocity_y, speed``.
    edge_rows : list, (R - n_corner, 9)
        ``start (2), end (2), pivot (2), sense, normal (2)``.
    """

    joint: list[int]
    corner_rows: list[list[float]]
    edge_rows: list[list[float]]


def block_rows(
    bodies: FloatArray,
    owner: list[int],
    pivot: FloatArray,
    sense: FloatArray,
    normals: FloatArray | None = None,
) -> BlockRows:
    """Flatten the stopped bodies of J joints.

    Parameters
    ----------
    bodies : ndarray, shape (N, 4, 2)
        The joints' bodies.
    owner : list of int
        The joint (0..J-1) of each body.
    pivot : ndarray, shape (J, 2)
    sense : ndarray, shape (J,)
    normals : ndarray, shape (N, 4, 2), optional
        :func:`body_edge_normals` of ``bodies``, if known.
    """
    pts = bodies.reshape(-1, 2)
    owner4 = np.repeat(np.array(owner, dtype=np.int64), 4)
    piv = pivot[owner4]
    sen = sense[owner4]
    rel = pts - piv
    vel = np.empty_like(rel)
    np.multiply(sen, -rel[:, 1], out=vel[:, 0])
    np.multiply(sen, rel[:, 0], out=vel[:, 1])
    nxt = np.concatenate([bodies[:, 1:], bodies[:, :1]], axis=1).reshape(-1, 2)
    normal = (body_edge_normals(bodies) if normals is None else normals).reshape(-1, 2)
    r1 = pts.shape[0]
    factor = np.zeros((N_FEATURES, 2 * r1))
    factor[F_M, :r1], factor[F_M + 1, :r1], factor[F_MX, :r1] = pts[:, 0], pts[:, 1], -1.0
    factor[F_X, r1:], factor[F_X + 1, r1:] = normal[:, 0], normal[:, 1]
    factor[F_ONE, r1:] = -(normal[:, 0] * pts[:, 0] + normal[:, 1] * pts[:, 1])
    return BlockRows(
        n_corner=r1,
        joint=np.concatenate([owner4, owner4]),
        n_joints=int(pivot.shape[0]),
        factor=factor,
        corner=pts,
        velocity=vel,
        speed=norm2(vel),
        start=pts,
        end=nxt,
        normal=normal,
        pivot=piv,
        sense=sen,
    )


def all_blocked(rows: BlockRows, placed: PlacedPolygons, tol: Tolerances) -> BoolArray:
    """Whether every joint of ``rows`` is blocked at each object placement, (P,).

    A joint is blocked when turning it further drives a near contact into the
    object: a body corner near an object edge moving into the object, or an object
    vertex near a body edge that moves toward it.  A pair can only be near when
    the point is near the segment's line; the line distances come from matrix
    products, and the pairs within the tolerance of the line (the contacts) get the
    exact tests.
    """
    n_p = placed.size
    n_v = placed.points.shape[1]
    r1 = rows.n_corner
    near_line = tol.distance * (1.0 + 1e-6) + 1e-300
    blocked = np.zeros((n_p, rows.n_joints), dtype=bool)
    near = np.abs(placed.features @ rows.factor) <= near_line  # (P V, R) near the line
    # (i) body corners near object edges, moving into the object
    pv, r = near[:, :r1].nonzero()
    # (ii) object vertices near body edges, the edge moving toward the vertex
    pv2, r2 = near[:, r1:].nonzero()
    if pv.size + pv2.size <= _FEW_PAIRS:
        return _all_blocked_few(rows, placed, tol, pv, r, pv2, r2)
    if pv.size:
        p_ = rows.corner[r]
        dist = point_segment_distance(p_, placed.points_f[pv], placed.nxt.reshape(-1, 2)[pv])
        vel = rows.velocity[r]
        m = placed.normals_f[pv]
        speed = rows.speed[r]
        into = -(vel[:, 0] * m[:, 0] + vel[:, 1] * m[:, 1]) >= -tol.direction * speed
        hit = (dist <= tol.distance) & into & (speed > tol.resolution)
        hit = _cone_checked(rows, placed, tol, pv, r, hit, corner_rows=True)
        blocked[pv[hit] // n_v, rows.joint[r[hit]]] = True
    # (ii) object vertices near body edges, the edge moving toward the vertex
    pv, r = pv2, r2
    if pv.size:
        x = placed.points_f[pv]
        dist = point_segment_distance(x, rows.start[r], rows.end[r])
        sense = rows.sense[r]
        rq = x - rows.pivot[r]
        vqx = sense * -rq[:, 1]
        vqy = sense * rq[:, 0]
        sq = np.sqrt(vqx * vqx + vqy * vqy)
        n = rows.normal[r]
        toward = vqx * n[:, 0] + vqy * n[:, 1] >= -tol.direction * sq
        hit = (dist <= tol.distance) & toward & (sq > tol.resolution)
        hit = _cone_checked(rows, placed, tol, pv, r, hit, corner_rows=False)
        blocked[pv[hit] // n_v, rows.joint[r1 + r[hit]]] = True
    return np.asarray(blocked.all(axis=1))


def _cone_checked(
    rows: BlockRows,
    placed: PlacedPolygons,
    tol: Tolerances,
    pv: IntArray,
    r: IntArray,
    hit: BoolArray,
    corner_rows: bool,
) -> BoolArray:
    """``hit`` with each corner-on-vertex contact re-tested by :func:`_corner_vertex_blocks`.

    ``pv`` (placement-vertex rows) and ``r`` pair a body corner with an object edge
    (``corner_rows``) or an object vertex with a body edge; a hit where the point is also
    within :attr:`Tolerances.resolution` of the other side's end is a body corner on an
    object vertex.  (Under noise a corner a tolerance away from a vertex may as well touch
    the edge beside it, so only a coincidence that noise cannot explain is re-tested.)
    """
    idx = hit.nonzero()[0]
    if idx.size == 0:
        return hit
    n_v = placed.points.shape[1]
    pts = placed.points_f
    k = pv[idx]
    j = r[idx]
    k_next = k - k % n_v + (k % n_v + 1) % n_v
    if corner_rows:  # a body corner near an object edge: at either end of the edge?
        p = rows.corner[j]
        at_start = norm2(pts[k] - p) <= tol.resolution
        at_end = norm2(pts[k_next] - p) <= tol.resolution
        corner = j
        vertex = np.where(at_start, k, k_next)
    else:  # an object vertex near a body edge: at either end of the edge?
        j_next = j - j % 4 + (j % 4 + 1) % 4
        at_start = norm2(rows.corner[j] - pts[k]) <= tol.resolution
        at_end = norm2(rows.corner[j_next] - pts[k]) <= tol.resolution
        corner = np.where(at_start, j, j_next)
        vertex = k
    on_vertex = (at_start | at_end).nonzero()[0]
    if on_vertex.size == 0:
        return hit
    out = hit.copy()
    for m in on_vertex.tolist():
        out[idx[m]] = _corner_vertex_blocks(
            rows, placed, tol, int(np.asarray(corner)[m]), int(np.asarray(vertex)[m])
        )
    return out


def _corner_vertex_blocks(
    rows: BlockRows, placed: PlacedPolygons, tol: Tolerances, corner: int, vertex: int
) -> bool:
    """Whether turning the joint drives body ``corner`` (a row of ``rows.corner``) into the
    object at placed ``vertex`` (a row of ``placed.points_f``) when the two touch.

    A corner on a vertex blocks the motion ``v`` of the corner exactly when ``v`` lies in
    the cone spanned by the object's edges at the vertex and the reversed body edges at the
    corner (the translations that make the two wedges overlap).  Testing each edge alone, as
    for a corner on an edge's interior, accepts a corner that slides off the vertex.  A
    reflex vertex counts as blocking (its wedge is not convex).
    """
    n_v = placed.points.shape[1]
    first = vertex - vertex % n_v
    here = placed.points_f[vertex]
    prev_ = placed.points_f[first + (vertex % n_v - 1) % n_v]
    next_ = placed.points_f[first + (vertex % n_v + 1) % n_v]
    body = corner - corner % 4
    c = rows.corner[corner]
    c_next = rows.corner[body + (corner % 4 + 1) % 4]
    c_prev = rows.corner[body + (corner % 4 - 1) % 4]
    v = rows.velocity[corner]
    to_prev, to_next = prev_ - here, next_ - here
    if to_next[0] * to_prev[1] - to_next[1] * to_prev[0] < 0:  # a reflex vertex
        return True
    gens = (to_prev, to_next, c - c_next, c - c_prev)
    vx, vy = float(v[0]), float(v[1])
    if vx == 0.0 and vy == 0.0:
        return False
    slack = math.asin(min(1.0, tol.direction))
    phis = [
        math.atan2(vx * float(g[1]) - vy * float(g[0]), vx * float(g[0]) + vy * float(g[1]))
        for g in gens
    ]
    left = [ph for ph in phis if ph >= -slack]
    right = [ph for ph in phis if ph <= slack]
    return bool(left and right and min(left) - max(right) <= math.pi)


#: Up to this many candidate pairs, the exact tests run on plain floats.
_FEW_PAIRS = 32


def _all_blocked_few(
    rows: BlockRows,
    placed: PlacedPolygons,
    tol: Tolerances,
    pv: IntArray,
    r: IntArray,
    pv2: IntArray,
    r2: IntArray,
) -> BoolArray:
    """:func:`all_blocked`'s exact tests on a few candidate pairs, on floats (same arithmetic)."""
    n_v = placed.points.shape[1]
    blocked = [[False] * rows.n_joints for _ in range(placed.size)]
    dist_tol, dir_tol, pivot_tol = tol.distance, tol.direction, tol.resolution
    rl = rows.lists()
    pts = placed.points_f.tolist()
    if pv.size:
        nxt = placed.nxt.reshape(-1, 2).tolist()
        normals = placed.normals_f.tolist()
        hits = []
        for k, j in zip(pv.tolist(), r.tolist(), strict=True):
            hx, hy, vx, vy, speed = rl.corner_rows[j]
            ax, ay = pts[k]
            bx, by = nxt[k]
            mx, my = normals[k]
            hits.append(
                point_segment_distance_1(hx, hy, ax, ay, bx, by) <= dist_tol
                and -(vx * mx + vy * my) >= -dir_tol * speed
                and speed > pivot_tol
            )
        hit = _cone_checked(rows, placed, tol, pv, r, np.array(hits, dtype=bool), True)
        for k, j in zip(pv[hit].tolist(), r[hit].tolist(), strict=True):
            blocked[k // n_v][rl.joint[j]] = True
    if pv2.size:
        r1 = rows.n_corner
        hits = []
        for k, j in zip(pv2.tolist(), r2.tolist(), strict=True):
            x, y = pts[k]
            ax, ay, bx, by, cx, cy, sense, nx, ny = rl.edge_rows[j]
            vqx = sense * -(y - cy)
            vqy = sense * (x - cx)
            sq = math.sqrt(vqx * vqx + vqy * vqy)
            hits.append(
                point_segment_distance_1(x, y, ax, ay, bx, by) <= dist_tol
                and vqx * nx + vqy * ny >= -dir_tol * sq
                and sq > pivot_tol
            )
        hit = _cone_checked(rows, placed, tol, pv2, r2, np.array(hits, dtype=bool), False)
        for k, j in zip(pv2[hit].tolist(), r2[hit].tolist(), strict=True):
            blocked[k // n_v][rl.joint[r1 + j]] = True
    return np.array([all(b) for b in blocked], dtype=bool)


@dataclass
class VerifyContext:
    """Everything about one request that verification needs, computed once.

    ``overlap``, ``sweeps`` and ``blocks`` are the final bodies (inset), the
    sweeping joints' moving features and the blocked joints' bodies, prepared
    for the batched tests (None: no joint sweeps / must be blocked).
    """

    hand: Hand
    reading: GraspReading
    tol: Tolerances
    final_corners: FloatArray
    joints: JointTable
    closing: ClosingStrategy
    overlap: BodySet | None = None
    sweeps: SweepRows | None = None
    blocks: BlockRows | None = None


def make_context(
    hand: Hand,
    reading: GraspReading,
    tol: Tolerances,
    geo: HandGeometry | None = None,
    closing: ClosingStrategy | None = None,
) -> VerifyContext:
    """The verification context of one request.

    ``geo``: the hand at the reading, if known; ``closing``: the strategy the
    hand closed with (default: the hand's own).
    """
    arrays = hand_arrays(hand)
    if geo is None:
        geo = hand_geometry(hand, reading.joint_angles, arrays)
    strategy = closing if closing is not None else hand.closing
    jt, bodies, final = _joint_rows(hand, reading, tol, arrays, geo.corners, strategy)
    assert final is not None
    sw = [j for j, on in enumerate(jt.sweep.tolist()) if on]
    nb = [j for j, on in enumerate(jt.need_block.tolist()) if on]
    sweep_bodies = bodies.start[[i for j in sw for i in bodies.start_sel[j]]]
    block_bodies = bodies.stopped[[i for j in nb for i in bodies.stop_sel[j]]]
    final_bodies = final[0][final[1]]
    # the outward edge normals of all three sets of bodies at once
    n_s, n_b = sweep_bodies.shape[0], block_bodies.shape[0]
    normals = body_edge_normals(np.concatenate([sweep_bodies, block_bodies, final_bodies]))
    sweeps = blocks = None
    if sw:
        owner = [k for k, j in enumerate(sw) for _ in bodies.start_sel[j]]
        sweeps = sweep_rows(
            sweep_bodies,
            owner,
            jt.pivot[sw],
            jt.sense[sw],
            jt.travel[sw] - tol.angle,
            normals[:n_s],
        )
    if nb:
        owner = [k for k, j in enumerate(nb) for _ in bodies.stop_sel[j]]
        blocks = block_rows(
            block_bodies, owner, jt.pivot[nb], jt.sense[nb], normals[n_s : n_s + n_b]
        )
    return VerifyContext(
        hand=hand,
        reading=reading,
        tol=tol,
        final_corners=geo.corners,
        joints=jt,
        closing=strategy,
        overlap=body_set_of(final_bodies, normals[n_s + n_b :]),
        sweeps=sweeps,
        blocks=blocks,
    )


def verify_poses(ctx: VerifyContext, vertices: FloatArray, poses: FloatArray) -> BoolArray:
    """Which candidate poses (P, 3) of an object (V, 2) survive verification."""
    if poses.shape[0] == 0 or ctx.joints.impossible:
        return np.zeros(poses.shape[0], dtype=bool)
    return verify_polygons(ctx, world_from_object(vertices, poses))


def verify_polygons(
    ctx: VerifyContext, polygons: FloatArray, deadline: float = math.inf
) -> BoolArray:
    """:func:`verify_poses` of the object already placed: vertices (P, V, 2), palm frame.

    Past ``deadline`` (a :func:`time.perf_counter` value, checked between chunks) the
    placements not yet tested count as rejected: the caller sees the time and says the
    answer is incomplete.
    """
    if polygons.shape[0] == 0 or ctx.joints.impossible:
        return np.zeros(polygons.shape[0], dtype=bool)
    if ctx.overlap is None:  # a context built by hand: prepare it
        ctx = make_context(ctx.hand, ctx.reading, ctx.tol, closing=ctx.closing)
    assert ctx.overlap is not None
    ok = np.ones(polygons.shape[0], dtype=bool)
    for lo in range(0, polygons.shape[0], _CHUNK):
        if lo > 0 and time.perf_counter() > deadline:
            ok[lo:] = False
            break
        ok[lo : lo + _CHUNK] = _verify_chunk(ctx, placed_polygons(polygons[lo : lo + _CHUNK]))
    if ctx.reading.link_contacts is not None or ctx.reading.palm_contact is not None:
        idx = ok.ravel().nonzero()[0]
        ok[idx] = _contact_flags_agree(ctx, polygons[idx])
    return ok


def verify_placed(ctx: VerifyContext, placed: PlacedPolygons) -> BoolArray:
    """:func:`verify_polygons` of placements already prepared (at most a few dozen)."""
    if placed.size > _CHUNK or ctx.overlap is None:
        return verify_polygons(ctx, placed.points)
    if placed.size == 0 or ctx.joints.impossible:
        return np.zeros(placed.size, dtype=bool)
    ok = _verify_chunk(ctx, placed)
    if ctx.reading.link_contacts is not None or ctx.reading.palm_contact is not None:
        idx = ok.ravel().nonzero()[0]
        ok[idx] = _contact_flags_agree(ctx, placed.points[idx])
    return ok


def _verify_chunk(ctx: VerifyContext, placed: PlacedPolygons) -> BoolArray:
    """Overlap, early-touch and blocking tests of up to ``_CHUNK`` placements, (P,)."""
    assert ctx.overlap is not None
    if placed.size == 1:  # one placement: the tests in turn, each only if the last passed
        ok = not overlap_any(ctx.overlap, placed)[0]
        if ok and ctx.sweeps is not None:
            ok = not touches_before(ctx.sweeps, placed)[0]
        if ok and ctx.blocks is not None:
            ok = bool(all_blocked(ctx.blocks, placed, ctx.tol)[0])
        return np.array([ok])
    good = ~overlap_any(ctx.overlap, placed)
    if ctx.sweeps is not None and good.any():
        keep = good.ravel().nonzero()[0]
        part = placed if keep.size == placed.size else placed.take(keep)
        good[keep] = ~touches_before(ctx.sweeps, part)
    if ctx.blocks is not None and good.any():
        keep = good.ravel().nonzero()[0]
        part = placed if keep.size == placed.size else placed.take(keep)
        good[keep] = all_blocked(ctx.blocks, part, ctx.tol)
    return good


def body_distances(corners: FloatArray, polygons: FloatArray) -> FloatArray:
    """Smallest boundary distance between each pose's object and each body, (P, B)."""
    a = corners
    b = np.roll(corners, -1, axis=1)
    d1 = point_segment_distance(polygons[:, :, None, None, :], a[None, None], b[None, None])
    pa = polygons
    pb = np.roll(polygons, -1, axis=-2)
    d2 = point_segment_distance(corners[None, :, :, None, :], pa[:, None, None], pb[:, None, None])
    return np.asarray(np.minimum(d1.min(axis=(1, 3)), d2.min(axis=(2, 3))))


def _contact_flags_agree(ctx: VerifyContext, polygons: FloatArray) -> BoolArray:
    dist = body_distances(ctx.final_corners, polygons)  # (P, B)
    touching = dist <= ctx.tol.distance
    apart = dist > 0.1 * ctx.tol.distance
    ok = np.ones(polygons.shape[0], dtype=bool)
    r = ctx.reading
    if r.palm_contact is True:
        ok &= touching[:, 0]
    elif r.palm_contact is False:
        ok &= apart[:, 0]
    if r.link_contacts is not None:
        body = 1
        for f, finger in enumerate(ctx.hand.fingers):
            for j in range(finger.n_joints):
                flag = r.link_contacts[f][j]
                if flag is True:
                    ok &= touching[:, body]
                elif flag is False:
                    ok &= apart[:, body]
                body += 1
    return ok
