"""The move-until-contact grasp simulator.

From the open hand (every joint at its lower limit) each finger closes joint by
joint, proximal to distal.  A joint turns toward its upper limit carrying all
links beyond it and stops at the first touch between any of those link bodies
and the object (torque flag ``true``), or at its limit (``false``).  The object
does not move.  First-touch angles are exact (closed form, see
:mod:`graspose.core.geometry.sweep`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.kinematics import (
    HandGeometry,
    body_contact,
    finger_link_corners,
    hand_geometry,
    open_angles,
)
from graspose.core.geometry.overlap import bodies_overlap
from graspose.core.geometry.planar import (
    F_M,
    F_MX,
    F_ONE,
    F_X,
    N_FEATURES,
    point_segment_distance,
    polygon_edge_normals,
    world_from_object,
)
from graspose.core.geometry.sweep import first_touch
from graspose.core.model import Contact, Hand, ObjectModel, Pose

FloatArray = NDArray[np.float64]

#: A body and the object closer than this (relative to the hand's size) are in contact.
CONTACT_REL_EPS = 1e-8


@dataclass(frozen=True)
class SimulatedGrasp:
    """The hand's reading after a simulated move-until-contact grasp."""

    joint_angles: tuple[tuple[float, ...], ...]
    torque_flags: tuple[tuple[bool, ...], ...]
    contacts: tuple[Contact, ...]
    link_contacts: tuple[tuple[bool, ...], ...]
    palm_contact: bool


def simulate_grasp(hand: Hand, obj: ObjectModel, pose: Pose) -> SimulatedGrasp:
    """Close ``hand`` on ``obj`` placed at ``pose`` by move-until-contact.

    Raises
    ------
    GraspSimulationError
        When the open hand already overlaps the object.
    """
    polygon = world_from_object(obj.vertex_array, pose.as_array())
    eps = CONTACT_REL_EPS * hand.scale
    open_q = open_angles(hand)
    geo = hand_geometry(hand, open_q)
    hit = bodies_overlap(polygon, geo.corners, inset=eps)
    if np.any(hit):
        body = int(np.argmax(hit))
        where = (
            "palm"
            if body == 0
            else (f"finger {int(geo.body_finger[body])} link {int(geo.body_link[body])}")
        )
        raise GraspSimulationError(f"the open hand already overlaps the object ({where})")

    angles: list[tuple[float, ...]] = []
    flags: list[tuple[bool, ...]] = []
    for finger in hand.fingers:
        q = np.array([lo for lo, _ in finger.joint_limits], dtype=float)
        f_flags = []
        for j in range(finger.n_joints):
            corners = finger_link_corners(finger, q)
            joints = corners[:, 0, :]
            hi = finger.joint_limits[j][1]
            travel = hi - q[j]
            delta = float(first_touch(corners[j:], joints[j], finger.flex, polygon, travel))
            if np.isfinite(delta) and delta < travel:
                q[j] += delta
                f_flags.append(True)
            else:
                q[j] = hi
                f_flags.append(False)
        angles.append(tuple(float(x) for x in q))
        flags.append(tuple(f_flags))

    final = hand_geometry(hand, angles)
    contacts = find_contacts(final, polygon, eps)
    link_contacts = [[False] * f.n_joints for f in hand.fingers]
    palm_contact = False
    for c in contacts:
        if c.finger is None:
            palm_contact = True
        else:
            assert c.link is not None
            link_contacts[c.finger][c.link] = True
    return SimulatedGrasp(
        joint_angles=tuple(angles),
        torque_flags=tuple(flags),
        contacts=tuple(contacts),
        link_contacts=tuple(tuple(r) for r in link_contacts),
        palm_contact=palm_contact,
    )


def find_contacts(geo: HandGeometry, polygon: FloatArray, eps: float) -> list[Contact]:
    """All vertex-on-face and body-point-on-edge contacts closer than ``eps``.

    Parameters
    ----------
    geo : HandGeometry
        The hand's bodies.
    polygon : ndarray, shape (V, 2)
        Object vertices in the palm frame.
    """
    return [c for c, _gap in contacts_with_gaps(geo, polygon, eps)]


