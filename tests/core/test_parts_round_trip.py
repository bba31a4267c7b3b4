"""3-D parts, round trip (issue 14): a part on stable face K at pose (x, y, theta), simulated
and then solved; the truth must be among the candidates, on the right face.

Every stable face of each example mesh, with seeded poses (x in +-10 mm, y in 30-50 mm, theta
uniform) whose simulated grasp has at least three contacts.  A grasp with fewer leaves a
family of poses that the reading cannot tell apart: the truth then lies inside a candidate's
family, not at a candidate's own pose (``test_a_two_contact_grasp_is_not_determinate``).

A candidate *is* the truth when it puts the whole part (all its mesh vertices, in 3-D, through
``palm_from_mesh`` of its pose on its own face's slice) on the truth's points.  The grasps go
through the wire's parsers as a client's would: ``parse_simulate_request`` with ``face``,
``simulate_grasp``, then ``parse_pose_request`` (mode exact, torque flags only) and ``solve``.
At noise 0 each reading is also checked against :mod:`support.refsim` (an independent
simulator) on the slice that :mod:`support.meshes` cuts independently of the product.

The figures the issue's note needs (recall per mesh, the share with the right face first, the
solve times per face count) are printed: run with ``-s`` or ``-rP`` to see them.
"""

from __future__ import annotations

import functools
import math
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from shapely.geometry import Polygon

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.frames import pose3d_of
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import Candidate, FaceSection, Pose, SolveResult
from graspose.core.simulation.grasp import SimulatedGrasp, simulate_grasp
from graspose.core.solver.faces import planar_part_of
from graspose.core.solver.search import solve
from graspose.wire_json import parse_pose_request
from graspose.wire_json.cache import ParsedModels
from graspose.wire_json.requests import parse_simulate_request
from support import refsim
from support.meshes import (
    EXAMPLES,
    drop_collinear,
    example_bytes,
    example_part,
    hand_dict,
    mesh_object,
    placed_vertices,
    point_set_distance,
    ring,
    slice_region,
)

#: The same hand and parts in every request, validated once (as the service's cache does).
MODELS = ParsedModels()
#: m: at noise 0 a candidate is the truth when every vertex is within float error of it.
EXACT_TOL = 1e-6
#: m: under sigma = 0.003 the suite's noisy criterion (2 mm), on every vertex of the part.
NOISY_TOL = 0.002
SIGMA = 0.003
#: Grasps per stable face at noise 0, per hand (13 faces over the three parts).
EXACT_PER_FACE = {"thumb_finger": 3, "two_finger_four_link": 2}
NOISY_PER_FACE = 6


@dataclass(frozen=True)
class Grasp:
    name: str
    face: int
    pose: Pose
    section: FaceSection
    grasp: SimulatedGrasp


def draw_pose(rng: np.random.Generator) -> dict[str, float]:
    return {
        "x": float(rng.uniform(-0.010, 0.010)),
        "y": float(rng.uniform(0.030, 0.050)),
        "theta": float(rng.uniform(-math.pi, math.pi)),
    }


def find_grasps(
    hand: dict[str, Any], per_face: int, seed: int, contacts: tuple[int, int] = (3, 99)
) -> list[Grasp]:
    """``per_face`` grasps on every stable face of every example part, each with between
    ``contacts[0]`` and ``contacts[1]`` contacts."""
    rng = np.random.default_rng(seed)
    out = []
    for name in EXAMPLES:
        obj = mesh_object(name, example_bytes(name))
        for k in range(len(example_part(name).faces)):
            found = tries = 0
            while found < per_face:
                tries += 1
                assert tries <= 2000, f"{name} face {k}: no grasp with {contacts} contacts"
                body = {"hand": hand, "object": obj, "pose": draw_pose(rng), "face": k}
                req = parse_simulate_request(body, models=MODELS)
                assert req.obj.section is not None and req.obj.section.face == k
                try:
                    g = simulate_grasp(req.hand, req.obj, req.pose)
                except GraspSimulationError:
                    continue  # the open hand overlaps the part there
                if not contacts[0] <= len(g.contacts) <= contacts[1]:
                    continue
                out.append(Grasp(name, k, req.pose, req.obj.section, g))
                found += 1
    return out


