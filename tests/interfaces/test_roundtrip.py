"""Property-based round trips: simulate -> solve -> the true pose is among the candidates.

Random hands (2-3 fingers, 2-4 links), random convex and non-convex polygons
(3-9 vertices) and random placements, objects resting on the palm included.
At noise 0 the truth must be found for every determinate grasp (three
independent contacts); with declared joint noise sigma = 0.003 rad a candidate
must lie within 2 mm / 2 deg of the truth in at least 99 % of the
well-conditioned grasps.

"Well conditioned" means the contact Jacobian's smallest singular value is at
least 5 % of its largest.  Below that the contacts barely fix one direction of
motion and joint noise is amplified past 2 deg whatever the estimator; those
grasps (about 40 % of determinate random grasps, see the benchmark) are reported, not asserted: the
benchmark prints recall over all determinate grasps too.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from graspose.core.model import GraspReading, SolveOptions
from graspose.core.simulation.scenarios import (
    Scenario,
    candidate_holds,
    candidate_poses,
    noisy_reading,
    pose_error,
    random_scenario,
)
from graspose.core.solver.search import solve
from graspose.wire_json import contact_to_dict

SETTINGS = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)


@st.composite
def scenarios(draw: st.DrawFn) -> Scenario:
    seed = draw(st.integers(0, 2**32 - 1))
    n_fingers = draw(st.integers(2, 3))
    n_links = draw(st.integers(2, 4))
    n_vertices = draw(st.integers(3, 9))
    convex = draw(st.booleans())
    on_palm = draw(st.booleans())
    rng = np.random.default_rng(seed)
    return random_scenario(rng, n_fingers, n_links, n_vertices, convex=convex, on_palm=on_palm)


@SETTINGS
@given(scenarios())
def test_noise_free_truth_is_always_found(sc: Scenario) -> None:
    assume(sc.determinate)
    reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
    result = solve(sc.hand, [sc.obj], reading, SolveOptions())
    assert result.complete
    assert any(candidate_holds(sc.obj, c, sc.pose, 1e-6) for c in result.candidates), (
        sc.pose,
        [contact_to_dict(c) for c in sc.grasp.contacts],
    )


WELL_CONDITIONED = 0.05


def test_noisy_recall_within_2mm_2deg() -> None:
    sigma = 0.003
    rng = np.random.default_rng(20261213)
    hits = total = drawn = 0
    misses = []
    while total < 400:
        i = drawn
        drawn += 1
        sc = random_scenario(
            rng,
            2 + i % 2,
            2 + (i // 2) % 3,
            3 + i % 7,
            convex=bool((i // 3) % 2),
            on_palm=i % 4 == 0,
        )
        if sc.conditioning < WELL_CONDITIONED:
            continue
        total += 1
        result = solve(
            sc.hand, [sc.obj], noisy_reading(rng, sc, sigma), SolveOptions(joint_noise=sigma)
        )
        good = any(
            d <= 0.002 and a <= math.radians(2)
            for d, a in (
                pose_error(p, sc.pose) for c in result.candidates for p in candidate_poses(c)
            )
        )
        hits += good
        if not good:
            misses.append(i)
    assert hits / total >= 0.99, f"recall {hits / total:.3f}; misses at {misses}"
