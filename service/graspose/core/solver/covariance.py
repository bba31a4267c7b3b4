"""Pose uncertainty from the contact constraints (docs/solver.md).

Each contact of a candidate is one scalar constraint ``g(pose, q) = 0``: the
signed distance between a point and a line, one of them on the object and the
other on a hand body.  To first order a change of the pose and of the joint
angles keeps every contact when

    J_pose @ d_pose + J_joint @ d_q = 0,

where a contact at point ``P`` with unit normal ``N`` contributes the row

    J_pose  = [N_x, N_y, N . (z x (P - t))]
    J_joint = -N . (flex_f z x (P - c_j))   for each joint j that carries its body

(``t`` is the pose's translation, ``c_j`` the joint's pivot, ``flex_f`` its
finger's sense).  With independent joint noise of standard deviation ``sigma``
the least-squares pose ``d_pose = -pinv(J_pose) @ J_joint @ d_q`` has the
covariance

    C = sigma^2 * A @ A.T,   A = pinv(J_pose) @ J_joint   (3 x n_joints).

It is defined when the contacts fix the pose (``J_pose`` of rank 3).  The
first-order ``C`` is singular when fewer noisy joints than three move the
contacts (a part resting on the palm has its height and tilt fixed by the
palm); a floor of second order in the noise, ``(sigma^2 L)^2`` on x and y and
``sigma^4`` on theta (``L`` the hand's size), keeps it invertible without
changing any direction that the joints move.  A contact listed twice (one
physical touch seen from two hand features) adds the same row twice; duplicate
rows are dropped so that it is counted once.

The solver adds the spread of a candidate's group (the placements that put
the part on the same points through other contact interpretations) to ``C``:
under noise any of them may be the one the truth follows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.geometry.kinematics import (
    CORNER_NAMES,
    EDGE_NAMES,
    PALM_CORNER_NAMES,
    HandGeometry,
)
from graspose.core.geometry.planar import polygon_edge_normals, world_from_object
from graspose.core.model import Contact, Hand

FloatArray = NDArray[np.float64]

#: Singular values of ``J_pose`` below this share of the largest are dependent directions.
RANK_RTOL = 1e-6


@dataclass(frozen=True)
class ContactJacobians:
    """The linearised contact constraints of one candidate.

    Attributes
    ----------
    pose : ndarray, shape (C, 3)
        Derivatives of each distinct contact's gap by the pose (x, y, theta); the
        translation columns are unit normals (m/m), the rotation column is in m/rad.
    joint : ndarray, shape (C, J)
        Derivatives by the joint angles (m/rad), joints in the reading's order.
    """

    pose: FloatArray
    joint: FloatArray

    @property
    def rank(self) -> int:
        """The number of independent contact constraints (0 to 3)."""
        return constraint_rank(self.pose)


def constraint_rank(pose_jacobian: FloatArray) -> int:
    """The rank of a contact Jacobian ``(C, 3)``, with the rotation column scaled to metres.

    The rotation column is divided by the contacts' spread so that the three columns
    compare; a direction is independent when its singular value exceeds
    :data:`RANK_RTOL` of the largest.
    """
    if pose_jacobian.shape[0] == 0:
        return 0
    scaled = _balanced(pose_jacobian)
    s = np.linalg.svd(scaled, compute_uv=False)
    return int(np.count_nonzero(s > RANK_RTOL * s[0])) if s[0] > 0 else 0


def _balanced(pose_jacobian: FloatArray) -> FloatArray:
    lever = float(np.max(np.abs(pose_jacobian[:, 2]))) or 1.0
    out = pose_jacobian.copy()
    out[:, 2] /= lever
    return out


def contact_jacobians(
    hand: Hand,
    geo: HandGeometry,
    vertices: FloatArray,
    pose: FloatArray,
    contacts: Sequence[Contact],
) -> ContactJacobians:
    """The contact constraints of ``contacts`` at ``pose``, linearised.

    Parameters
    ----------
    hand : Hand
    geo : HandGeometry
        The hand at the reading's joint angles.
    vertices : ndarray, shape (V, 2)
        The object polygon, object frame.
    pose : ndarray, shape (3,)
        The candidate pose (x, y, theta).
    contacts : sequence of Contact
        The candidate's contacts, in the wire's vocabulary.
    """
    polygon = world_from_object(vertices, pose)
    edge_normals = polygon_edge_normals(polygon)  # (V, 2), outward
    t = pose[:2]
    offsets = np.cumsum([0] + [f.n_joints for f in hand.fingers])
    n_joints = int(offsets[-1])
    rows_pose: list[list[float]] = []
    rows_joint: list[FloatArray] = []
    for c in contacts:
        point_normal = _point_and_normal(c, geo, polygon, edge_normals)
        if point_normal is None:
            continue
        (px, py), (nx, ny), finger, link = point_normal
        rx, ry = px - t[0], py - t[1]
        rows_pose.append([nx, ny, nx * -ry + ny * rx])
        row = np.zeros(n_joints)
        if finger >= 0:
            flex = float(hand.fingers[finger].flex)
            pivots = geo.joints[finger]
            for j in range(link + 1):
                cx, cy = float(pivots[j][0]), float(pivots[j][1])
                # the hand's surface at P moves with flex * z x (P - c_j) per unit q_j
                row[offsets[finger] + j] = -flex * (nx * -(py - cy) + ny * (px - cx))
        rows_joint.append(row)
    jp = np.array(rows_pose, dtype=float).reshape(-1, 3)
    jq = np.array(rows_joint, dtype=float).reshape(-1, n_joints)
    keep = _distinct_rows(np.concatenate([jp, jq], axis=1))
    return ContactJacobians(pose=jp[keep], joint=jq[keep])


def _point_and_normal(
    c: Contact, geo: HandGeometry, polygon: FloatArray, edge_normals: FloatArray
) -> tuple[tuple[float, float], tuple[float, float], int, int] | None:
    """The contact's point (palm frame), unit normal, finger (-1: palm) and link."""
    if c.kind in ("vertex_on_palm", "vertex_on_link"):
        finger, link = (-1, -1) if c.kind == "vertex_on_palm" else (c.finger, c.link)
        if finger is None or link is None or c.vertex is None:
            return None
        body = 0 if finger < 0 else int(geo.finger_bodies[finger][link])
        face = EDGE_NAMES.index(c.face or "inner")
        p = polygon[c.vertex]
        n = geo.normals[body, face]
        return (float(p[0]), float(p[1])), (float(n[0]), float(n[1])), finger, link
    if c.kind in ("palm_point_on_edge", "link_point_on_edge"):
        if c.kind == "palm_point_on_edge":
            finger, link, names = -1, -1, PALM_CORNER_NAMES
        else:
            if c.finger is None or c.link is None:
                return None
            finger, link, names = c.finger, c.link, CORNER_NAMES
        if c.edge is None or c.end not in names:
            return None
        body = 0 if finger < 0 else int(geo.finger_bodies[finger][link])
        p = geo.corners[body, names.index(c.end)]
        n = edge_normals[c.edge]
        return (float(p[0]), float(p[1])), (float(n[0]), float(n[1])), finger, link
    return None