def solve_reading(
    hand: dict[str, Any],
    name: str,
    angles: list[list[float]],
    flags: tuple[tuple[bool, ...], ...],
    noise: float,
    objects: list[dict[str, Any]] | None = None,
    **options: Any,
) -> tuple[SolveResult, list[Any], float]:
    """Solve a reading of the example part ``name`` (or of ``objects``), mode exact, torque
    flags only: the result, the request's planar parts and the solve time (s)."""
    body = {
        "hand": hand,
        "objects": objects or [mesh_object(name, example_bytes(name))],
        "joint_angles": angles,
        "torque_flags": [list(f) for f in flags],
        "options": {"mode": "exact", "joint_noise": noise, **options},
    }
    req = parse_pose_request(body, models=MODELS)
    t0 = time.perf_counter()
    result = solve(req.hand, req.objects, req.reading, req.options)
    return result, list(req.objects), time.perf_counter() - t0


def placement_error(c: Candidate, objects: list[Any], g: Grasp, with_family: bool = False) -> float:
    """How far (m) the candidate puts the part from the truth: the largest distance between
    their placed vertex sets (a symmetric part's images are one set).  ``with_family`` also
    takes the ends of the candidate's family branches (the poses it stands for exactly, the
    suite's rule in ``support.neighbours.poses_of``)."""
    part = example_part(g.name)
    obj = planar_part_of(c, objects)
    assert obj is not None and obj.section is not None
    assert c.object_id == g.name and c.face == obj.section.face
    assert c.face_probability == part.faces[obj.section.face].probability
    assert c.pose3d == pose3d_of(c.pose, obj.section)
    truth = placed_vertices(part, g.pose, g.section)
    poses = [c.pose]
    if with_family and c.family is not None:
        poses += [b.end for b in c.family.branches]
    return min(point_set_distance(placed_vertices(part, p, obj.section), truth) for p in poses)


def independent_slice(g: Grasp) -> dict[str, Any]:
    """The truth's slice cut by :mod:`support.meshes`, as a wire polygon for refsim."""
    part = example_part(g.name)
    face = part.faces[g.face]
    region = slice_region(part.rest_vertices(face), part.triangles, g.section.height)
    assert isinstance(region, Polygon) and not region.interiors
    ccw = region if region.exterior.is_ccw else Polygon(ring(region)[::-1])
    return {"id": "slice", "vertices": drop_collinear(ring(ccw), 1e-9).tolist()}


class Tally:
    """Per-part figures of a run, printed at its end."""

    def __init__(self) -> None:
        self.rows: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))

    def add(self, name: str, **values: float) -> None:
        for key, value in values.items():
            self.rows[name][key].append(float(value))

    def share(self, key: str, name: str | None = None) -> float:
        names = [name] if name else list(self.rows)
        values = [v for n in names for v in self.rows[n][key]]
        return sum(values) / len(values)

    def report(self, title: str) -> str:
        lines = [title]
        for name in EXAMPLES:
            r = self.rows[name]
            faces = len(example_part(name).faces)
            ms = 1e3 * np.asarray(r["seconds"])
            lines.append(
                f"  {name:10s} {faces} faces  {len(ms):3d} grasps  recall "
                f"{self.share('hit', name):6.1%}  truth first {self.share('first', name):6.1%}  "
                f"right face first {self.share('face_first', name):6.1%}  solve "
                f"{ms.mean():5.0f} ms mean, {ms.max():5.0f} max, {ms.mean() / faces:4.0f} per face"
            )
        total = sum(len(r["hit"]) for r in self.rows.values())
        lines.append(
            f"  all        {total:3d} grasps  recall {self.share('hit'):6.1%}  truth first "
            f"{self.share('first'):6.1%}  right face first {self.share('face_first'):6.1%}"
        )
        return "\n".join(lines)


