"""The move-until-contact grasp simulator.

From the open hand (every joint at its lower limit) each finger closes joint by
joint, proximal to distal.  A joint turns toward its upper limit carrying all
links beyond it and stops at the first touch between any of those link bodies
and the object (torque flag ``true``), or at its limit (``false``).  The object
does not move.  First-touch angles are exact (closed form, see
:mod:`graspose.core.sweep`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry import point_segment_distance, world_from_object
from graspose.core.kinematics import (
    CORNER_NAMES,
    EDGE_NAMES,
    PALM_CORNER_NAMES,
    HandGeometry,
    finger_link_corners,
    hand_geometry,
    open_angles,
)
from graspose.core.model import Contact, Hand, ObjectModel, Pose
from graspose.core.overlap import bodies_overlap
from graspose.core.sweep import first_touch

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


def contacts_with_gaps(
    geo: HandGeometry, polygon: FloatArray, eps: float
) -> list[tuple[Contact, float]]:
    """:func:`find_contacts` with each contact's distance (m)."""
    out: list[tuple[Contact, float]] = []
    a = geo.corners
    b = np.roll(geo.corners, -1, axis=1)
    # vertices on body edges: (V, B, 4)
    dist_v = point_segment_distance(polygon[:, None, None, :], a[None], b[None])
    for v, body, edge in zip(*np.nonzero(dist_v <= eps), strict=True):
        gap = float(dist_v[v, body, edge])
        out.append((_vertex_contact(geo, int(v), int(body), int(edge)), gap))
    # body corners on object edges: (B, 4, V)
    pa = polygon
    pb = np.roll(polygon, -1, axis=0)
    dist_c = point_segment_distance(geo.corners[:, :, None, :], pa, pb)
    seen: set[tuple[int, int, int]] = set()
    for body, corner, edge in zip(*np.nonzero(dist_c <= eps), strict=True):
        key = (int(body), int(corner), int(edge))
        if key in seen:
            continue
        seen.add(key)
        out.append((_point_contact(geo, int(body), int(corner), int(edge)), float(dist_c[key])))
    return out


def _vertex_contact(geo: HandGeometry, v: int, body: int, edge: int) -> Contact:
    if body == 0:
        return Contact(kind="vertex_on_palm", vertex=v, face=EDGE_NAMES[edge])
    return Contact(
        kind="vertex_on_link",
        vertex=v,
        finger=int(geo.body_finger[body]),
        link=int(geo.body_link[body]),
        face=EDGE_NAMES[edge],
    )


def _point_contact(geo: HandGeometry, body: int, corner: int, edge: int) -> Contact:
    if body == 0:
        return Contact(kind="palm_point_on_edge", end=PALM_CORNER_NAMES[corner], edge=edge)
    return Contact(
        kind="link_point_on_edge",
        finger=int(geo.body_finger[body]),
        link=int(geo.body_link[body]),
        end=CORNER_NAMES[corner],
        edge=edge,
    )
