"""Random hands, objects and grasps for tests and benchmarks (deterministic per seed)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError, InvalidInputError
from graspose.core.geometry.kinematics import EDGE_NAMES, hand_geometry
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import (
    Candidate,
    Contact,
    Finger,
    GraspReading,
    Hand,
    Link,
    ObjectModel,
    Palm,
    Pose,
    check_simple_ccw_polygon,
)
from graspose.core.simulation.grasp import SimulatedGrasp, simulate_grasp

FloatArray = NDArray[np.float64]


def random_hand(rng: np.random.Generator, n_fingers: int = 2, n_links: int = 2) -> Hand:
    """A palm with two opposed fingers (a third shares the right finger's base).

    Finger lengths, link splits and widths are random; proximal joints open
    outward at their lower limit.
    """
    width = float(rng.uniform(0.07, 0.12))
    palm = Palm(start=(-width / 2, 0.0), end=(width / 2, 0.0), width=0.012)
    fingers = []
    for f in range(n_fingers):
        reach = float(rng.uniform(0.09, 0.14))
        split = rng.uniform(0.6, 1.0, size=n_links)
        lengths = reach * split / split.sum()
        links = tuple(Link(float(x), float(rng.uniform(0.008, 0.014))) for x in lengths)
        limits = [(float(rng.uniform(-0.5, -0.2)), 1.7)] + [
            (float(rng.uniform(-0.1, 0.0)), 1.6) for _ in range(n_links - 1)
        ]
        fingers.append(opposed_finger(f, width, links, limits))
    return Hand(palm=palm, fingers=tuple(fingers))


def opposed_finger(
    index: int, palm_width: float, links: tuple[Link, ...], limits: list[tuple[float, float]]
) -> Finger:
    """Finger ``index`` of a random hand: the first at the palm's left end curling right, the
    others at its right end curling left, all pointing out of the palm."""
    side = -1 if index == 0 else 1
    return Finger(
        name=f"f{index}",
        base=(side * palm_width / 2, 0.0),
        base_angle=math.pi / 2,
        flex=side,
        links=links,
        joint_limits=tuple(limits),
    )


def random_polygon(
    rng: np.random.Generator, n_vertices: int, radius: float, convex: bool
) -> FloatArray:
    """A simple CCW polygon (V, 2) of about ``radius``, convex or star-shaped."""
    for _ in range(1000):
        angles = np.sort(rng.uniform(0, 2 * np.pi, size=n_vertices))
        gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * np.pi]))
        if gaps.min() < 0.25 * 2 * np.pi / n_vertices or gaps.max() > np.pi * 0.9:
            continue
        radii = radius * (np.ones(n_vertices) if convex else rng.uniform(0.55, 1.0, n_vertices))
        if convex:
            radii = radius * rng.uniform(0.8, 1.0, n_vertices)
        pts = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
        if convex and not _is_convex(pts):
            continue
        try:
            check_simple_ccw_polygon(pts, "vertices")
        except InvalidInputError:
            continue
        edge = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
        if edge.min() < 0.15 * radius:
            continue
        return np.asarray(pts)
    raise RuntimeError("could not draw a polygon")


def _is_convex(pts: FloatArray) -> bool:
    d1 = np.roll(pts, -1, axis=0) - pts
    d2 = np.roll(d1, -1, axis=0)
    return bool(np.all(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] > 0))


def contact_jacobian(hand: Hand, grasp: SimulatedGrasp, obj: ObjectModel, pose: Pose) -> FloatArray:
    """Rows (C, 3) of d(contact gap)/d(x, y, theta * scale) for the simulated contacts."""
    geo = hand_geometry(hand, grasp.joint_angles)
    poly = world_from_object(obj.vertex_array, pose.as_array())
    centre = np.array([pose.x, pose.y])
    scale = hand.scale
    rows = []
    for c in grasp.contacts:
        body = _body(geo, c)
        if c.kind in ("vertex_on_link", "vertex_on_palm"):
            assert c.vertex is not None
            n = geo.normals[body, EDGE_NAMES.index(c.face or "inner")]
            arm = poly[c.vertex] - centre
            rows.append([n[0], n[1], (n[0] * -arm[1] + n[1] * arm[0]) / scale])
        else:
            assert c.edge is not None
            a = poly[c.edge]
            b = poly[(c.edge + 1) % poly.shape[0]]
            d = (b - a) / np.linalg.norm(b - a)
            m = np.array([d[1], -d[0]])
            from graspose.core.geometry.kinematics import CORNER_NAMES, PALM_CORNER_NAMES

            names = PALM_CORNER_NAMES if body == 0 else CORNER_NAMES
            h = geo.corners[body, names.index(c.end or "")]
            arm = h - centre
            # gap = m(theta) . (h - t) - c: d/dt = -m, d/dtheta = perp(m) . (h - t)
            rows.append([-m[0], -m[1], (-m[1] * arm[0] + m[0] * arm[1]) / scale])
    return np.asarray(rows, dtype=float).reshape(-1, 3)


def _body(geo: object, c: Contact) -> int:
    from graspose.core.geometry.kinematics import HandGeometry

    assert isinstance(geo, HandGeometry)
    if c.finger is None:
        return 0
    assert c.link is not None
    return int(geo.finger_bodies[c.finger][c.link])


def conditioning(jac: FloatArray) -> float:
    """Smallest over largest singular value of the contact Jacobian (0 if under 3 contacts).

    Joint noise moves the pose by roughly ``noise lever / conditioning``: a grasp
    that is determinate but badly conditioned cannot give an accurate pose from
    joint angles alone.
    """
    if jac.shape[0] < 3:
        return 0.0
    s = np.linalg.svd(jac, compute_uv=False)
    return float(s[2] / s[0]) if s[0] > 0 else 0.0


@dataclass(frozen=True)
class Scenario:
    hand: Hand
    obj: ObjectModel
    pose: Pose
    grasp: SimulatedGrasp
    determinate: bool
    conditioning: float


def random_scenario(
    rng: np.random.Generator,
    n_fingers: int = 2,
    n_links: int = 2,
    n_vertices: int = 5,
    convex: bool = True,
    on_palm: bool = False,
    hand: Hand | None = None,
    tries: int = 200,
) -> Scenario:
    """A random grasp whose open hand clears the object (determinate or not)."""
    hand = hand or random_hand(rng, n_fingers, n_links)
    palm_w = hand.palm.end[0] - hand.palm.start[0]
    for k in range(tries):
        shrink = 1.0 - 0.6 * k / tries  # smaller parts when the hand leaves little room
        radius = (
            shrink * palm_w * float(rng.uniform(0.2, 0.3) if on_palm else rng.uniform(0.25, 0.42))
        )
        verts = random_polygon(rng, n_vertices, radius, convex)
        obj = ObjectModel(id="part", vertices=tuple((float(x), float(y)) for x, y in verts))
        theta = float(rng.uniform(-np.pi, np.pi))
        rot = world_from_object(verts, np.array([0.0, 0.0, theta]))
        lift = 0.0 if on_palm else float(rng.uniform(0.002, 0.03))
        x = float(rng.uniform(-0.1, 0.1) if on_palm else rng.uniform(-0.2, 0.2)) * palm_w
        y = float(-rot[:, 1].min() + lift)
        pose = Pose(x, y, theta)
        try:
            grasp = simulate_grasp(hand, obj, pose)
        except GraspSimulationError:
            continue
        cond = conditioning(contact_jacobian(hand, grasp, obj, pose))
        return Scenario(hand, obj, pose, grasp, cond > 1e-6, cond)
    raise RuntimeError("no admissible placement found")


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """Translation (m) and rotation (rad) difference between two poses."""
    dth = (a.theta - b.theta + math.pi) % (2 * math.pi) - math.pi
    return math.hypot(a.x - b.x, a.y - b.y), abs(dth)


def pose_equivalent(obj: ObjectModel, a: Pose, b: Pose, eps: float) -> bool:
    """Whether two poses put the object's vertices on the same set of points."""
    pa = world_from_object(obj.vertex_array, a.as_array())
    pb = world_from_object(obj.vertex_array, b.as_array())
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    return bool(d.min(axis=1).max() <= eps and d.min(axis=0).max() <= eps)


def candidate_poses(c: Candidate) -> list[Pose]:
    """A candidate's pose and, for a family, its branches' ends and samples."""
    if c.family is None:
        return [c.pose]
    return [c.pose, *(b.end for b in c.family.branches), *c.family.samples]


def candidate_holds(obj: ObjectModel, c: Candidate, truth: Pose, eps: float) -> bool:
    """Whether candidate ``c`` stands for ``truth``: its pose or, for a family, one of its
    branches' ends puts the part on the truth's points within ``eps`` (m), or one of its
    sampled poses does within ``10 eps`` plus the samples' spacing."""
    if c.object_id != obj.id:
        return False
    if pose_equivalent(obj, c.pose, truth, eps):
        return True
    if c.family is None:
        return False
    if any(pose_equivalent(obj, b.end, truth, eps) for b in c.family.branches):
        return True
    samples = c.family.samples
    if len(samples) < 2:
        return False
    spacing = sum(b.length for b in c.family.branches) / (len(samples) - 1)
    return any(pose_equivalent(obj, p, truth, 10 * eps + spacing) for p in samples)


def noisy_reading(rng: np.random.Generator, sc: Scenario, sigma: float) -> GraspReading:
    """The scenario's reading with Gaussian joint noise ``sigma`` (rad), kept within 3 sigma
    of the limits (a real encoder reads near its stop, not far past it)."""
    rows = []
    for finger, q in zip(sc.hand.fingers, sc.grasp.joint_angles, strict=True):
        row = []
        for (lo, hi), value in zip(finger.joint_limits, q, strict=True):
            v = value + float(rng.normal(0.0, sigma))
            row.append(min(max(v, lo - 3 * sigma), hi + 3 * sigma))
        rows.append(tuple(row))
    return GraspReading(tuple(rows), sc.grasp.torque_flags)