@pytest.mark.parametrize("hand_name", list(EXACT_PER_FACE))
def test_exact_round_trip_finds_the_truth_on_its_face(hand_name: str) -> None:
    """Noise 0: on every face of every part, every grasp's truth is a candidate on the true
    face that puts all the part's vertices within 1e-6 m of the truth's, and the reading is
    what the independent simulator reads on the independent slice."""
    hand = hand_dict(hand_name)
    grasps = find_grasps(hand, EXACT_PER_FACE[hand_name], seed=14)
    tally = Tally()
    missed, off_face, unread = [], [], []
    for g in grasps:
        angles = [list(q) for q in g.grasp.joint_angles]
        if not refsim.consistent(
            hand,
            independent_slice(g),
            (g.pose.x, g.pose.y, g.pose.theta),
            angles,
            [list(f) for f in g.grasp.torque_flags],
        ):
            unread.append((g.name, g.face, g.pose))
        result, objects, seconds = solve_reading(hand, g.name, angles, g.grasp.torque_flags, 0.0)
        assert result.complete
        errors = [placement_error(c, objects, g) for c in result.candidates]
        hits = [c for c, e in zip(result.candidates, errors, strict=True) if e <= EXACT_TOL]
        if not hits:
            missed.append((g.name, g.face, g.pose, min(errors, default=math.inf)))
        elif all(c.face != g.face for c in hits):
            # no other stable face can put the part on the same points: the faces are
            # distinct resting states (symmetric ones are merged into one)
            off_face.append((g.name, g.face, [c.face for c in hits]))
        first = result.candidates[0] if result.candidates else None
        tally.add(
            g.name,
            hit=bool(hits),
            first=bool(errors) and errors[0] <= EXACT_TOL,
            face_first=first is not None and first.face == g.face,
            seconds=seconds,
            determinate=result.determinate,
        )
    print("\n" + tally.report(f"round trip at noise 0, {hand_name}"))
    assert not unread, f"readings refsim does not reproduce on the independent slice: {unread}"
    assert not missed, f"truth lost: {missed}"
    assert not off_face, f"truth found only on another face: {off_face}"
    assert len(grasps) == 13 * EXACT_PER_FACE[hand_name]


def noisy(
    rng: np.random.Generator, hand: dict[str, Any], angles: tuple[tuple[float, ...], ...]
) -> list[list[float]]:
    """Gaussian joint noise, kept within 3 sigma of the limits (as
    ``graspose.core.simulation.scenarios.noisy_reading`` does)."""
    out = []
    for finger, row in zip(hand["fingers"], angles, strict=True):
        out.append(
            [
                min(max(q + float(rng.normal(0.0, SIGMA)), lo - 3 * SIGMA), hi + 3 * SIGMA)
                for (lo, hi), q in zip(finger["joint_limits"], row, strict=True)
            ]
        )
    return out


def test_noisy_round_trip_finds_the_truth_within_2_mm() -> None:
    """sigma = 0.003 declared and added to the joint angles: a candidate (its pose or a
    family end) within 2 mm of every vertex of the truth's placement.

    Not every grasp keeps it: measured 75 of 78 (96.2 %) on this seeded set (per part:
    l_bracket 34/36, hex_prism 11/12, wedge 30/30), and 124 of 130 (95.4 %) on another seed
    during development.  Here the three misses are near ones: the best candidate puts some
    vertex 2.2, 2.35 and 2.95 mm from the truth (a criterion on every vertex of the part is
    stricter than the planar 2 mm / 2 deg one).  This asserts the level measured, with room
    for two more misses, so that it does not slide back; the noise-0 claim is not weakened.
    """
    hand = hand_dict("thumb_finger")
    grasps = find_grasps(hand, NOISY_PER_FACE, seed=2003)
    rng = np.random.default_rng(3)
    tally = Tally()
    misses = []
    right_face = 0
    for g in grasps:
        angles = noisy(rng, hand, g.grasp.joint_angles)
        result, objects, seconds = solve_reading(hand, g.name, angles, g.grasp.torque_flags, SIGMA)
        errors = [placement_error(c, objects, g, with_family=True) for c in result.candidates]
        hits = [c for c, e in zip(result.candidates, errors, strict=True) if e <= NOISY_TOL]
        right_face += any(c.face == g.face for c in hits)
        if not hits:
            misses.append((g.name, g.face, round(min(errors, default=math.inf) * 1e3, 2)))
        first = result.candidates[0] if result.candidates else None
        tally.add(
            g.name,
            hit=bool(hits),
            first=bool(errors) and errors[0] <= NOISY_TOL,
            face_first=first is not None and first.face == g.face,
            seconds=seconds,
        )
    n = len(grasps)
    hit_count = n - len(misses)
    print("\n" + tally.report(f"round trip at sigma = {SIGMA}, thumb_finger"))
    print(f"  misses (part, face, best mm): {misses}")
    assert n == 13 * NOISY_PER_FACE
    assert right_face == hit_count  # every hit has a candidate on the true face
    assert hit_count >= 73, f"{hit_count} of {n}: {misses}"  # measured 75 of 78


