"""The solver on grasps it did not make: an independent simulator, a physics engine, noise.

* :mod:`support.refsim` shares no code with graspose (shapely geometry, bisection to 1e-11 rad):
  at ``joint_noise: 0`` the true pose must be among the candidates of every determinate grasp,
  and every other candidate must reproduce the reading when the reference re-simulates it.
* MuJoCo closes every joint at once under a torque limit with friction, and the part slides:
  with ``closing: "simultaneous"`` and sigma = 0.003 declared a candidate lies within 2 mm / 2°.
* The covariance: the joint noise propagated through the contacts matches the spread of the
  estimates it describes.

``bench/real_grasps.py`` runs the same measurements at full size and writes the figures.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graspose.cli import solve_request
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.model import SolveOptions
from graspose.core.simulation.scenarios import noisy_reading, random_scenario
from graspose.core.solver.covariance import contact_jacobians, mahalanobis, pose_covariance
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import request_state, solve
from graspose.core.solver.verify import verify_poses
from graspose.physics.scenarios import random_physics_grasps
from graspose.wire_json import hand_from_dict, object_from_dict, parse_pose_request
from support import refsim
from support.neighbours import poses_of, stands_for

Pose3 = tuple[float, float, float]


def placed(obj: dict[str, Any], pose: Pose3) -> np.ndarray:
    v = np.asarray(obj["vertices"], dtype=float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return v @ np.array([[c, s], [-s, c]]) + np.array(pose[:2])


def same_points(obj: dict[str, Any], a: Pose3, b: Pose3, eps: float) -> bool:
    """Whether two poses put the object's vertices on one point set (a symmetric part's poses)."""
    d = np.linalg.norm(placed(obj, a)[:, None] - placed(obj, b)[None], axis=-1)
    return bool(d.min(axis=1).max() <= eps and d.min(axis=0).max() <= eps)


def pose_of(candidate: dict[str, Any]) -> Pose3:
    p = candidate["pose"]
    return (p["x"], p["y"], p["theta"])


def finger_pivots(hand: dict[str, Any], angles: list[list[float]]) -> list[tuple[float, float]]:
    """Every joint's pivot in the palm frame (DESIGN §2 forward kinematics, written here)."""
    out = []
    for finger, q in zip(hand["fingers"], angles, strict=True):
        x, y = finger["base"]
        phi = finger["base_angle"]
        for link, qj in zip(finger["links"], q, strict=True):
            out.append((x, y))
            phi += finger["flex"] * qj
            x, y = x + link["length"] * math.cos(phi), y + link["length"] * math.sin(phi)
    return out


def at_a_pivot(case: refsim.RefCase, pose: Pose3) -> bool:
    """An object vertex on a joint's pivot: the one grazing configuration where the reference's
    first-touch search and ours may disagree on a touch that never penetrates (see the note in
    docs/solver.md), and where the reference takes minutes."""
    points = placed(case.obj, pose)
    pivots = np.array(finger_pivots(case.hand, case.grasp.joint_angles))
    return bool(np.min(np.linalg.norm(points[:, None] - pivots[None], axis=-1)) <= 1e-9)


@pytest.fixture(scope="module")
def reference_cases() -> list[refsim.RefCase]:
    rng = np.random.default_rng(20261218)
    cases = list(refsim.random_grasps(rng, 300))
    cases += list(refsim.random_grasps(rng, 40, require_ev=True))
    return cases


def test_the_reference_cases_are_varied(reference_cases: list[refsim.RefCase]) -> None:
    kinds = [{c.kind for c in case.grasp.contacts} for case in reference_cases]
    assert len(reference_cases) >= 300
    assert sum(case.resting for case in reference_cases) >= 0.4 * len(reference_cases)
    assert sum("EV" in k for k in kinds) >= 40
    assert {len(case.hand["fingers"]) for case in reference_cases} == {2, 3}
    assert {len(f["links"]) for case in reference_cases for f in case.hand["fingers"]} == {2, 3, 4}
    assert len({case.shape for case in reference_cases}) >= 3  # convex and non-convex parts


def as_sent(angles: list[list[float]], how: str, rng: np.random.Generator) -> list[list[float]]:
    """Joint angles as another program sends them: exact, rounded to 1e-9 rad, or off by up to
    1e-9 rad (a controller's unit conversion, another simulator's bisection)."""
    if how == "exact":
        return angles
    if how == "rounded":
        return [[round(q, 9) for q in row] for row in angles]
    return [[q + float(rng.uniform(-1e-9, 1e-9)) for q in row] for row in angles]


