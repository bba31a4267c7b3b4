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
from graspose.core.kinematics import body_edge_normals, finger_link_corners, hand_geometry
from graspose.core.model import GraspReading, Hand
from graspose.core.overlap import any_overlap, inset_bodies
from graspose.core.sweep import first_touch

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
class JointState:
    """The hand as it was when one joint moved (for the sweep and block tests)."""

    finger: int
    joint: int
    pivot: FloatArray  # (2,)
    sense: int
    travel: float  # measured angle minus lower limit
    start: FloatArray  # (K, 4, 2) moving bodies at the lower limit
    stopped: FloatArray  # (K, 4, 2) moving bodies at the measured angle
    flag: bool | None
    at_upper: bool


def joint_states(hand: Hand, reading: GraspReading, tol: Tolerances) -> list[JointState]:
    out = []
    for f, finger in enumerate(hand.fingers):
        q_meas = np.asarray(reading.joint_angles[f], dtype=float)
        for j in range(finger.n_joints):
            lo, hi = finger.joint_limits[j]
            q = np.array([lo for lo, _ in finger.joint_limits], dtype=float)
            q[:j] = q_meas[:j]
            start = finger_link_corners(finger, q)[j:]
            q[j] = q_meas[j]
            stopped = finger_link_corners(finger, q)[j:]
            out.append(
                JointState(
                    finger=f,
                    joint=j,
                    pivot=start[0, 0].copy(),
                    sense=finger.flex,
                    travel=float(q_meas[j] - lo),
                    start=start,
                    stopped=stopped,
                    flag=reading.torque_flags[f][j],
                    at_upper=bool(q_meas[j] >= hi - tol.angle),
                )
            )
    return out


def _blocked(state: JointState, polygons: FloatArray, tol: Tolerances) -> BoolArray:
    """Whether turning the joint further drives a near contact into the object, per pose."""
    c = state.pivot
    s = float(state.sense)
    bodies = state.stopped
    # (i) body corners near object edges, moving into the object.
    pts = bodies.reshape(-1, 2)  # (M, 2)
    a = polygons
    b = np.roll(polygons, -1, axis=-2)
    m = polygon_edge_normals(polygons)  # (P, V, 2)
    dist = point_segment_distance(pts[None, :, None, :], a[:, None], b[:, None])  # (P, M, V)
    vel = s * np.stack([-(pts[:, 1] - c[1]), pts[:, 0] - c[0]], axis=-1)  # (M, 2)
    speed = np.linalg.norm(vel, axis=-1)
    into = -np.einsum("mk,pvk->pmv", vel, m) >= -tol.direction * speed[None, :, None]
    hit1 = np.any((dist <= tol.distance) & into & (speed[None, :, None] > 0), axis=(1, 2))
    # (ii) object vertices near body edges, the edge moving toward the vertex.
    ea = bodies.reshape(-1, 2)
    eb = np.roll(bodies, -1, axis=1).reshape(-1, 2)
    en = body_edge_normals(bodies).reshape(-1, 2)
    dist2 = point_segment_distance(polygons[:, :, None, :], ea[None, None], eb[None, None])
    rel = polygons - c  # (P, V, 2)
    vq = s * np.stack([-rel[..., 1], rel[..., 0]], axis=-1)  # (P, V, 2)
    sq = np.linalg.norm(vq, axis=-1)
    toward = np.einsum("pvk,ek->pve", vq, en) >= -tol.direction * sq[..., None]
    hit2 = np.any((dist2 <= tol.distance) & toward & (sq[..., None] > 0), axis=(1, 2))
    return np.asarray(hit1 | hit2)


@dataclass
class VerifyContext:
    """Everything about one request that verification needs, computed once."""

    hand: Hand
    reading: GraspReading
    tol: Tolerances
    final_corners: FloatArray
    states: list[JointState]


def make_context(hand: Hand, reading: GraspReading, tol: Tolerances) -> VerifyContext:
    geo = hand_geometry(hand, reading.joint_angles)
    return VerifyContext(
        hand=hand,
        reading=reading,
        tol=tol,
        final_corners=geo.corners,
        states=joint_states(hand, reading, tol),
    )


def verify_poses(ctx: VerifyContext, vertices: FloatArray, poses: FloatArray) -> BoolArray:
    """Which candidate poses (P, 3) of an object (V, 2) survive verification."""
    if poses.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    polygons = world_from_object(vertices, poses)  # (P, V, 2)
    tol = ctx.tol
    ok = ~any_overlap(polygons, ctx.final_corners, inset=tol.distance)
    for st in ctx.states:
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            break
        poly = polygons[idx]
        passed = np.ones(idx.size, dtype=bool)
        if st.travel > tol.angle:
            inner, alive = inset_bodies(st.start.copy(), tol.distance)
            if np.any(alive):
                ft = first_touch(inner[alive], st.pivot, st.sense, poly, st.travel)
                passed &= ~(ft < st.travel - tol.angle)
        if st.flag is True:
            passed &= _blocked(st, poly, tol)
        elif st.flag is False:
            passed &= st.at_upper
        elif not st.at_upper:
            passed &= _blocked(st, poly, tol)
        ok[idx] = passed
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