def family_holds(c: Candidate, truth: np.ndarray, place: Callable[[Pose], np.ndarray]) -> bool:
    """Whether the truth's placement lies on ``c``'s family: within the samples' spacing
    (plus 1e-5 m) of its pose, a branch end or a sample (``bench/ranking.py``'s rule, here on
    placed point sets: ``place`` puts the part at a pose)."""
    if c.family is None or len(c.family.samples) < 2:
        return False
    spacing = sum(b.length for b in c.family.branches) / (len(c.family.samples) - 1)
    poses = [c.pose, *(b.end for b in c.family.branches), *c.family.samples]
    return min(point_set_distance(place(p), truth) for p in poses) <= 1e-5 + spacing


def flat_placed(vertices: Any, pose: Pose) -> np.ndarray:
    """A polygon's vertices placed at ``pose`` in the palm plane, shape (V, 2)."""
    out: np.ndarray = world_from_object(np.asarray(vertices, dtype=float), pose.as_array())
    return out


def test_a_two_contact_grasp_is_not_determinate() -> None:
    """Two contacts leave the part free along a curve: every such grasp answers
    ``determinate: false``, every candidate with a family.  The truth lies on the family of
    a candidate on the true face in 12 of these 13 grasps, one per face (38 of 39 with three
    per face; ``docs/benchmarks.md`` gives 39 of 40 for planar two-contact grasps).  The miss
    (the L-bracket on face 0) is the planar solver's: the slice solved as a plain polygon
    misses it too, and the 3-D answer holds the truth exactly when the planar one does."""
    hand = hand_dict("thumb_finger")
    grasps = find_grasps(hand, 1, seed=22, contacts=(2, 2))
    held = []
    for g in grasps:
        angles = [list(q) for q in g.grasp.joint_angles]
        result, objects, _ = solve_reading(
            hand, g.name, angles, g.grasp.torque_flags, 0.0, family_samples=100
        )
        assert result.candidates and result.determinate is False, (g.name, g.face)
        assert all(c.family is not None and c.constraints < 3 for c in result.candidates)
        part = example_part(g.name)
        truth = placed_vertices(part, g.pose, g.section)
        on_3d = False
        for c in result.candidates:
            obj = planar_part_of(c, objects)
            assert obj is not None and obj.section is not None
            place = functools.partial(placed_vertices, part, section=obj.section)
            on_3d |= c.face == g.face and family_holds(c, truth, place)
        # the same slice as a plain polygon, and the truth's points in the plane
        sl = next(o for o in objects if o.section is not None and o.section.face == g.face)
        polygon = {"id": "slice", "vertices": [list(v) for v in sl.vertices]}
        planar, _, _ = solve_reading(
            hand, "", angles, g.grasp.torque_flags, 0.0, objects=[polygon], family_samples=100
        )
        assert planar.determinate is False
        on_plane = any(
            family_holds(
                c, flat_placed(sl.vertices, g.pose), functools.partial(flat_placed, sl.vertices)
            )
            for c in planar.candidates
        )
        assert on_3d == on_plane, (g.name, g.face, on_3d, on_plane)
        held.append(on_3d)
    print(f"\ntwo-contact grasps: a family holds the truth in {sum(held)} of {len(held)}")
    assert len(held) == 13
    assert sum(held) >= 12, held  # measured 12 of 13
