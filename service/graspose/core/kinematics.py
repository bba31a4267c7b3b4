"""Forward kinematics and the hand's bodies, faces and points.

Every hand body (the palm and each link) is a rectangle built on its contact
face ``p0 -> p1`` with inner normal ``n`` and depth ``w``.  Its corners are
always listed in the same order,

    0: p0 (proximal inner)   1: p1 (distal inner)
    2: p1 - w n (distal outer)  3: p0 - w n (proximal outer)

and its edges ``k -> k+1`` are, in order, the inner face, the distal cap, the
outer side and the proximal cap, with outward normals ``n, u, -n, -u``
(``u`` the unit face direction).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.model import Finger, Hand

FloatArray = NDArray[np.float64]

EDGE_NAMES = ("inner", "distal_cap", "outer", "proximal_cap")
CORNER_NAMES = ("proximal", "distal", "distal_outer", "proximal_outer")
PALM_CORNER_NAMES = ("start", "end", "end_outer", "start_outer")


def finger_joint_points(finger: Finger, q: FloatArray) -> FloatArray:
    """Joint positions of one finger, shape (n + 1, 2): link ``i`` runs from row i to row i+1."""
    q = np.asarray(q, dtype=float)
    lengths = np.array([link.length for link in finger.links])
    angles = finger.base_angle + finger.flex * np.cumsum(q)
    steps = lengths[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    pts = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return np.asarray(pts + np.asarray(finger.base, dtype=float))


def body_corners(
    p0: FloatArray, p1: FloatArray, inner_normal: FloatArray, width: float
) -> FloatArray:
    """Corners (4, 2) of the rectangle behind face ``p0 -> p1`` (see module docstring)."""
    back = width * inner_normal
    return np.array([p0, p1, p1 - back, p0 - back])


def body_edge_normals(corners: FloatArray) -> FloatArray:
    """Outward unit normals (..., 4, 2) of body edges: inner, distal cap, outer, proximal cap."""
    u = corners[..., 1, :] - corners[..., 0, :]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    n = corners[..., 0, :] - corners[..., 3, :]
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    return np.stack([n, u, -n, -u], axis=-2)


@dataclass(frozen=True)
class HandGeometry:
    """The hand's bodies at one set of joint angles.

    Attributes
    ----------
    corners : ndarray, shape (B, 4, 2)
        Body corners; body 0 is the palm, then each finger's links in order.
    normals : ndarray, shape (B, 4, 2)
        Outward unit normals of each body's four edges.
    body_finger : ndarray, shape (B,)
        Finger index of each body (-1 for the palm).
    body_link : ndarray, shape (B,)
        Link index of each body within its finger (-1 for the palm).
    finger_bodies : list of ndarray
        For each finger, the body indices of its links, proximal first.
    joints : list of ndarray
        For each finger, its joint points (n + 1, 2).
    """

    corners: FloatArray
    normals: FloatArray
    body_finger: NDArray[np.int64]
    body_link: NDArray[np.int64]
    finger_bodies: tuple[NDArray[np.int64], ...]
    joints: tuple[FloatArray, ...]

    @property
    def n_bodies(self) -> int:
        return int(self.corners.shape[0])


def palm_corners(hand: Hand) -> FloatArray:
    p0 = np.asarray(hand.palm.start, dtype=float)
    p1 = np.asarray(hand.palm.end, dtype=float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array([-d[1], d[0]])
    return body_corners(p0, p1, n, hand.palm.width)


def finger_link_corners(finger: Finger, q: FloatArray) -> FloatArray:
    """Corners (n, 4, 2) of one finger's link bodies at joint angles ``q``."""
    pts = finger_joint_points(finger, q)
    out = np.empty((finger.n_joints, 4, 2))
    for i, link in enumerate(finger.links):
        d = pts[i + 1] - pts[i]
        d = d / np.linalg.norm(d)
        n = finger.flex * np.array([-d[1], d[0]])
        out[i] = body_corners(pts[i], pts[i + 1], n, link.width)
    return out


def finger_link_corners_batch(finger: Finger, q: FloatArray) -> FloatArray:
    """Corners (R, n, 4, 2) of one finger's links for R rows of joint angles ``q`` (R, n)."""
    q = np.asarray(q, dtype=float)
    lengths = np.array([link.length for link in finger.links])
    widths = np.array([link.width for link in finger.links])
    angles = finger.base_angle + finger.flex * np.cumsum(q, axis=-1)  # (R, n)
    u = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (R, n, 2)
    steps = lengths[:, None] * u
    p1 = np.asarray(finger.base, dtype=float) + np.cumsum(steps, axis=-2)
    p0 = p1 - steps
    n = finger.flex * np.stack([-u[..., 1], u[..., 0]], axis=-1)
    back = widths[:, None] * n
    return np.stack([p0, p1, p1 - back, p0 - back], axis=-2)


def hand_geometry(hand: Hand, joint_angles: Sequence[Sequence[float]]) -> HandGeometry:
    """Forward kinematics of the whole hand: every body's rectangle at ``joint_angles``."""
    corners = [palm_corners(hand)[None]]
    body_finger = [-1]
    body_link = [-1]
    finger_bodies = []
    joints = []
    next_body = 1
    for f, finger in enumerate(hand.fingers):
        q = np.asarray(joint_angles[f], dtype=float)
        corners.append(finger_link_corners(finger, q))
        joints.append(finger_joint_points(finger, q))
        idx = np.arange(next_body, next_body + finger.n_joints)
        finger_bodies.append(idx)
        body_finger.extend([f] * finger.n_joints)
        body_link.extend(range(finger.n_joints))
        next_body += finger.n_joints
    all_corners = np.concatenate(corners, axis=0)
    return HandGeometry(
        corners=all_corners,
        normals=body_edge_normals(all_corners),
        body_finger=np.array(body_finger),
        body_link=np.array(body_link),
        finger_bodies=tuple(finger_bodies),
        joints=tuple(joints),
    )


def open_angles(hand: Hand) -> list[list[float]]:
    """The open hand: every joint at its lower limit."""
    return [[lo for lo, _ in f.joint_limits] for f in hand.fingers]
