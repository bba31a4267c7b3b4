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
from dataclasses import dataclass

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
    PlacedPolygons,
    placed_polygons,
    point_segment_distance,
    world_from_object,
)
from graspose.core.geometry.sweep import SweepRows, sweep_rows, touches_before
from graspose.core.kernels import contiguous, kernels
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
        contact (:func:`all_blocked`).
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
    corner: FloatArray
    velocity: FloatArray
    speed: FloatArray
    start: FloatArray
    end: FloatArray
    normal: FloatArray
    pivot: FloatArray
    sense: FloatArray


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
    return BlockRows(
        n_corner=pts.shape[0],
        joint=np.concatenate([owner4, owner4]),
        n_joints=int(pivot.shape[0]),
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

    A joint is blocked when turning it further drives a near contact into the object: a
    body corner near an object edge moving into the object, or an object vertex near a body
    edge that moves toward it.  A body corner on an object vertex (within
    :attr:`Tolerances.resolution`) blocks only when the corner's motion lies in the cone of
    the two wedges' edges (the translations that make them overlap); testing each edge alone
    would accept a corner that slides off the vertex, and a reflex vertex always blocks.
    The compiled kernel (``_kernels.c``) does the tests for one placement or thousands.
    """
    n_p, n_v = placed.size, placed.points.shape[1]
    out = np.empty(n_p, dtype=bool)
    if n_p == 0:
        return out
    r1 = rows.n_corner
    kernels.blocked(
        contiguous(rows.corner),
        contiguous(rows.velocity),
        contiguous(rows.speed),
        contiguous(rows.end),
        contiguous(rows.normal),
        contiguous(rows.pivot),
        contiguous(rows.sense),
        np.ascontiguousarray(rows.joint[:r1], dtype=np.int64),
        rows.n_joints,
        contiguous(placed.points_f),
        contiguous(placed.nxt.reshape(-1, 2)),
        contiguous(placed.normals_f),
        n_v,
        float(tol.distance),
        float(tol.direction),
        float(tol.resolution),
        out,
    )
    return out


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