def contact_factor(geo: HandGeometry) -> FloatArray:
    """The factor (N_FEATURES, 8B) of :func:`contacts_with_gaps`' line distances.

    With a placement's :attr:`~graspose.core.geometry.planar.PlacedPolygons.features`
    (V rows), columns ``[0, 4B)`` give each object vertex's signed distance to
    each body edge line and columns ``[4B, 8B)`` each body corner's signed
    distance to each object edge line.
    """
    corners = geo.corners.reshape(-1, 2)
    normals = geo.normals.reshape(-1, 2)
    n_e = corners.shape[0]
    factor = np.zeros((N_FEATURES, 2 * n_e))
    factor[F_X, :n_e], factor[F_X + 1, :n_e] = normals[:, 0], normals[:, 1]
    factor[F_ONE, :n_e] = -(normals[:, 0] * corners[:, 0] + normals[:, 1] * corners[:, 1])
    factor[F_M, n_e:], factor[F_M + 1, n_e:], factor[F_MX, n_e:] = corners[:, 0], corners[:, 1], -1
    return factor


def contacts_with_gaps(
    geo: HandGeometry,
    polygon: FloatArray,
    eps: float,
    edges: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    features: tuple[FloatArray, FloatArray] | None = None,
) -> list[tuple[Contact, float]]:
    """:func:`find_contacts` with each contact's distance (m).

    A point is within ``eps`` of a segment only if it is within ``eps`` of the
    segment's line; the line distances come from matrix products and only the
    pairs near a line get the exact point-segment distance.  ``edges`` are the
    polygon's edge ends (V, 2), unit normals (V, 2) and ``normal . start`` (V,)
    when the caller has them; ``features`` the placement's feature rows
    (V, N_FEATURES) and :func:`contact_factor` of ``geo``
    (:class:`~graspose.core.geometry.planar.PlacedPolygons`).
    """
    out: list[tuple[Contact, float]] = []
    corners = geo.corners.reshape(-1, 2)  # (4B, 2); edge k of a body runs from corner k
    ends = np.concatenate([geo.corners[:, 1:], geo.corners[:, :1]], axis=1).reshape(-1, 2)
    near_line = eps * (1.0 + 1e-6) + 1e-300
    n_e = corners.shape[0]
    if edges is None:
        pb = np.concatenate([polygon[1:], polygon[:1]], axis=0)
        m = polygon_edge_normals(polygon, pb)
        m_off = m[:, 0] * polygon[:, 0] + m[:, 1] * polygon[:, 1]
    else:
        pb, m, m_off = edges
    if features is not None:
        near = np.abs(features[0] @ features[1]) <= near_line  # (V, 8B)
        vs, es = near[:, :n_e].nonzero()
        hs, ps = near[:, n_e:].T.nonzero()
    else:
        normals = geo.normals.reshape(-1, 2)
        offset = normals[:, 0] * corners[:, 0] + normals[:, 1] * corners[:, 1]
        vs, es = (np.abs(polygon @ normals.T - offset) <= near_line).nonzero()
        hs, ps = (np.abs(corners @ m.T - m_off) <= near_line).nonzero()
    gaps_v = point_segment_distance(polygon[vs], corners[es], ends[es]).tolist()
    gaps_c = point_segment_distance(corners[hs], polygon[ps], pb[ps]).tolist()
    # vertices on body edges, in (vertex, body, edge) order
    for v, e, gap in zip(vs.tolist(), es.tolist(), gaps_v, strict=True):
        if gap <= eps:
            out.append((_vertex_contact(geo, v, e // 4, e % 4), gap))
    # body corners on object edges, in (body, corner, edge) order
    for h, e, gap in zip(hs.tolist(), ps.tolist(), gaps_c, strict=True):
        if gap <= eps:
            out.append((_point_contact(geo, h // 4, h % 4, e), gap))
    return out


def _vertex_contact(geo: HandGeometry, v: int, body: int, edge: int) -> Contact:
    return body_contact(geo, body, v, edge, None, None)


def _point_contact(geo: HandGeometry, body: int, corner: int, edge: int) -> Contact:
    return body_contact(geo, body, None, None, corner, edge)