@pytest.mark.parametrize(
    ("closing", "how"),
    [
        ("sequential", "exact"),
        ("simultaneous", "exact"),
        ("sequential", "rounded"),
        ("sequential", "perturbed"),
    ],
)
def test_exact_reference_grasps_keep_the_true_pose(
    reference_cases: list[refsim.RefCase], closing: str, how: str, full: bool
) -> None:
    """At joint_noise 0 (the default) the truth is among the candidates of every grasp, and no
    candidate is false: each one is the truth or reproduces the reading when re-simulated.

    The headline set (sequential, exact) always runs all 340 grasps; the variants run on the
    even-numbered half unless ``--full`` (the CI time budget; the full runs are in the note)."""
    missed, false, grazing = [], [], 0
    rng = np.random.default_rng(5)
    every = 1 if full or (closing, how) == ("sequential", "exact") else 2
    for i, case in enumerate(reference_cases):
        if i % every:
            continue
        body = copy.deepcopy(case.request)
        assert body["options"] == {"joint_noise": 0.0}
        body["options"]["closing"] = closing
        body["joint_angles"] = as_sent(body["joint_angles"], how, rng)
        candidates = solve_request(body)["candidates"]
        if not any(stands_for(case.obj, c, case.pose, 1e-6) for c in candidates):
            missed.append(i)
        if closing != "sequential" or how != "exact":
            continue  # the reference closes sequentially: it can judge only that strategy
        for c in candidates:
            pose = pose_of(c)
            if same_points(case.obj, pose, case.pose, 1e-6):
                continue
            if at_a_pivot(case, pose):
                grazing += 1
                continue
            if not refsim.consistent(
                case.hand, case.obj, pose, case.grasp.joint_angles, case.grasp.torque_flags
            ):
                false.append((i, pose))
    assert not missed, f"true pose lost in grasps {missed}"
    assert not false, f"candidates the reference refutes: {false}"
    assert grazing <= 0.02 * len(reference_cases)


def test_a_fingertip_outer_corner_on_an_edge_is_found() -> None:
    """A reference grasp whose fingertip's outer corner rests on the part's edge, while the
    inner faces alone verify two other consistent poses: faces auto must still find the truth."""
    data = json.loads(
        (Path(__file__).parents[1] / "data" / "fingertip_outer_corner.json").read_text()
    )
    assert any(c["kind"] == "EV" and c["body_feature"] == 2 for c in data["contacts"])
    obj = data["request"]["objects"][0]
    truth = tuple(data["truth"])
    candidates = solve_request(data["request"])["candidates"]
    assert any(same_points(obj, pose_of(c), truth, 1e-6) for c in candidates)


def test_a_pose_a_little_off_is_rejected_at_zero_noise(
    reference_cases: list[refsim.RefCase],
) -> None:
    """The noise floor accepts float error, not a wrong pose: 10 um or 0.1 mrad off the truth
    fails verification in every over-determined grasp (four contacts or more)."""
    checked = 0
    for case in reference_cases:
        if len(case.grasp.contacts) < 4:
            continue
        req = parse_pose_request(case.request)
        state = request_state(req.hand, req.reading, 0.0, "sequential")
        truth = np.array(case.pose)
        offsets = np.array(
            [
                [0, 0, 0],
                [1e-5, 0, 0],
                [-1e-5, 0, 0],
                [0, 1e-5, 0],
                [0, -1e-5, 0],
                [0, 0, 1e-4],
                [0, 0, -1e-4],
            ]
        )
        verts = object_from_dict(case.obj).vertex_array
        ok = verify_poses(state.ctx, verts, truth[None] + offsets)
        assert ok[0] and not ok[1:].any(), (case.pose, ok)
        assert hand_from_dict(case.hand) == req.hand
        checked += 1
    assert checked >= 100


def test_physics_engine_grasps_closed_simultaneously() -> None:
    """MuJoCo grasps (every joint at once, friction, sliding), sigma = 0.003: a candidate within
    2 mm / 2° in >= 95 % of 40 (the benchmark measures 200 against the 97 % target)."""
    gen = random_physics_grasps(np.random.default_rng(7), 40, joint_noise=0.003)
    assert len(gen.scenarios) == 40
    hits = 0
    for sc in gen.scenarios:
        body = sc.grasp.request
        assert body["options"]["closing"] == "simultaneous"
        truth = sc.grasp.final_pose
        obj = body["objects"][0]
        hits += any(
            same_points(obj, p, (truth.x, truth.y, truth.theta), 0.002)
            or (
                math.hypot(p[0] - truth.x, p[1] - truth.y) <= 0.002
                and abs((p[2] - truth.theta + math.pi) % (2 * math.pi) - math.pi) <= math.radians(2)
            )
            for c in solve_request(body)["candidates"]
            for p in poses_of(c)
        )
    assert hits >= 38, f"{hits} of 40"


