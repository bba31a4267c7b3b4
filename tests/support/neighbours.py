"""Neighbouring re-grasps and the comparison of two answers, for the memory's tests and
``bench/memory_equivalence.py``.

A *neighbour* of a reference grasp is the same part a little off (a translation of length
``shift`` and a rotation of up to ``shift / 0.066`` rad, 0.3 mm <-> 0.26 deg), re-simulated by
:mod:`support.refsim`.  Two answers *agree* when each candidate of one has an equal in the
other: the same object id and the part's placed vertices on the same point set (symmetric
parts) within a tolerance.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from graspose.core.geometry.planar import world_from_object
from graspose.core.solver.verify import tolerances_for
from graspose.wire_json import parse_pose_request
from support import refsim

Pose3 = tuple[float, float, float]
#: m: two exact answers' poses agree to float error.
EXACT_TOL = 1e-6
#: rad of rotation per m of shift (0.3 mm <-> 0.26 deg).
ROT_PER_M = 1.0 / 0.066


def placed(obj: dict[str, Any], pose: Pose3) -> np.ndarray:
    return world_from_object(np.asarray(obj["vertices"], dtype=float), np.asarray(pose))


def same_points(obj: dict[str, Any], a: Pose3, b: Pose3, tol: float) -> bool:
    """Whether two poses put the part's vertices on one point set within ``tol`` (m)."""
    d = np.linalg.norm(placed(obj, a)[:, None] - placed(obj, b)[None], axis=-1)
    return bool(d.min(axis=1).max() <= tol and d.min(axis=0).max() <= tol)


def pose_of(cand: dict[str, Any]) -> Pose3:
    p = cand["pose"]
    return (float(p["x"]), float(p["y"]), float(p["theta"]))


def poses_of(cand: dict[str, Any]) -> list[Pose3]:
    """A candidate's pose and, for a family, its branches' ends (the poses it stands for
    exactly: another verified pose at a family's end is merged into it)."""
    family = cand.get("family")
    ends = [] if not family else [b["end"] for b in family["branches"]]
    return [pose_of(cand), *((float(p["x"]), float(p["y"]), float(p["theta"])) for p in ends)]


def stands_for(obj: dict[str, Any], cand: dict[str, Any], pose: Pose3, tol: float) -> bool:
    """Whether ``cand`` is (or its family ends at) a pose on ``pose``'s points within ``tol``."""
    return cand["object_id"] == obj["id"] and any(
        same_points(obj, p, pose, tol) for p in poses_of(cand)
    )


def family_holds(obj: dict[str, Any], cand: dict[str, Any], pose: Pose3) -> bool:
    """Whether ``pose`` lies inside ``cand``'s family: within the spacing of the family's
    samples (``options.family_samples``, at least two) of one of them, on the same points."""
    family = cand.get("family")
    samples = [] if not family else family["samples"]
    if cand["object_id"] != obj["id"] or len(samples) < 2:
        return False
    spacing = sum(b["length"] for b in family["branches"]) / (len(samples) - 1)
    return any(
        same_points(obj, (p["x"], p["y"], p["theta"]), pose, 1e-5 + spacing) for p in samples
    )


def has_pose(obj: dict[str, Any], cands: list[dict[str, Any]], pose: Pose3, tol: float) -> bool:
    return any(stands_for(obj, c, pose, tol) for c in cands)


def lacking(
    obj: dict[str, Any], have: list[dict[str, Any]], other: list[dict[str, Any]], tol: float
) -> int:
    """How many of ``have``'s candidates ``other`` has no equal of (same id, same point set)."""
    n = 0
    for c in have:
        if not any(
            o["object_id"] == c["object_id"]
            and any(same_points(obj, a, b, tol) for a in poses_of(o) for b in poses_of(c))
            for o in other
        ):
            n += 1
    return n


def pose_tolerance(request: dict[str, Any], noise: float) -> float:
    """The tolerance (m) two answers' poses are compared at: 1e-6 m, or under a declared noise
    half the solver's distance tolerance (its own test for "the same pose": under noise a pose
    is refined over the interpretations it was found through, so a hit, which re-solves fewer
    of them, may land a little apart)."""
    hand = parse_pose_request(request).hand
    return max(EXACT_TOL, 0.5 * tolerances_for(hand, noise).distance)


def neighbour_pose(rng: np.random.Generator, pose: Pose3, shift: float, resting: bool) -> Pose3:
    # A part resting on the palm is not pushed into it: it moves up or sideways.
    phi = rng.uniform(0.0, math.pi) if resting else rng.uniform(0.0, 2.0 * math.pi)
    dth = rng.uniform(-1.0, 1.0) * shift * ROT_PER_M
    return (pose[0] + shift * math.cos(phi), pose[1] + shift * math.sin(phi), pose[2] + dth)


def body_for(
    request: dict[str, Any],
    angles: list[list[float]],
    flags: list[list[bool]],
    mode: str,
    closing: str,
    noise: float,
) -> dict[str, Any]:
    out = copy.deepcopy(request)
    out["joint_angles"] = [list(map(float, q)) for q in angles]
    out["torque_flags"] = [list(map(bool, f)) for f in flags]
    opts = out.setdefault("options", {})
    opts["mode"] = mode
    opts["closing"] = closing
    opts["joint_noise"] = noise
    return out


def neighbour_grasps(
    rng: np.random.Generator, case: Any, shift: float, k: int
) -> Iterator[tuple[Pose3, Any]]:
    """Up to ``k`` neighbours of a :class:`support.refsim.RefCase` ``(pose, grasp)``, each
    re-simulated by refsim; a draw refsim cannot close (``RefSimError``) is skipped."""
    for _ in range(k):
        npose = neighbour_pose(rng, case.pose, shift, bool(case.resting))
        try:
            yield npose, refsim.simulate(case.hand, case.obj, npose)
        except refsim.RefSimError:
            continue


def check_hit(
    obj: dict[str, Any],
    hit: list[dict[str, Any]],
    fresh: list[dict[str, Any]],
    truth: Pose3,
    tol: float,
    where: str = "",
) -> None:
    """Assert that a memory hit's candidates are a fresh solve's: the truth whenever the
    fresh solve has it, nothing the fresh solve lacks and nothing it lacks."""
    if has_pose(obj, fresh, truth, 4 * tol):
        assert has_pose(obj, hit, truth, 4 * tol), where
    assert lacking(obj, hit, fresh, tol) == 0, where  # nothing extra
    assert lacking(obj, fresh, hit, tol) == 0, where  # nothing missing
