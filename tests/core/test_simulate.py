"""The move-until-contact simulator: exact first touch, flags, contacts, bad starts."""

from __future__ import annotations

import numpy as np
import pytest

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.kinematics import finger_link_corners
from graspose.core.geometry.overlap import bodies_overlap
from graspose.core.geometry.planar import world_from_object
from graspose.core.geometry.sweep import first_touch
from graspose.core.model import Pose
from graspose.core.simulation.grasp import simulate_grasp
from support.core_gallery import PENTAGON, SQUARE, gallery_object, two_link_hand


def test_first_touch_is_exact_to_1e9() -> None:
    hand = two_link_hand()
    obj = gallery_object(PENTAGON)
    pose = Pose(0.003, 0.04, 0.3)
    g = simulate_grasp(hand, obj, pose)
    poly = world_from_object(obj.vertex_array, pose.as_array())
    for f, finger in enumerate(hand.fingers):
        q = np.array(g.joint_angles[f])
        for j, flag in enumerate(g.torque_flags[f]):
            if not flag:
                continue
            # state when joint j moved: distal joints at their lower limits
            state = q.copy()
            state[j + 1 :] = [lo for lo, _ in finger.joint_limits[j + 1 :]]
            for delta, overlap in ((-1e-9, False), (1e-6, True)):
                probe = state.copy()
                probe[j] += delta
                corners = finger_link_corners(finger, probe)[j:]
                hit = bool(np.any(bodies_overlap(poly, corners, inset=-1e-12)))
                assert hit == overlap, (f, j, delta)


def test_sweep_matches_bisection() -> None:
    hand = two_link_hand()
    finger = hand.fingers[1]
    poly = world_from_object(gallery_object(SQUARE).vertex_array, np.array([0.02, 0.05, 0.4]))
    q = np.array([lo for lo, _ in finger.joint_limits])
    corners = finger_link_corners(finger, q)
    exact = float(first_touch(corners, corners[0, 0], finger.flex, poly, 3.0))
    lo, hi = 0.0, 3.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        probe = q.copy()
        probe[0] += mid
        if np.any(bodies_overlap(poly, finger_link_corners(finger, probe), inset=0.0)):
            hi = mid
        else:
            lo = mid
    assert abs(exact - hi) < 1e-9


def test_flags_false_means_upper_limit() -> None:
    hand = two_link_hand()
    g = simulate_grasp(hand, gallery_object(SQUARE), Pose(0.0, 0.04, 0.1))
    for finger, angles, flags in zip(hand.fingers, g.joint_angles, g.torque_flags, strict=True):
        for (lo, hi), q, flag in zip(finger.joint_limits, angles, flags, strict=True):
            assert lo <= q <= hi
            if not flag:
                assert q == hi


def test_no_object_in_reach_closes_every_joint_to_its_limit() -> None:
    hand = two_link_hand()
    g = simulate_grasp(hand, gallery_object(SQUARE), Pose(0.0, 0.5, 0.0))
    assert all(not f for row in g.torque_flags for f in row)
    assert g.contacts == ()


def test_open_hand_overlapping_the_object_is_rejected() -> None:
    hand = two_link_hand()
    with pytest.raises(GraspSimulationError, match="overlaps"):
        simulate_grasp(hand, gallery_object(SQUARE), Pose(0.0, 0.01, 0.0))
    with pytest.raises(GraspSimulationError, match="finger"):
        simulate_grasp(hand, gallery_object(SQUARE), Pose(-0.06, 0.05, 0.0))


def test_contacts_lie_on_the_bodies() -> None:
    hand = two_link_hand()
    obj = gallery_object(PENTAGON)
    g = simulate_grasp(hand, obj, Pose(0.003, 0.04, 0.3))
    assert len(g.contacts) >= 3
    kinds = {c.kind for c in g.contacts}
    assert kinds <= {"vertex_on_link", "vertex_on_palm", "link_point_on_edge", "palm_point_on_edge"}
    assert any(any(row) for row in g.link_contacts)