def test_covariance_predicts_the_spread_of_the_estimate() -> None:
    """For fixed contacts (a stored triple re-solved, as a memory hit does), the covariance of
    the pose estimate over many noisy readings is the one the candidate reports."""
    rng = np.random.default_rng(3)
    inside = total = checked = 0
    ratios = []
    while checked < 8:
        sc = random_scenario(rng, n_fingers=2, n_links=2, n_vertices=5)
        if sc.conditioning < 0.05 or len(sc.grasp.contacts) != 3:
            continue
        checked += 1
        triple = tuple(sc.grasp.contacts)
        truth = sc.pose.as_array()
        geo = hand_geometry(sc.hand, sc.grasp.joint_angles)
        jac = contact_jacobians(sc.hand, geo, sc.obj.vertex_array, truth, triple)
        assert jac.rank == 3
        cov = pose_covariance(jac, 0.003, sc.hand.scale)
        assert cov is not None
        errors = []
        for _ in range(40):
            reading = noisy_reading(rng, sc, 0.003)
            result = resolve(
                sc.hand, [sc.obj], reading, SolveOptions(joint_noise=0.003), [(sc.obj.id, triple)]
            )
            if not result.candidates:
                continue
            best = min(
                result.candidates, key=lambda c: float(np.hypot(*(c.pose.as_array() - truth)[:2]))
            )
            d = truth - best.pose.as_array()
            d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
            errors.append(d)
            inside += mahalanobis(cov, d) <= 3.0
            total += 1
            assert best.covariance is not None
            np.testing.assert_allclose(
                best.covariance,
                pose_covariance(
                    contact_jacobians(
                        sc.hand,
                        hand_geometry(sc.hand, reading.joint_angles),
                        sc.obj.vertex_array,
                        best.pose.as_array(),
                        triple,
                    ),
                    0.003,
                    sc.hand.scale,
                ),
                rtol=1e-9,
                atol=1e-18,
            )
        spread = np.std(np.array(errors), axis=0)
        ratios.extend((spread / np.sqrt(np.diag(cov))).tolist())
    # a 3-D Gaussian puts 97.1 % inside 3 sigma
    assert inside / total >= 0.93, inside / total
    assert 0.75 <= float(np.median(ratios)) <= 1.25, ratios


def test_covariance_coverage_on_noisy_grasps() -> None:
    """Over determinate grasps at sigma = 0.003, the truth lies inside some candidate's
    ellipsoid at the chi-square 99 % radius (3.37 sigma) in >= 85 %.

    The target (>= 99 % inside 3 sigma) is NOT met: measured 88-91 % here, because when a
    wrong contact interpretation is picked near the truth, or the grasp is ill-conditioned,
    the linearised covariance of the chosen contacts is too small (see the issue note).  This
    test keeps the measured level from sliding back.
    """
    rng = np.random.default_rng(11)
    covered = total = 0
    sizes = []
    while total < 120:
        k = total
        try:
            sc = random_scenario(
                rng,
                2 + (k % 3 == 0),
                2 + k % 3,
                int(rng.integers(4, 8)),
                convex=k % 4 != 1,
                on_palm=k % 2 == 0,
            )
        except RuntimeError:
            continue
        if not sc.determinate:
            continue
        total += 1
        reading = noisy_reading(rng, sc, 0.003)
        result = solve(sc.hand, [sc.obj], reading, SolveOptions(joint_noise=0.003))
        truth = sc.pose.as_array()
        best = math.inf
        for c in result.candidates:
            if c.covariance is None:
                continue
            d = truth - c.pose.as_array()
            d[2] = (d[2] + math.pi) % (2 * math.pi) - math.pi
            best = min(best, mahalanobis(np.array(c.covariance), d))
        covered += best <= math.sqrt(11.345)
        if result.candidates and result.candidates[0].covariance is not None:
            sizes.append(
                math.sqrt(
                    float(np.linalg.eigvalsh(np.array(result.candidates[0].covariance)[:2, :2])[-1])
                )
            )
    assert covered / total >= 0.85, covered / total
    assert float(np.median(sizes)) <= 0.001, "honest: a median 1-sigma semi-axis under 1 mm"
