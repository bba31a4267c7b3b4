"""Contact sensing on a grasp that leaves a family of poses (search.add_sensed_families).

A two-contact grasp's family is found at its ends, where a third contact closes the curve.
The reading's link and palm flags say that third body is not touched: they rule out the ends
but not the poses between.  Of 185 such grasps of the example hands (the independent
reference simulator, ``python bench/sensing_families.py``), an answer held the truth in 33
once their sensing was sent, and 76 answered nothing; with add_sensed_families 182 do, as many as
without the flags.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import solve
from graspose.wire_json import parse_pose_request, result_to_dict
from support import refsim
from support.neighbours import family_holds, stands_for

ROOT = Path(__file__).resolve().parents[2]


def _two_contact_grasps(hand_name: str, object_name: str, n: int, seed: int) -> list[Any]:
    hand = json.loads((ROOT / "examples" / "hands" / f"{hand_name}.json").read_text())
    obj = json.loads((ROOT / "examples" / "objects" / f"{object_name}.json").read_text())
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        found = refsim.two_contact_grasp(rng, hand, obj)
        if found is not None:
            out.append((hand, obj, *found))
    return out


def _body(hand: Any, obj: Any, grasp: Any, sensed: bool, mode: str = "exact") -> dict[str, Any]:
    body = {
        "hand": hand,
        "objects": [obj],
        "joint_angles": grasp.joint_angles,
        "torque_flags": grasp.torque_flags,
        "options": {"mode": mode, "family_samples": 100},
    }
    if sensed:
        body["link_contacts"] = grasp.link_contacts
        body["palm_contact"] = grasp.palm_contact
    return body


def _holds_truth(answer: dict[str, Any], obj: dict[str, Any], pose: Any) -> bool:
    """Some candidate, one of its family's ends (within 1e-5 m) or a pose inside its family
    (``support.neighbours.family_holds``) puts the part on the truth's points."""
    return any(
        stands_for(obj, c, pose, 1e-5) or family_holds(obj, c, pose) for c in answer["candidates"]
    )


@pytest.mark.parametrize("object_name", ["square", "notched"])
def test_a_sensed_two_contact_grasp_keeps_its_family(object_name: str) -> None:
    held = {False: 0, True: 0}
    cases = _two_contact_grasps("thumb_finger", object_name, 8, seed=11)
    for hand, obj, pose, grasp in cases:
        answers = {}
        for sensed in (False, True):
            req = parse_pose_request(_body(hand, obj, grasp, sensed))
            answers[sensed] = result_to_dict(solve(req.hand, req.objects, req.reading, req.options))
        answer = answers[True]
        assert answer["candidates"], "a sensed family grasp answered nothing"
        assert answer["determinate"] is False
        assert all(c["family"] is not None for c in answer["candidates"])
        # the flags can only tell the truth's family apart from others, never lose it
        truth_held = {k: _holds_truth(a, obj, pose) for k, a in answers.items()}
        assert truth_held[True] or not truth_held[False]
        for k in held:
            held[k] += truth_held[k]
    # the truth of a two-contact grasp is inside its family, and held (the planar solver
    # misses it in 2 of these 16 grasps with or without the flags)
    assert held[True] == held[False] >= len(cases) - 2


def test_a_memory_hit_of_a_sensed_family_grasp_answers_as_the_solve() -> None:
    for hand, obj, _pose, grasp in _two_contact_grasps("thumb_finger", "pentagon", 4, seed=5):
        req = parse_pose_request(_body(hand, obj, grasp, sensed=True, mode="memory"))
        fresh = solve(req.hand, req.objects, req.reading, req.options)
        assert fresh.basis is not None and fresh.candidates
        hit = resolve(req.hand, req.objects, req.reading, req.options, fresh.basis.triples())
        got = [(c.object_id, c.pose, c.score) for c in hit.candidates]
        want = [(c.object_id, c.pose, c.score) for c in fresh.candidates]
        assert got == want
