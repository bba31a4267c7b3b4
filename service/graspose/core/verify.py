"""Verification of generated poses (DESIGN.md §4.4), vectorised over candidate poses.

A pose survives when

1. the object overlaps no hand body deeper than the tolerance;
2. every joint's sweep from its lower limit to its measured angle (proximal
   joints at their measured angles, distal joints at their lower limits — the
   state of the hand when that joint moved) meets no object before the
   measured angle ("no early block");
3. a joint flagged ``true`` is blocked at its measured angle: in that state,
   some near contact of the links it carries moves into the object as the
   joint turns further; a joint flagged ``false`` sits at its upper limit;
   ``null`` accepts either;
4. given link / palm contact flags agree with the contacts at the pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry import point_segment_distance, polygon_edge_normals, world_from_object
from graspose.core.kinematics import body_edge_normals, finger_link_corners_batch, hand_geometry
from graspose.core.model import GraspReading, Hand
from graspose.core.overlap import any_overlap, inset_bodies
from graspose.core.sweep import first_touch_batch

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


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
    """

    distance: float
    angle: float
    direction: float


def tolerances_for(hand: Hand, joint_noise: float) -> Tolerances:
    """Tolerances at declared joint noise ``joint_noise`` (rad, one sigma).

    The distance tolerance is 3 sigma of the displacement of the farthest
    fingertip, ``sigma * sqrt(sum_i r_i^2)`` with ``r_i`` the lever from joint
    ``i`` to the tip, plus a float floor relative to the hand's size.
    """
    lever = 0.0
    for f in hand.fingers:
        lengths = np.array([lk.length for lk in f.links])
        r = np.cumsum(lengths[::-1])[::-1]  # distance bound from joint i to the tip
        lever = max(lever, float(np.sqrt(np.sum(r * r))))
    floor = 1e-9 * hand.scale
    return Tolerances(
        distance=floor + 3.0 * joint_noise * lever,
        angle=1e-9 + 4.0 * joint_noise,
        direction=1e-6 + 3.0 * joint_noise,
    )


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


def joint_table(hand: Hand, reading: GraspReading, tol: Tolerances) -> JointTable:
    k_max = max(f.n_joints for f in hand.fingers)
    pivots, senses, travels, starts, stops, sweeps, needs = [], [], [], [], [], [], []
    impossible = False
    for f, finger in enumerate(hand.fingers):
        n = finger.n_joints
        lo = np.array([a for a, _ in finger.joint_limits])
        hi = np.array([b for _, b in finger.joint_limits])
        q_meas = np.asarray(reading.joint_angles[f], dtype=float)
        # row j: joints before j measured, joint j and beyond at their lower limits
        tri = np.tril(np.ones((n, n), dtype=bool), -1)
        q_start = np.where(tri, q_meas[None, :], lo[None, :])
        q_stop = np.where(tri | np.eye(n, dtype=bool), q_meas[None, :], lo[None, :])
        c_start = finger_link_corners_batch(finger, q_start)  # (n, n, 4, 2)
        c_stop = finger_link_corners_batch(finger, q_stop)
        at_upper = q_meas >= hi - tol.angle
        for j in range(n):
            inner, alive = inset_bodies(c_start[j, j:], tol.distance)
            inner = inner[alive] if np.any(alive) else c_start[j, j:]
            starts.append(_pad(inner, k_max))
            stops.append(_pad(c_stop[j, j:], k_max))
            pivots.append(c_start[j, j, 0])
            senses.append(float(finger.flex))
            travel = float(q_meas[j] - lo[j])
            travels.append(travel)
            sweeps.append(bool(travel > tol.angle and np.any(alive)))
            flag = reading.torque_flags[f][j]
            needs.append(bool(flag is True or (flag is None and not at_upper[j])))
            impossible |= flag is False and not at_upper[j]
    return JointTable(
        pivot=np.array(pivots),
        sense=np.array(senses),
        travel=np.array(travels),
        start=np.array(starts),
        stopped=np.array(stops),
        sweep=np.array(sweeps),
        need_block=np.array(needs),
        impossible=bool(impossible),
    )


def _pad(bodies: FloatArray, k: int) -> FloatArray:
    if bodies.shape[0] == k:
        return bodies
    return np.concatenate([bodies, np.repeat(bodies[-1:], k - bodies.shape[0], axis=0)])


