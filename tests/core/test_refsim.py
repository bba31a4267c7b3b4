"""Sanity of the independent reference simulator (tests/support/refsim.py) itself.

The reference simulator is the evidence the solver's tests check it against, so these tests
check the simulator, not the solver: analytic stops on a rectangle, no overlap at the end,
true flags backed by a touch, false flags at the limit, re-simulation as a consistency test,
the random determinate grasps, and agreement with graspose's own simulator.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from support import refsim

L1, L2, W = 0.03, 0.02, 0.008
#: A flat box resting on the palm: x in [-0.015, 0.015], y in [0, 0.01].
BOX = {"id": "box", "vertices": [[-0.015, 0.0], [0.015, 0.0], [0.015, 0.01], [-0.015, 0.01]]}


def _finger(x: float, flex: int, distal_hi: float = 1.6, l2: float = L2) -> dict[str, Any]:
    return {
        "name": "left" if flex < 0 else "right",
        "base": [x, 0.0],
        "base_angle": math.pi / 2,
        "flex": flex,
        "links": [{"length": L1, "width": W}, {"length": l2, "width": W}],
        "joint_limits": [[0.0, 1.6], [0.0, distal_hi]],
    }


def _hand(right_distal_hi: float = 1.6, l2: float = L2) -> dict[str, Any]:
    return {
        "palm": {"start": [-0.05, 0.0], "end": [0.05, 0.0], "width": 0.01},
        "fingers": [_finger(-0.03, -1, l2=l2), _finger(0.03, 1, right_distal_hi, l2=l2)],
    }


@pytest.fixture(scope="module")
def cases() -> refsim.RefCaseList:
    return refsim.random_grasps(np.random.default_rng(20260101), 40)


def test_box_on_palm_matches_the_analytic_stops() -> None:
    # proximal link meets the box's upper corner (0.015, 0.01) from the base 0.03 away:
    # q0 = atan2(0.015, 0.01); then the distal tip comes down onto the top edge y = 0.01
    g = refsim.simulate(_hand(), BOX, (0.0, 0.0, 0.0))
    q0 = math.atan2(0.015, 0.01)
    q1 = math.acos((0.01 - L1 * math.cos(q0)) / L2) - q0
    for f in range(2):
        assert g.torque_flags[f] == [True, True]
        assert g.joint_angles[f][0] == pytest.approx(q0, abs=1e-9)
        assert g.joint_angles[f][1] == pytest.approx(q1, abs=1e-9)
        assert g.blockers[f] == [[(f, 0)], [(f, 1)]]
    assert g.palm_contact
    assert g.link_contacts == [[True, True], [True, True]]
    kinds = {(c.body, c.kind, c.body_feature, c.vertex, c.edge) for c in g.contacts}
    assert ("palm", "VE", 0, 0, None) in kinds and ("palm", "VE", 0, 1, None) in kinds
    assert ((0, 0), "VE", 0, 3, None) in kinds and ((1, 0), "VE", 0, 2, None) in kinds
    # the fingertips' inner corners on the top edge (vertex 2 -> 3)
    assert ((0, 1), "EV", 1, None, 2) in kinds and ((1, 1), "EV", 1, None, 2) in kinds
    assert refsim.contact_rank(_hand(), BOX, (0.0, 0.0, 0.0), g.joint_angles) == 3


def test_false_flag_sits_at_the_upper_limit() -> None:
    hand = _hand(right_distal_hi=0.5)
    g = refsim.simulate(hand, BOX, (0.0, 0.0, 0.0))
    assert g.torque_flags == [[True, True], [True, False]]
    assert g.joint_angles[1][1] == 0.5
    assert g.blockers[1][1] == []
    assert g.stop_margins[1][1] > 1e-3  # the tip is far above the box at its limit
    assert g.link_contacts[1] == [True, False]


def test_a_joint_pressed_at_its_start_stops_there() -> None:
    # a tall square: the straight finger's distal link meets the upper corner first, so the
    # distal joint already presses on it and is blocked at once
    square = {"id": "sq", "vertices": [[-0.01, 0.01], [0.01, 0.01], [0.01, 0.03], [-0.01, 0.03]]}
    g = refsim.simulate(_hand(), square, (0.0, 0.0, 0.0))
    q0 = math.atan2(0.02, 0.03)
    for f in range(2):
        assert g.torque_flags[f] == [True, True]
        assert g.joint_angles[f][0] == pytest.approx(q0, abs=1e-9)
        assert 0.0 <= g.joint_angles[f][1] < 1e-8
        assert g.blockers[f] == [[(f, 1)], [(f, 1)]]


def test_open_hand_overlap_is_rejected() -> None:
    with pytest.raises(refsim.RefSimError, match="already overlaps"):
        refsim.simulate(_hand(), BOX, (-0.02, 0.0, 0.0))
    with pytest.raises(refsim.RefSimError, match="already overlaps"):
        refsim.simulate(_hand(), BOX, (0.0, -0.001, 0.0))  # sunk into the palm
    assert not refsim.consistent(_hand(), BOX, (-0.02, 0.0, 0.0), [[0, 0], [0, 0]], [[1, 1]] * 2)


def test_final_configuration_has_no_overlap(cases: refsim.RefCaseList) -> None:
    for case in cases:
        depth = refsim.max_penetration(case.hand, case.obj, case.pose, case.grasp.joint_angles)
        assert depth <= 1e-9, (case.obj["id"], depth)


def test_true_flags_touch_and_false_flags_sit_at_the_limit(cases: refsim.RefCaseList) -> None:
    for case in cases:
        g = case.grasp
        for f, finger in enumerate(case.hand["fingers"]):
            lows = [lo for lo, _ in finger["joint_limits"]]
            for j, flag in enumerate(g.torque_flags[f]):
                hi = finger["joint_limits"][j][1]
                if not flag:
                    assert g.joint_angles[f][j] == hi
                    continue
                assert g.blockers[f][j], (case.obj["id"], f, j)
                # the stop state (distal joints at their lower limits): 1e-6 rad further in
                # drives a body into the object, 1e-9 rad back it is clear
                state = [list(q) for q in g.joint_angles]
                state[f] = g.joint_angles[f][: j + 1] + lows[j + 1 :]
                pushed = [list(q) for q in state]
                pushed[f][j] += 1e-6
                assert refsim.max_penetration(case.hand, case.obj, case.pose, pushed) > 0.0
                back = [list(q) for q in state]
                back[f][j] -= 1e-9
                assert refsim.max_penetration(case.hand, case.obj, case.pose, back) == 0.0


def test_consistent_accepts_the_truth_and_rejects_a_1mm_shift(
    cases: refsim.RefCaseList,
) -> None:
    for case in cases[:12]:
        g = case.grasp
        assert refsim.consistent(case.hand, case.obj, case.pose, g.joint_angles, g.torque_flags)
        x, y, th = case.pose
        for shifted in ((x + 1e-3, y, th), (x - 1e-3, y, th), (x, y + 1e-3, th)):
            assert not refsim.consistent(
                case.hand, case.obj, shifted, g.joint_angles, g.torque_flags
            ), (case.obj["id"], shifted)
        unknown = [[None] * len(fl) for fl in g.torque_flags]
        assert refsim.consistent(case.hand, case.obj, case.pose, g.joint_angles, unknown)


def test_random_grasps_are_determinate_and_mixed(cases: refsim.RefCaseList) -> None:
    assert len(cases) == 40
    assert sum(c.resting for c in cases) == 20
    for c in cases:
        assert c.rank == 3
        assert refsim.contact_rank(c.hand, c.obj, c.pose, c.grasp.joint_angles) == 3
        assert c.grasp.palm_contact == c.resting
        assert c.request["joint_angles"] == c.grasp.joint_angles
        assert c.request["torque_flags"] == c.grasp.torque_flags
        assert c.request["objects"][0]["id"] == c.obj["id"]
        assert c.request["options"] == {"joint_noise": 0.0}
        if c.resting:  # exactly on the palm face
            lowest = min(p[1] for p in refsim._world_vertices(c.obj, c.pose))
            assert abs(lowest) < 1e-12
    assert any("EV" in c.grasp.kinds for c in cases)
    assert any(c.grasp.kinds == {"VE"} for c in cases)
    assert {c.shape for c in cases} >= {"convex", "L", "notched", "star"}
    assert {len(c.hand["fingers"]) for c in cases} == {2, 3}
    assert cases.tries == len(cases) + sum(cases.rejected.values())


def test_random_grasps_kind_filters() -> None:
    ve = refsim.random_grasps(np.random.default_rng(3), 8, ve_only=True)
    assert all(k.kind == "VE" and k.body_feature == 0 for c in ve for k in c.grasp.contacts)
    ev = refsim.random_grasps(np.random.default_rng(4), 6, require_ev=True)
    assert all("EV" in c.grasp.kinds for c in ev)
    assert ev.rejected.get("no EV contact", 0) > 0
    with pytest.raises(ValueError):
        refsim.random_grasps(np.random.default_rng(5), 1, ve_only=True, require_ev=True)


def test_refsim_shares_no_code_with_graspose() -> None:
    tree = ast.parse(Path(refsim.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""]
        else:
            continue
        assert not any(n.split(".")[0] == "graspose" for n in names), names


def test_agrees_with_graspose_simulator() -> None:
    from graspose.core.model import Pose
    from graspose.core.simulation.grasp import simulate_grasp
    from graspose.wire_json import hand_from_dict, object_from_dict

    cases = refsim.random_grasps(np.random.default_rng(77), 50)
    worst = 0.0
    for c in cases:
        g = simulate_grasp(hand_from_dict(c.hand), object_from_dict(c.obj), Pose(*c.pose))
        assert [list(f) for f in g.torque_flags] == c.grasp.torque_flags
        assert [list(f) for f in g.link_contacts] == c.grasp.link_contacts
        assert g.palm_contact == c.grasp.palm_contact
        for qa, qb in zip(g.joint_angles, c.grasp.joint_angles, strict=True):
            worst = max(worst, *(abs(a - b) for a, b in zip(qa, qb, strict=True)))
    # the reference stops on the free side of a 1e-11 rad bracket, ~1e-12 m short of the
    # touch; a contact close to the next joint amplifies that gap (seen: 2e-9 rad)
    assert worst < 1e-8, worst
