"""Each verification rule accepts the true pose and rejects what it must."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from graspose.core.geometry.overlap import any_overlap
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import GraspReading, Pose
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses
from graspose.wire_json import hand_from_dict
from support.core_gallery import PENTAGON, TWO_LINK_HAND, gallery_object, two_link_hand

HAND = two_link_hand()
OBJ = gallery_object(PENTAGON)
TRUE = Pose(0.003, 0.04, 0.3)
GRASP = simulate_grasp(HAND, OBJ, TRUE)
READING = GraspReading(GRASP.joint_angles, GRASP.torque_flags)


def _verify(pose: Pose, reading: GraspReading = READING, noise: float = 0.0) -> bool:
    ctx = make_context(HAND, reading, tolerances_for(HAND, noise))
    return bool(verify_poses(ctx, OBJ.vertex_array, pose.as_array()[None])[0])


def test_true_pose_passes() -> None:
    assert _verify(TRUE)


def _overlaps(pose: Pose) -> bool:
    ctx = make_context(HAND, READING, tolerances_for(HAND, 0.0))
    polygons = world_from_object(OBJ.vertex_array, pose.as_array()[None])
    return bool(any_overlap(polygons, ctx.final_corners, 1e-9)[0])


def test_overlap_is_rejected() -> None:
    pushed = Pose(TRUE.x + 0.002, TRUE.y, TRUE.theta)  # into the right finger
    assert _overlaps(pushed)
    assert not _verify(pushed)


def test_unblocked_joint_is_rejected() -> None:
    # lowered a little: nothing overlaps, but the joints flagged true would keep turning
    lowered = Pose(TRUE.x, TRUE.y - 0.001, TRUE.theta)
    assert not _overlaps(lowered)
    assert not _verify(lowered)


def test_flag_false_away_from_the_upper_limit_is_rejected() -> None:
    flags = [list(r) for r in READING.torque_flags]
    flags[0][1] = False
    reading = dataclasses.replace(READING, torque_flags=tuple(tuple(r) for r in flags))
    assert not _verify(TRUE, reading)


def test_unknown_flags_accept_the_truth() -> None:
    flags = tuple(tuple(None for _ in r) for r in READING.torque_flags)
    assert _verify(TRUE, dataclasses.replace(READING, torque_flags=flags))


def test_early_block_is_rejected() -> None:
    # a reading with every joint at its upper limit (nothing blocked the fingers): an object
    # where the closing fingers swept through is impossible, one beyond their reach is fine
    sq = gallery_object(
        {
            "id": "s",
            "vertices": [[-0.004, -0.004], [0.004, -0.004], [0.004, 0.004], [-0.004, 0.004]],
        }
    )
    grasp = simulate_grasp(HAND, sq, Pose(0.0, 0.5, 0.0))
    reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
    ctx = make_context(HAND, reading, tolerances_for(HAND, 0.0))
    far = np.array([[0.0, 0.3, 0.0]])
    swept = np.array([[-0.06, 0.08, 0.0]])  # clear of the final hand, inside the swept area
    polygons = world_from_object(sq.vertex_array, swept)
    assert not any_overlap(polygons, ctx.final_corners, 1e-9)[0]
    assert verify_poses(ctx, sq.vertex_array, far)[0]
    assert not verify_poses(ctx, sq.vertex_array, swept)[0]


def test_contact_flags_must_agree() -> None:
    good = dataclasses.replace(
        READING, link_contacts=GRASP.link_contacts, palm_contact=GRASP.palm_contact
    )
    assert _verify(TRUE, good)
    wrong = [list(r) for r in GRASP.link_contacts]
    wrong[0][0] = not wrong[0][0]
    bad = dataclasses.replace(READING, link_contacts=tuple(tuple(r) for r in wrong))
    assert not _verify(TRUE, bad)
    palm_wrong = dataclasses.replace(READING, palm_contact=not GRASP.palm_contact)
    assert not _verify(TRUE, palm_wrong)


def test_noise_tolerance_accepts_a_slightly_perturbed_pose() -> None:
    nudged = Pose(TRUE.x + 2e-4, TRUE.y + 2e-4, TRUE.theta + 2e-3)
    assert not _verify(nudged)
    assert _verify(nudged, noise=0.003)


def test_a_noise_that_erodes_a_thin_link_away_still_builds_the_joint_table() -> None:
    # Sweeps use each body inset by the distance tolerance; at a large declared noise a thin
    # distal link's inset vanishes while the proximal link's survives, so the joint rows mix
    # live and dead bodies. That once broke the table's padding (a ValueError on reshape).
    data = copy.deepcopy(TWO_LINK_HAND)
    for finger in data["fingers"]:
        finger["links"][1]["width"] = 0.002
    hand = hand_from_dict(data)
    grasp = simulate_grasp(hand, OBJ, TRUE)
    reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
    tol = tolerances_for(hand, 0.01)
    assert 0.001 < tol.distance < 0.005  # kills the 2 mm link's inset, not the 10 mm one's
    ctx = make_context(hand, reading, tol)
    assert verify_poses(ctx, OBJ.vertex_array, TRUE.as_array()[None])[0]