def _distinct_rows(rows: FloatArray) -> NDArray[np.int64]:
    """Indices of the rows (C, K) that are not a repeat (up to sign) of an earlier row."""
    keep: list[int] = []
    scale = float(np.max(np.abs(rows))) if rows.size else 1.0
    for i in range(rows.shape[0]):
        if not any(
            np.allclose(rows[i], s * rows[k], rtol=0.0, atol=1e-9 * scale)
            for k in keep
            for s in (1.0, -1.0)
        ):
            keep.append(i)
    return np.array(keep, dtype=np.int64)


def pose_covariance(jac: ContactJacobians, sigma: float, scale: float) -> FloatArray | None:
    """The covariance (3, 3) of (x, y, theta) at joint noise ``sigma`` (rad), or None.

    ``scale`` is the hand's size (m), for the second-order floor.  None when the
    contacts do not fix the pose (fewer than three independent constraints):
    the pose is then free along some direction.
    """
    if jac.rank < 3 or not np.isfinite(jac.pose).all() or not np.isfinite(jac.joint).all():
        return None
    with np.errstate(over="ignore", invalid="ignore"):
        A = np.linalg.pinv(jac.pose) @ jac.joint  # (3, J)
        var = np.float64(sigma) ** 2
        floor = np.array([var * scale, var * scale, var]) ** 2
        cov = var * (A @ A.T) + np.diag(floor)
    if not np.isfinite(cov).all():  # a hand far outside any physical size
        return None
    return np.asarray(0.5 * (cov + cov.T))


@dataclass(frozen=True)
class Uncertainty:
    """A covariance's 1-sigma sizes, in the units an engineer reads.

    Attributes
    ----------
    semi_axes_mm : tuple of float
        Major and minor semi-axes of the translation's 1-sigma ellipse (mm).
    theta_deg : float
        Standard deviation of theta (degrees).
    """

    semi_axes_mm: tuple[float, float]
    theta_deg: float


def uncertainty_of(cov: FloatArray) -> Uncertainty:
    """The 1-sigma semi-axes (mm) and the theta deviation (degrees) of a covariance (3, 3)."""
    xy = np.linalg.eigvalsh(cov[:2, :2])
    major, minor = (math.sqrt(max(float(v), 0.0)) * 1000.0 for v in xy[::-1])
    return Uncertainty((major, minor), math.degrees(math.sqrt(max(float(cov[2, 2]), 0.0))))


def mahalanobis(cov: FloatArray, delta: FloatArray) -> float:
    """``sqrt(delta' C^-1 delta)`` for a pose difference (3,) (theta wrapped by the caller)."""
    return float(math.sqrt(max(float(delta @ np.linalg.solve(cov, delta)), 0.0)))