def blocked_batch(
    bodies: FloatArray, pivot: FloatArray, sense: FloatArray, polygons: FloatArray, tol: Tolerances
) -> BoolArray:
    """Whether turning each joint further drives a near contact into the object, (J, P).

    Parameters
    ----------
    bodies : ndarray, shape (J, K, 4, 2)
        Bodies carried by each joint, at the measured angle.
    pivot : ndarray, shape (J, 2)
    sense : ndarray, shape (J,)
    polygons : ndarray, shape (P, V, 2)
    """
    n_j = bodies.shape[0]
    pts = bodies.reshape(n_j, -1, 2)  # (J, M, 2)
    a = polygons
    b = np.roll(polygons, -1, axis=-2)
    m = polygon_edge_normals(polygons)  # (P, V, 2)
    # (i) body corners near object edges, moving into the object: (J, P, M, V)
    dist = point_segment_distance(pts[:, None, :, None, :], a[None, :, None], b[None, :, None])
    rel = pts - pivot[:, None, :]
    vel = sense[:, None, None] * np.stack([-rel[..., 1], rel[..., 0]], axis=-1)  # (J, M, 2)
    speed = np.linalg.norm(vel, axis=-1)[:, None, :, None]
    into = -np.einsum("jmk,pvk->jpmv", vel, m) >= -tol.direction * speed
    hit1 = np.any((dist <= tol.distance) & into & (speed > 0), axis=(2, 3))
    # (ii) object vertices near body edges, the edge moving toward the vertex: (J, P, V, E)
    ea = pts
    eb = np.roll(bodies, -1, axis=2).reshape(n_j, -1, 2)
    en = body_edge_normals(bodies).reshape(n_j, -1, 2)
    dist2 = point_segment_distance(
        polygons[None, :, :, None, :], ea[:, None, None], eb[:, None, None]
    )
    rq = polygons[None] - pivot[:, None, None, :]  # (J, P, V, 2)
    vq = sense[:, None, None, None] * np.stack([-rq[..., 1], rq[..., 0]], axis=-1)
    sq = np.linalg.norm(vq, axis=-1)[..., None]
    toward = np.einsum("jpvk,jek->jpve", vq, en) >= -tol.direction * sq
    hit2 = np.any((dist2 <= tol.distance) & toward & (sq > 0), axis=(2, 3))
    return np.asarray(hit1 | hit2)


@dataclass
class VerifyContext:
    """Everything about one request that verification needs, computed once."""

    hand: Hand
    reading: GraspReading
    tol: Tolerances
    final_corners: FloatArray
    joints: JointTable


def make_context(hand: Hand, reading: GraspReading, tol: Tolerances) -> VerifyContext:
    geo = hand_geometry(hand, reading.joint_angles)
    return VerifyContext(
        hand=hand,
        reading=reading,
        tol=tol,
        final_corners=geo.corners,
        joints=joint_table(hand, reading, tol),
    )


def verify_poses(ctx: VerifyContext, vertices: FloatArray, poses: FloatArray) -> BoolArray:
    """Which candidate poses (P, 3) of an object (V, 2) survive verification."""
    if poses.shape[0] == 0 or ctx.joints.impossible:
        return np.zeros(poses.shape[0], dtype=bool)
    polygons = world_from_object(vertices, poses)  # (P, V, 2)
    tol = ctx.tol
    ok = ~any_overlap(polygons, ctx.final_corners, inset=tol.distance)
    jt = ctx.joints
    idx = np.nonzero(ok)[0]
    if idx.size and np.any(jt.sweep):
        s = jt.sweep
        ft = first_touch_batch(jt.start[s], jt.pivot[s], jt.sense[s], polygons[idx], jt.travel[s])
        early = np.any(ft < (jt.travel[s] - tol.angle)[:, None], axis=0)
        ok[idx[early]] = False
        idx = idx[~early]
    if idx.size and np.any(jt.need_block):
        nb = jt.need_block
        blocked = blocked_batch(jt.stopped[nb], jt.pivot[nb], jt.sense[nb], polygons[idx], tol)
        ok[idx[~np.all(blocked, axis=0)]] = False
    if ctx.reading.link_contacts is not None or ctx.reading.palm_contact is not None:
        ok &= _contact_flags_agree(ctx, polygons)
    return ok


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
