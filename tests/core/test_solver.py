"""The pose solver on a gallery of canonical grasps, its options and the memory re-solve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspose.core.model import GraspReading, ObjectModel, Pose, SolveOptions
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.simulation.scenarios import pose_equivalent, random_scenario
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import solve
from support.core_gallery import NOTCHED, PENTAGON, SQUARE, TRIANGLE, gallery_object, two_link_hand

HAND = two_link_hand()


def _solve(obj: ObjectModel, pose: Pose, **options: object) -> tuple[object, list[object]]:
    grasp = simulate_grasp(HAND, obj, pose)
    reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
    result = solve(HAND, [obj], reading, SolveOptions(**options))  # type: ignore[arg-type]
    return grasp, result  # type: ignore[return-value]


def _found(obj: ObjectModel, pose: Pose, candidates: list) -> int:  # type: ignore[type-arg]
    return sum(pose_equivalent(obj, c.pose, pose, 1e-6) for c in candidates)


GALLERY = [
    pytest.param(SQUARE, Pose(0.004, 0.035, 0.6), id="square-tilted"),
    pytest.param(TRIANGLE, Pose(0.004, 0.04, 1.0), id="triangle-on-two-links"),
    pytest.param(PENTAGON, Pose(0.003, 0.04, 0.3), id="pentagon"),
    pytest.param(NOTCHED, Pose(0.004, 0.04, 0.6), id="notched-nonconvex"),
]


@pytest.mark.parametrize(("data", "pose"), GALLERY)
def test_gallery_true_pose_is_found_once(data: dict, pose: Pose) -> None:  # type: ignore[type-arg]
    obj = gallery_object(data)
    _grasp, result = _solve(obj, pose)
    assert result.complete
    assert _found(obj, pose, result.candidates) == 1


def test_square_symmetric_poses_collapse_to_one_candidate() -> None:
    obj = gallery_object(SQUARE)
    pose = Pose(0.004, 0.035, 0.6)
    _grasp, result = _solve(obj, pose)
    # the four symmetric placements of the truth are one candidate
    symmetric = [Pose(pose.x, pose.y, pose.theta + k * math.pi / 2) for k in range(4)]
    for sym in symmetric:
        assert _found(obj, sym, result.candidates) == 1
    for i, a in enumerate(result.candidates):
        for b in result.candidates[i + 1 :]:
            assert not pose_equivalent(obj, a.pose, b.pose, 1e-6)


def test_edge_flush_on_the_palm() -> None:
    obj = gallery_object(SQUARE)
    pose = Pose(0.0, 0.02, 0.0)  # bottom edge lies on the palm face
    grasp, result = _solve(obj, pose)
    on_palm = [c for c in grasp.contacts if c.kind == "vertex_on_palm"]
    assert len(on_palm) == 2
    assert _found(obj, pose, result.candidates) == 1
    best = next(c for c in result.candidates if pose_equivalent(obj, c.pose, pose, 1e-6))
    assert sum(c.kind == "vertex_on_palm" for c in best.contacts) == 2


def test_fingertip_corner_on_an_object_edge() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        sc = random_scenario(rng, 2, 2, 5)
        tip = [
            c
            for c in sc.grasp.contacts
            if c.kind == "link_point_on_edge" and c.end == "distal" and c.link == 1
        ]
        if tip and sc.determinate:
            break
    else:
        pytest.fail("no fingertip-corner grasp drawn")
    reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
    result = solve(sc.hand, [sc.obj], reading, SolveOptions())
    match = [c for c in result.candidates if pose_equivalent(sc.obj, c.pose, sc.pose, 1e-6)]
    assert len(match) == 1
    assert any(c.kind == "link_point_on_edge" and c.end == "distal" for c in match[0].contacts)


def test_small_set_recognition_names_the_right_object() -> None:
    objs = [gallery_object(d) for d in (SQUARE, TRIANGLE, PENTAGON)]
    pose = Pose(0.003, 0.04, 0.3)
    grasp = simulate_grasp(HAND, objs[2], pose)
    reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
    result = solve(HAND, objs, reading, SolveOptions())
    hits = [c for c in result.candidates if c.object_id == "pentagon"]
    assert _found(objs[2], pose, hits) == 1
    assert {c.object_id for c in result.candidates} <= {"square", "triangle", "pentagon"}
    assert result.candidates == sorted(result.candidates, key=lambda c: -c.score)


def test_stats_report_the_tree() -> None:
    _grasp, result = _solve(gallery_object(PENTAGON), Pose(0.003, 0.04, 0.3))
    st = result.stats
    assert st.expanded_nodes > 0 and st.full_tree_paths > st.expanded_nodes
    assert st.generated_poses >= st.verified_poses >= 1
    assert st.solve_ms > 0


def test_node_budget_ends_the_search_incomplete() -> None:
    _grasp, result = _solve(gallery_object(PENTAGON), Pose(0.003, 0.04, 0.3), max_nodes=5)
    assert result.complete is False


def test_deadline_ends_the_search_incomplete() -> None:
    rng = np.random.default_rng(3)
    sc = random_scenario(rng, 2, 4, 9)
    reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
    result = solve(sc.hand, [sc.obj], reading, SolveOptions(deadline_ms=1.0, faces="all"))
    assert result.complete is False
    assert result.stats.solve_ms < 1000


def test_max_candidates_caps_the_answer() -> None:
    obj = gallery_object(PENTAGON)
    grasp = simulate_grasp(HAND, obj, Pose(0.003, 0.04, 0.3))
    # unknown flags: many more poses are consistent
    flags = tuple(tuple(None for _ in r) for r in grasp.torque_flags)
    reading = GraspReading(grasp.joint_angles, flags)
    many = solve(HAND, [obj], reading, SolveOptions())
    capped = solve(HAND, [obj], reading, SolveOptions(max_candidates=1))
    assert len(many.candidates) > 1
    assert len(capped.candidates) == 1
    assert capped.candidates[0].pose == many.candidates[0].pose


@pytest.mark.parametrize("faces", ["inner", "all", "auto"])
def test_every_face_mode_finds_the_truth(faces: str) -> None:
    obj = gallery_object(PENTAGON)
    pose = Pose(0.003, 0.04, 0.3)
    _grasp, result = _solve(obj, pose, faces=faces)
    assert _found(obj, pose, result.candidates) == 1


def test_resolve_recomputes_stored_triples_exactly_for_new_angles() -> None:
    obj = gallery_object(PENTAGON)
    pose = Pose(0.003, 0.04, 0.3)
    grasp = simulate_grasp(HAND, obj, pose)
    first = solve(HAND, [obj], GraspReading(grasp.joint_angles, grasp.torque_flags), SolveOptions())
    entries = [(c.object_id, c.triple) for c in first.candidates if c.triple is not None]
    # a slightly different placement with the same contacts: the stored triples still apply
    moved = Pose(pose.x + 0.0004, pose.y + 0.0003, pose.theta + 0.004)
    grasp2 = simulate_grasp(HAND, obj, moved)
    reading2 = GraspReading(grasp2.joint_angles, grasp2.torque_flags)
    hit = resolve(HAND, [obj], reading2, SolveOptions(), entries)
    assert hit.source == "memory"
    assert _found(obj, moved, hit.candidates) == 1
    fresh = solve(HAND, [obj], reading2, SolveOptions())
    truth = next(c for c in fresh.candidates if pose_equivalent(obj, c.pose, moved, 1e-6))
    again = next(c for c in hit.candidates if pose_equivalent(obj, c.pose, moved, 1e-6))
    assert (
        abs(truth.pose.x - again.pose.x) < 1e-12
        and abs(truth.pose.theta - again.pose.theta) < 1e-12
    )


def test_resolve_skips_entries_that_do_not_fit() -> None:
    obj = gallery_object(PENTAGON)
    grasp = simulate_grasp(HAND, obj, Pose(0.003, 0.04, 0.3))
    first = solve(HAND, [obj], GraspReading(grasp.joint_angles, grasp.torque_flags), SolveOptions())
    entries = [("other-object", c.triple) for c in first.candidates if c.triple is not None]
    result = resolve(
        HAND, [obj], GraspReading(grasp.joint_angles, grasp.torque_flags), SolveOptions(), entries
    )
    assert result.candidates == []


def _many_gon(n: int, radius: float) -> ObjectModel:
    step = 2 * math.pi / n
    vertices = [[radius * math.cos(i * step), radius * math.sin(i * step)] for i in range(n)]
    return gallery_object({"id": f"gon{n}", "vertices": vertices})


def test_an_oversized_object_is_skipped_not_the_others() -> None:
    """An object whose hypotheses pass MAX_PAIRWISE_HYPOTHESES is cut (complete: false) while the
    grasped part beside it is still found: the big table never costs the small answer."""
    from graspose.core.solver import search as solver_module

    obj = gallery_object(PENTAGON)
    pose = Pose(0.0, 0.045, 0.2)
    grasp = simulate_grasp(HAND, obj, pose)
    reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
    big = _many_gon(64, 0.03)
    options = SolveOptions(faces="all")
    alone = solve(HAND, [big], reading, options)
    assert alone.stats.hypotheses > 0
    limit = solver_module.MAX_PAIRWISE_HYPOTHESES
    try:
        solver_module.MAX_PAIRWISE_HYPOTHESES = alone.stats.hypotheses - 1
        both = solve(HAND, [big, obj], reading, options)
    finally:
        solver_module.MAX_PAIRWISE_HYPOTHESES = limit
    assert both.complete is False
    assert any(c.object_id == obj.id and pose_equivalent(obj, c.pose, pose, 1e-6)
               for c in both.candidates)  # fmt: skip
    assert all(c.object_id == obj.id for c in both.candidates)


def test_building_hypotheses_counts_against_the_deadline() -> None:
    """Many large objects with a 1 ms deadline: the search stops between objects."""
    obj = gallery_object(PENTAGON)
    grasp = simulate_grasp(HAND, obj, Pose(0.0, 0.045, 0.2))
    reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
    objects = [_many_gon(64, 0.02 + 0.001 * i) for i in range(16)]
    full = solve(HAND, objects[:1], reading, SolveOptions(faces="all"))
    cut = solve(HAND, objects, reading, SolveOptions(faces="all", deadline_ms=1.0))
    assert cut.complete is False
    # Fewer tables were built than a full preparation of 16 objects would build.
    assert cut.stats.hypotheses < 16 * full.stats.hypotheses


def test_tree_size_saturates_instead_of_overflowing() -> None:
    from graspose.core.solver.search import full_tree_paths

    assert full_tree_paths(2, 3, 0, 3) == 27.0
    assert full_tree_paths(260, 64, 130, 64) == 1e300
