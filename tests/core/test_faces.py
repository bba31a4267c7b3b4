"""A slice more symmetric than its part: each 3-D placement among its images is a candidate,
and each candidate's contacts name the slice vertices at its own pose (core/solver/faces.py)."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest

from graspose.core.geometry.planar import world_from_object
from graspose.core.model import PoseRequest, SolveResult
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.solver.faces import planar_part_of
from graspose.core.solver.search import solve
from graspose.wire_json import grasp_to_dict, parse_pose_request, parse_simulate_request

ROOT = Path(__file__).resolve().parents[2]
HAND = json.loads((ROOT / "examples" / "hands" / "thumb_finger.json").read_text())
WEDGE = {
    "id": "wedge",
    "mesh": {
        "format": "stl",
        "data": base64.b64encode((ROOT / "examples/meshes/wedge.stl").read_bytes()).decode(),
    },
}


def _answer(face: int, pose: dict[str, float]) -> tuple[PoseRequest, SolveResult]:
    sim = parse_simulate_request({"hand": HAND, "object": WEDGE, "pose": pose, "face": face})
    g = grasp_to_dict(simulate_grasp(sim.hand, sim.obj, sim.pose))
    req = parse_pose_request(
        {
            "hand": HAND,
            "objects": [WEDGE],
            "joint_angles": g["joint_angles"],
            "torque_flags": g["torque_flags"],
            "options": {"mode": "exact"},
        }
    )
    return req, solve(req.hand, req.objects, req.reading, req.options)


def test_a_rectangle_slice_of_a_wedge_answers_both_turns_with_their_own_contacts() -> None:
    # on its slanted face the wedge is cut in a rectangle: a half turn maps the slice, not
    # the wedge, onto itself, so both placements are candidates, each with half the mass
    req, result = _answer(0, {"x": 0.0, "y": 0.04, "theta": 0.4})
    on_face = [c for c in result.candidates if c.face == 0]
    assert len(on_face) >= 2
    pairs = [
        (a, b)
        for i, a in enumerate(on_face)
        for b in on_face[i + 1 :]
        if a.score == b.score and a.pose3d != b.pose3d
    ]
    assert pairs
    a, b = pairs[0]
    slice_a, slice_b = planar_part_of(a, req.objects), planar_part_of(b, req.objects)
    assert slice_a is slice_b and slice_a is not None
    verts = slice_a.vertex_array
    world_a = world_from_object(verts, a.pose.as_array())
    world_b = world_from_object(verts, b.pose.as_array())
    # the two poses put the slice on the same points ...
    assert np.max(np.min(np.linalg.norm(world_a[:, None] - world_b[None], axis=-1), axis=1)) < 1e-9
    # ... and each contact's vertex is at the same place under its own candidate's pose
    touched_a = [k for k in a.contacts if k.vertex is not None]
    touched_b = [k for k in b.contacts if k.vertex is not None]
    assert touched_a and len(touched_a) == len(touched_b)
    for ka, kb in zip(touched_a, touched_b, strict=True):
        assert (ka.kind, ka.finger, ka.link) == (kb.kind, kb.finger, kb.link)
        assert np.allclose(world_a[ka.vertex], world_b[kb.vertex], atol=1e-9)


def test_the_advice_counts_the_parts_candidates_not_the_slices() -> None:
    # the advice is worked out after the images are split, so its expected count of
    # candidates left is the count over the outcomes' candidates of the answer itself
    _req, result = _answer(0, {"x": 0.0, "y": 0.04, "theta": 0.4})
    assert len(result.candidates) > 1 and result.disambiguation
    for advice in result.disambiguation:
        named = {i for _, _, members in advice.outcomes for i in members}
        assert named <= set(range(len(result.candidates)))
        expected = sum(p * len(members) for _, p, members in advice.outcomes)
        assert advice.expected_candidates == pytest.approx(expected, abs=1e-4), advice
    assert all(c.object_id == "wedge" for c in result.candidates)
