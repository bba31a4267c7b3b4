"""The precomputed object-space memory: build, its stored form and resume, lookup, answers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from graspose.core.errors import InvalidInputError
from graspose.core.memory.answer import precomputed_answer
from graspose.core.memory.grid import PoseGrid, bucket_key, workspace_grid
from graspose.core.memory.precomputed import ObjectSpaceMemory, build_object_space_memory
from graspose.core.model import GraspReading, Hand, ObjectModel, SolveOptions
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.search import solve
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses
from graspose.wire_json import hand_from_dict, object_from_dict
from memory_store.object_space_file import (
    CheckpointFile,
    entry_to_row,
    read_memory_file,
    write_memory_file,
)

ROOT = Path(__file__).resolve().parents[2]


def _hand() -> Hand:
    return hand_from_dict(
        json.loads((ROOT / "examples/hands/two_finger_two_link.json").read_text())
    )


def _obj() -> ObjectModel:
    return object_from_dict(json.loads((ROOT / "examples/objects/pentagon.json").read_text()))


def _grid(hand: Hand) -> PoseGrid:
    return workspace_grid(hand, 0.01, math.pi / 6)


@pytest.fixture(scope="module")
def memory() -> ObjectSpaceMemory:
    hand = _hand()
    return build_object_space_memory(hand, [_obj()], _grid(hand), chunk_size=128)


def test_grid_axes_cover_bounds_without_repeating_a_full_turn() -> None:
    grid = PoseGrid((0.0, 0.02), (0.0, 0.01), (-math.pi, math.pi), 0.01, math.pi / 2)
    xs, ys, ts = grid.axes()
    assert xs.tolist() == pytest.approx([0.0, 0.01, 0.02])
    assert ys.tolist() == pytest.approx([0.0, 0.01])
    assert ts.size == 4 and ts[-1] < math.pi - 1e-9
    assert grid.poses().shape == (24, 3) == (len(grid), 3)
    with pytest.raises(InvalidInputError):
        PoseGrid((0.0, 1.0), (0.0, 1.0), (0.0, 1.0), 0.0, 0.1)


def test_memory_answers_its_own_grid_poses_exactly(memory: ObjectSpaceMemory) -> None:
    hand, obj = memory.hand, memory.objects[0]
    assert len(memory.entries) > 200
    with_triple = [e for e in memory.entries if e.triple is not None]
    loose = [e for e in memory.entries if e.triple is None]
    assert with_triple and loose
    eps = 1e-7
    for e in with_triple[::4] + loose[::25]:
        result = precomputed_answer(memory, hand, [obj], e.reading(), SolveOptions())
        assert result.source == "precomputed"
        assert any(pose_equivalent(obj, c.pose, e.pose, eps) for c in result.candidates), e
        # every candidate verifies against the query's hand shape
        ctx = make_context(hand, e.reading(), tolerances_for(hand, 0.0))
        poses = np.array([c.pose.as_array() for c in result.candidates])
        assert verify_poses(ctx, obj.vertex_array, poses).all()


def test_lookup_orders_by_distance_and_respects_flags(memory: ObjectSpaceMemory) -> None:
    e = memory.entries[10]
    level, found = memory.lookup(e.reading())
    assert level == 0 and found[0].q.tolist() == e.q.tolist()
    flipped = tuple(tuple(not f for f in row) for row in e.torque_flags)
    _, none = memory.lookup(GraspReading(e.joint_angles, flipped))
    assert all(x.flags == tuple(f for r in flipped for f in r) for x in none)
    nulls = tuple(tuple(None for _ in row) for row in e.torque_flags)
    _, any_flags = memory.lookup(GraspReading(e.joint_angles, nulls))
    assert any(x.index == e.index for x in any_flags)
    assert bucket_key(((0.0011, -0.0011),), ((True, False),), 0.001) == ((1, -2), (True, False))


def test_save_load_round_trip_and_resume(tmp_path: Path, memory: ObjectSpaceMemory) -> None:
    path = tmp_path / "m.jsonl"
    size = write_memory_file(memory, path)
    assert size == path.stat().st_size > 0
    header = json.loads(path.read_text().splitlines()[0])
    assert header["schema"] == "graspose.object-space-memory" and header["v"] == 1
    assert "support" in header and header["support"] is None
    back = read_memory_file(path)
    assert back.entries == memory.entries
    assert [entry_to_row(e) for e in back.entries] == [entry_to_row(e) for e in memory.entries]

    # an interrupted build: keep 3 chunks and a torn line, then resume
    lines = path.read_text().splitlines(keepends=True)
    partial = tmp_path / "partial.jsonl"
    partial.write_text("".join(lines[:4]) + lines[4][: len(lines[4]) // 2])
    seen: list[int] = []
    hand = memory.hand
    with CheckpointFile(partial) as checkpoint:
        resumed = build_object_space_memory(
            hand,
            list(memory.objects),
            memory.grid,
            chunk_size=memory.chunk_size,
            progress=lambda done, total: seen.append(done),
            checkpoint=checkpoint,
        )
    assert seen[0] == 3 and seen[-1] == memory.n_chunks
    assert sorted(e.index for e in resumed.entries) == sorted(e.index for e in memory.entries)
    assert len(read_memory_file(partial).entries) == len(memory.entries)

    with pytest.raises(InvalidInputError, match="another hand"):
        build_object_space_memory(
            hand,
            list(memory.objects),
            memory.grid,
            scales=(0.5,),
            checkpoint=CheckpointFile(partial),
        )


def test_parallel_build_matches_serial(memory: ObjectSpaceMemory) -> None:
    hand = memory.hand
    grid = PoseGrid((-0.01, 0.01), (0.03, 0.05), (-math.pi, math.pi), 0.01, math.pi / 3)
    serial = build_object_space_memory(hand, list(memory.objects), grid, chunk_size=16)
    parallel = build_object_space_memory(hand, list(memory.objects), grid, chunk_size=16, workers=2)
    # the same entries in the same (grid) order, whatever order the chunks finished in
    assert serial.entries == parallel.entries
    assert [e.index for e in serial.entries] == sorted(e.index for e in serial.entries)
    for level in range(len(serial.scales)):
        assert serial.buckets(level) == parallel.buckets(level)


def test_precomputed_agrees_with_search_on_held_out_grasps(memory: ObjectSpaceMemory) -> None:
    """Held-out (off-grid) grasps: every answer verifies; count poses the memory misses."""
    from graspose_bench.memory_experiments import random_grasps

    hand, obj = memory.hand, memory.objects[0]
    rng = np.random.default_rng(7)
    answered = missed = 0
    for pose, reading in random_grasps(hand, obj, memory.grid, 15, rng, min_contacts=3):
        result = precomputed_answer(memory, hand, [obj], reading, SolveOptions())
        ctx = make_context(hand, reading, tolerances_for(hand, 0.0))
        poses = np.array([c.pose.as_array() for c in result.candidates]).reshape(-1, 3)
        assert verify_poses(ctx, obj.vertex_array, poses).all()
        answered += bool(result.candidates)
        exact = solve(hand, [obj], reading, SolveOptions())
        found = any(pose_equivalent(obj, c.pose, pose, 1e-7) for c in exact.candidates)
        mine = any(pose_equivalent(obj, c.pose, pose, 1e-7) for c in result.candidates)
        missed += found and not mine
    # the coarse test grid (1 cm, 30 deg) misses many off-grid grasps; report, don't hide
    print(f"precomputed answered {answered}/15, missed {missed} poses the search found")
    assert answered >= 1


def test_refuses_a_foreign_hand(memory: ObjectSpaceMemory) -> None:
    other = hand_from_dict(
        json.loads((ROOT / "examples/hands/two_finger_four_link.json").read_text())
    )
    reading = GraspReading(
        tuple(tuple(0.1 for _ in f.links) for f in other.fingers),
        tuple(tuple(True for _ in f.links) for f in other.fingers),
    )
    with pytest.raises(InvalidInputError, match="hand"):
        precomputed_answer(memory, other, list(memory.objects), reading, SolveOptions())
