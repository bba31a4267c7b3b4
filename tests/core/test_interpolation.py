"""Interpolation: the polynomial fit, refusals, the coarse map and verified answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspose.core.memory.grid import GridEntry, workspace_grid
from graspose.core.memory.interpolation import (
    InsufficientSamplesError,
    build_interpolation,
    design_matrix,
    evaluate_polynomial,
    fit_polynomial,
    group_by_configuration,
    held_out,
    interpolate_answer,
    n_coefficients,
)
from graspose.core.memory.precomputed import ObjectSpaceMemory, build_object_space_memory
from graspose.core.model import Contact, Pose, SolveOptions
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.verify import make_context, tolerances_for, verify_poses


def test_counts_and_design_matrix() -> None:
    assert [n_coefficients(k) for k in (1, 2, 3, 4)] == [3, 6, 10, 15]
    a = design_matrix(np.array([[2.0, 3.0]]))
    assert a.tolist() == [[1.0, 2.0, 3.0, 4.0, 6.0, 9.0]]


def test_reproduces_a_known_polynomial_exactly() -> None:
    rng = np.random.default_rng(1)
    k = 4
    coef = rng.normal(size=(n_coefficients(k), 3))
    q = rng.uniform(-1.0, 1.5, size=(40, k))
    y = evaluate_polynomial(coef, q)
    fitted, rank = fit_polynomial(q, y)
    assert rank == n_coefficients(k)
    np.testing.assert_allclose(fitted, coef, atol=1e-9)
    q_new = rng.uniform(-1.0, 1.5, size=(5, k))
    np.testing.assert_allclose(evaluate_polynomial(fitted, q_new), evaluate_polynomial(coef, q_new))
    # exactly as many samples as coefficients still determines it
    fitted2, _ = fit_polynomial(q[: n_coefficients(k)], y[: n_coefficients(k)])
    np.testing.assert_allclose(fitted2, coef, atol=1e-7)


def test_refuses_thin_configurations() -> None:
    q = np.zeros((14, 4))
    with pytest.raises(InsufficientSamplesError) as info:
        fit_polynomial(q, np.zeros((14, 3)), "cfg")
    assert info.value.samples == 14 and info.value.needed == 15
    assert "fewer than the 15 coefficients" in str(info.value)


def _entry(i: int, q: tuple[float, float], pose: tuple[float, float, float]) -> GridEntry:
    contact = Contact(kind="vertex_on_link", vertex=0, finger=0, link=0, face="inner")
    return GridEntry(
        object_id="part",
        pose=Pose(*pose),
        joint_angles=((q[0], q[1]),),
        torque_flags=((True, True),),
        link_contacts=((True, False),),
        palm_contact=False,
        contacts=(contact,),
        triple=None,
        index=i,
    )


def test_model_groups_fits_and_refuses_from_entries() -> None:
    from graspose.core.model import Finger, Hand, Link, Palm

    hand = Hand(
        Palm((-0.05, 0.0), (0.05, 0.0), 0.02),
        (Finger("f", (0.0, 0.0), math.pi / 2, 1, (Link(0.05, 0.01), Link(0.03, 0.01)),
                ((-0.5, 1.6), (0.0, 1.6))),),
    )  # fmt: skip
    rng = np.random.default_rng(3)
    entries = []
    for i in range(30):
        a, b = rng.uniform(0.0, 1.0, 2)
        # theta crosses +-pi: the fit must unwrap it
        pose = (0.1 + a - 0.3 * b * b, 0.2 * a * b, math.pi - 0.2 + 0.4 * a)
        entries.append(
            _entry(
                i,
                (float(a), float(b)),
                (pose[0], pose[1], (pose[2] + math.pi) % (2 * math.pi) - math.pi),
            )
        )
    thin = _entry(99, (0.5, 0.5), (0.0, 0.0, 0.0))
    thin = GridEntry(**{**thin.__dict__, "contacts": ()})
    model = build_interpolation([*entries, thin], hand=hand)
    assert len(model.fits) == 1 and len(model.refused) == 1
    assert model.refused[0][1:] == (1, 6)
    fit = model.fits[0]
    q = np.array([[0.3, 0.7]])
    want = np.array([0.1 + 0.3 - 0.3 * 0.49, 0.2 * 0.21, math.pi - 0.2 + 0.12])
    got = fit.predict(q)[0]
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-9)
    assert abs((got[2] - want[2] + math.pi) % (2 * math.pi) - math.pi) < 1e-9
    ho = held_out(entries, next(iter(group_by_configuration(entries))), 20, rng)
    assert ho.percent.max() < 1e-6


@pytest.fixture(scope="module")
def memory() -> ObjectSpaceMemory:
    from graspose_bench.memory_experiments import PENTAGON, links_hand

    hand = links_hand(2)
    return build_object_space_memory(hand, [PENTAGON], workspace_grid(hand, 0.0075, math.pi / 9))


def test_answers_verify_and_hit_the_truth_on_memory_shapes(memory: ObjectSpaceMemory) -> None:
    model = build_interpolation(memory)
    assert model.fits and model.refused
    hand, obj = memory.hand, memory.objects[0]
    fitted = {f.key for f in model.fits}
    from graspose.core.memory.interpolation import ConfigurationKey

    sample = [
        e for e in memory.entries if e.triple is not None and ConfigurationKey.of(e) in fitted
    ][:25]
    assert sample
    hits = 0
    for e in sample:
        result = interpolate_answer(model, hand, [obj], e.reading(), SolveOptions())
        assert result.source == "interpolate"
        ctx = make_context(hand, e.reading(), tolerances_for(hand, 0.0))
        poses = np.array([c.pose.as_array() for c in result.candidates]).reshape(-1, 3)
        assert verify_poses(ctx, obj.vertex_array, poses).all()
        hits += any(pose_equivalent(obj, c.pose, e.pose, 1e-7) for c in result.candidates)
    assert hits >= 0.8 * len(sample)
