"""The few-pose and batched twins of each hot kernel give the same answers on random inputs.

numpy's per-call overhead dominates on tiny arrays, so the memory hit's path runs plain-float
twins of four kernels (issue 13 will replace each pair by one compiled kernel):

* placement: :func:`~graspose.core.solver.placement.place_few` and ``place_batched``;
* the trigonometric roots: :func:`~graspose.core.solver.pose3.few_roots` and
  ``determinant_roots``;
* the blocked test: ``all_blocked`` below and above ``verify._FEW_PAIRS`` candidate pairs;
* the hypothesis table: a :class:`~graspose.core.solver.hypotheses.FewTable`'s lists and its
  arrays (``FewTable.hypotheses()``), through the placement each feeds.

Each twin promises the same result "bit for bit" (their docstrings); the tests compare
exactly, on the hypotheses, triples and placements of random searches.
"""

from __future__ import annotations

import numpy as np
import pytest

from graspose.core.geometry.planar import placed_polygons, world_from_object
from graspose.core.model import GraspReading, SolveOptions
from graspose.core.simulation.scenarios import Scenario, random_scenario
from graspose.core.solver import verify
from graspose.core.solver.hypotheses import build_hypotheses, consistent_triples, pair_consistency
from graspose.core.solver.placement import place_batched, place_few
from graspose.core.solver.pose3 import determinant_coefficients, determinant_roots, few_roots
from graspose.core.solver.resolve import _table_for_triples
from graspose.core.solver.search import (
    anchor_bodies,
    object_shape,
    orientation_slack,
    request_state,
    solve,
)

SEEDS = range(12)


def _scenario(seed: int) -> Scenario:
    rng = np.random.default_rng(1000 + seed)
    return random_scenario(
        rng, n_fingers=2 + seed % 2, n_links=2 + seed % 2, n_vertices=4 + seed % 4
    )


def _reading(sc: Scenario) -> GraspReading:
    g = sc.grasp
    return GraspReading(joint_angles=g.joint_angles, torque_flags=g.torque_flags)


def _search_rows(sc: Scenario, noise: float = 1e-3):  # type: ignore[no-untyped-def]
    """The hypotheses and every consistent triple of the scenario's search (faces all)."""
    state = request_state(sc.hand, _reading(sc), noise, sc.hand.closing)
    anchors = anchor_bodies(sc.hand, state.geo, _reading(sc))
    verts = sc.obj.vertex_array
    hyps, _ = build_hypotheses(
        state.geo, verts, "all", anchors, state.tol.distance, orientation_slack(noise)
    )
    adj = pair_consistency(hyps, slack=2.0 * state.tol.distance)
    triples, _, _ = consistent_triples(adj, hyps.theta_mask, hyps.n_anchor, 0, 10**9)
    return state, hyps, triples


@pytest.mark.parametrize("seed", SEEDS)
def test_placement_twins_agree_bit_for_bit(seed: int) -> None:
    sc = _scenario(seed)
    state, hyps, triples = _search_rows(sc)
    assert triples.shape[0] > 0
    slack = orientation_slack(1e-3)
    rng = np.random.default_rng(seed)
    placed_any = 0
    for lo in range(0, min(triples.shape[0], 400), 8):
        part = triples[rng.permutation(triples.shape[0])[lo : lo + 8]]
        few_poses, few_which = place_few(hyps, part, state.tol, slack)
        poses, which = place_batched(hyps, part, state.tol, slack)
        assert np.array_equal(few_which, which)
        assert np.array_equal(few_poses, poses)
        placed_any += poses.shape[0]
    assert placed_any > 0


@pytest.mark.parametrize("seed", SEEDS)
def test_root_twins_agree_bit_for_bit(seed: int) -> None:
    sc = _scenario(seed)
    _state, hyps, triples = _search_rows(sc)
    rows = hyps.rows[triples[:300]]
    coef = determinant_coefficients(rows)
    zero_tol = 1e-12 * np.abs(rows).max(axis=(1, 2, 3))
    theta, _degenerate = determinant_roots(coef, zero_tol=zero_tol)
    few = few_roots(coef, zero_tol)
    assert len(few) == theta.shape[0]
    for i, roots in enumerate(few):
        batched = theta[i][np.isfinite(theta[i])]
        assert np.array_equal(np.array(roots), batched), (i, roots, batched)


@pytest.mark.parametrize("seed", SEEDS)
def test_blocked_twins_agree(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    sc = _scenario(seed)
    state = request_state(sc.hand, _reading(sc), 1e-3, sc.hand.closing)
    verts = sc.obj.vertex_array
    rng = np.random.default_rng(seed)
    truth = np.array([sc.pose.x, sc.pose.y, sc.pose.theta])
    # the truth and poses near it: the blocked test has contacts to judge there
    poses = truth + rng.normal(0.0, [2e-4, 2e-4, 2e-3], size=(40, 3))
    poses[0] = truth
    for pose in poses:
        placed = placed_polygons(world_from_object(verts, pose[None, :]))
        monkeypatch.setattr(verify, "_FEW_PAIRS", 10**9)
        few = verify.all_blocked(state.ctx.blocks, placed, state.tol)
        monkeypatch.setattr(verify, "_FEW_PAIRS", -1)
        batched = verify.all_blocked(state.ctx.blocks, placed, state.tol)
        assert np.array_equal(few, batched), pose


@pytest.mark.parametrize("seed", SEEDS)
def test_table_twins_agree_through_the_placement(seed: int) -> None:
    # A FewTable (the memory hit's table of just the stored contacts) as lists and as the
    # arrays it builds: both must place every verified candidate's triples alike.
    sc = _scenario(seed)
    reading = _reading(sc)
    result = solve(sc.hand, [sc.obj], reading, SolveOptions(joint_noise=1e-6))
    triples = [t for c in result.candidates for t in c.members]
    assert triples, "the scenario's solve found no candidate"
    state = request_state(sc.hand, reading, 1e-6, sc.hand.closing)
    few, tri = _table_for_triples(state.geo, state.lists(), object_shape(sc.obj), triples)
    slack = orientation_slack(1e-6)
    from_lists = place_few(None, tri, state.tol, slack, few)
    from_arrays = place_batched(few.hypotheses(), tri, state.tol, slack)
    assert np.array_equal(from_lists[1], from_arrays[1])
    assert np.array_equal(from_lists[0], from_arrays[0])
    assert from_arrays[0].shape[0] >= len(result.candidates)
