"""Random grasps closed by the physics engine (deterministic per seed), for tests and benchmarks.

Hands have 2 or 3 fingers of 2 to 4 links each (drawn per finger); a third finger shares the
right finger's base, as in :func:`~.scenarios.random_hand` (the two sit side by
side out of the plane and pass each other).  Friction is drawn in [0.2, 0.8], the proximal
torque limit in [0.1, 0.4] N m and every other joint's limit as a ratio of it in [0.3, 1.0].
Parts are convex polygons of 3 to 8 vertices of radius 0.3-0.45 palm widths, started at a
random angle, offset sideways by up to 0.2 palm widths and lifted 2-30 mm off the palm.  A
grasp is kept when it settles with at least one contact on every finger and no two fingers
touching each other; the rest are counted by reason in :attr:`PhysicsScenarios.rejected`.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from graspose.core.geometry.planar import world_from_object
from graspose.core.model import Hand, Link, ObjectModel, Palm, Pose
from graspose.core.simulation.scenarios import opposed_finger, random_polygon
from graspose.physics.mujoco_grasp import (
    PhysicsGrasp,
    PhysicsSettings,
    PhysicsSimulationError,
    simulate_physics_grasp,
)

#: Finger reach as a multiple of the palm's width.
REACH = (0.6, 1.0)
#: Upper limit of the proximal joints and of the others (rad).
PROXIMAL_UPPER = (1.2, 1.6)
DISTAL_UPPER = (1.0, 1.5)
#: Part radius as a multiple of the palm's width.
RADIUS = (0.3, 0.45)


def random_physics_hand(
    rng: np.random.Generator, n_fingers: int, n_links: tuple[int, ...] | None = None
) -> Hand:
    """A palm with two opposed fingers (a third shares the right finger's base).

    ``n_links`` gives each finger's links (default: drawn in 2..4 per finger).  Finger reach
    (:data:`REACH`) and upper joint limits (:data:`PROXIMAL_UPPER`, :data:`DISTAL_UPPER`) are
    kept short enough that closed fingers wrap a part of :data:`RADIUS` rather than meet
    far above it (fingers that touch each other are rejected).
    """
    width = float(rng.uniform(0.07, 0.12))
    palm = Palm(start=(-width / 2, 0.0), end=(width / 2, 0.0), width=0.012)
    links_per = n_links or tuple(int(rng.integers(2, 5)) for _ in range(n_fingers))
    fingers = []
    for f in range(n_fingers):
        n = links_per[f]
        reach = width * float(rng.uniform(REACH[0], REACH[1]))
        split = rng.uniform(0.6, 1.0, size=n)
        lengths = reach * split / split.sum()
        links = tuple(Link(float(x), float(rng.uniform(0.008, 0.014))) for x in lengths)
        limits = [(float(rng.uniform(-0.5, -0.2)), float(rng.uniform(*PROXIMAL_UPPER)))] + [
            (float(rng.uniform(-0.1, 0.0)), float(rng.uniform(*DISTAL_UPPER))) for _ in range(n - 1)
        ]
        fingers.append(opposed_finger(f, width, links, limits))
    return Hand(palm=palm, fingers=tuple(fingers))


def random_torques(rng: np.random.Generator, hand: Hand) -> tuple[tuple[float, ...], ...]:
    """Per-joint torque limits: proximal in [0.1, 0.4] N m, the others 0.3-1.0 of it."""
    rows = []
    for finger in hand.fingers:
        base = float(rng.uniform(0.1, 0.4))
        rows.append((base, *(base * float(rng.uniform(0.3, 1.0)) for _ in finger.links[1:])))
    return tuple(rows)


@dataclass(frozen=True)
class PhysicsScenario:
    """One kept grasp: the hand, the part, the start pose and what the engine made of it."""

    hand: Hand
    obj: ObjectModel
    start: Pose
    friction: float
    torque: tuple[tuple[float, ...], ...]
    grasp: PhysicsGrasp


@dataclass
class PhysicsScenarios:
    """The kept grasps and how many attempts were rejected, by reason.

    Reasons: ``overlap`` (the drawn start overlaps the open hand), ``unsettled``,
    ``diverged``, ``escaped`` (see :class:`~graspose.physics.mujoco_grasp.PhysicsSimulationError`),
    ``finger without contact`` and ``fingers touch``.
    """

    scenarios: list[PhysicsScenario]
    attempts: int
    rejected: Counter[str] = field(default_factory=Counter)
    #: Wall-clock seconds of every simulated attempt (kept or rejected).
    wall_times: list[float] = field(default_factory=list)


def random_physics_grasps(
    rng: np.random.Generator,
    n: int,
    *,
    joint_noise: float = 0.0,
    fingers: tuple[int, int] = (2, 3),
    links: tuple[int, int] = (2, 4),
    friction: tuple[float, float] = (0.2, 0.8),
    n_vertices: tuple[int, int] = (3, 8),
    max_attempts: int | None = None,
    settings: PhysicsSettings | None = None,
) -> PhysicsScenarios:
    """Draw grasps until ``n`` are kept (or ``max_attempts``, default ``10 n``, are made).

    Parameters
    ----------
    rng : Generator
        The only random source (hands, parts, starts, friction, torques and the noise).
    n : int
        Grasps to keep.
    joint_noise : float
        Gaussian noise (rad) added to the reported angles and declared in the request.
    fingers, links, n_vertices : (int, int)
        Inclusive ranges of fingers per hand, links per finger and part vertices.
    friction : (float, float)
        Range of the friction coefficient.
    """
    limit = max_attempts if max_attempts is not None else 10 * n
    out = PhysicsScenarios(scenarios=[], attempts=0)
    while len(out.scenarios) < n and out.attempts < limit:
        out.attempts += 1
        n_f = int(rng.integers(fingers[0], fingers[1] + 1))
        n_l = tuple(int(rng.integers(links[0], links[1] + 1)) for _ in range(n_f))
        hand = random_physics_hand(rng, n_f, n_l)
        palm_w = hand.palm.end[0] - hand.palm.start[0]
        mu = float(rng.uniform(*friction))
        taus = random_torques(rng, hand)
        radius = palm_w * float(rng.uniform(*RADIUS))
        verts = random_polygon(
            rng, int(rng.integers(n_vertices[0], n_vertices[1] + 1)), radius, convex=True
        )
        obj = ObjectModel(id="part", vertices=tuple((float(x), float(y)) for x, y in verts))
        theta = float(rng.uniform(-math.pi, math.pi))
        rot = world_from_object(verts, np.array([0.0, 0.0, theta]))
        x = float(rng.uniform(-0.2, 0.2)) * palm_w
        y = float(-rot[:, 1].min() + rng.uniform(0.002, 0.03))
        start = Pose(x, y, theta)
        t0 = time.perf_counter()
        try:
            grasp = simulate_physics_grasp(
                hand,
                obj,
                start,
                friction=mu,
                torque=taus,
                joint_noise=joint_noise,
                seed=rng,
                settings=settings,
            )
        except PhysicsSimulationError as exc:
            out.wall_times.append(time.perf_counter() - t0)
            out.rejected[exc.reason] += 1
            continue
        out.wall_times.append(time.perf_counter() - t0)
        if grasp.finger_touches:
            out.rejected["fingers touch"] += 1
            continue
        if len(grasp.fingers_in_contact()) < n_f:
            out.rejected["finger without contact"] += 1
            continue
        out.scenarios.append(PhysicsScenario(hand, obj, start, mu, taus, grasp))
    return out
