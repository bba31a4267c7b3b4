"""The pose grid of the object-space memory and its simulated entries (Siegel 1991, §4.3).

A :class:`PoseGrid` samples object poses ``(x, y, theta)`` over the hand's workspace; at each
one :func:`simulate_entry` closes the hand on the part with
:func:`~graspose.core.simulation.grasp.simulate_grasp` and keeps a :class:`GridEntry`: the
reading, the contacts and a generating contact triple re-solved for it.  Entries are keyed by
:func:`bucket_key`, the joint angles quantised at one bucket width plus the torque flags.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError, InvalidInputError
from graspose.core.model import (
    Contact,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    SolveOptions,
    Triple,
)
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.simulation.scenarios import pose_equivalent
from graspose.core.solver.resolve import resolve

FloatArray = NDArray[np.float64]
#: One bucket key: quantised joint angles (flattened) and torque flags (flattened).
BucketKey = tuple[tuple[int, ...], tuple[bool, ...]]
#: Most contact triples tried per simulated grasp when looking for a generating triple.
MAX_TRIPLES_TRIED = 20


@dataclass(frozen=True)
class PoseGrid:
    """A regular grid of object poses in the palm frame.

    ``x`` and ``y`` are sampled from ``lo`` to ``hi`` inclusive at ``step_xy`` (m); ``theta``
    from ``lo`` inclusive to ``hi`` exclusive at ``step_theta`` (rad), so a full turn
    ``(-pi, pi)`` is not sampled twice.
    """

    x: tuple[float, float]
    y: tuple[float, float]
    theta: tuple[float, float]
    step_xy: float
    step_theta: float

    def __post_init__(self) -> None:
        for name in ("step_xy", "step_theta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"grid.{name}", "must be a positive number", value)
        for name in ("x", "y", "theta"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InvalidInputError(f"grid.{name}", "must be finite [lo, hi] with lo <= hi")

    def axes(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The sample values of x (Nx,), y (Ny,) and theta (Nt,)."""

        def inclusive(lo: float, hi: float, step: float) -> FloatArray:
            n = math.floor((hi - lo) / step + 1e-9) + 1
            return np.asarray(lo + step * np.arange(n), dtype=float)

        n_t = max(1, math.ceil((self.theta[1] - self.theta[0]) / self.step_theta - 1e-9))
        thetas = np.asarray(self.theta[0] + self.step_theta * np.arange(n_t), dtype=float)
        return (
            inclusive(*self.x, self.step_xy),
            inclusive(*self.y, self.step_xy),
            thetas,
        )

    def poses(self) -> FloatArray:
        """Every grid pose, shape (N, 3) with columns (x, y, theta); theta varies fastest."""
        xs, ys, ts = self.axes()
        gx, gy, gt = np.meshgrid(xs, ys, ts, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel(), gt.ravel()], axis=1)

    def __len__(self) -> int:
        xs, ys, ts = self.axes()
        return int(xs.size * ys.size * ts.size)


def workspace_grid(
    hand: Hand,
    step_xy: float,
    step_theta: float,
    x: tuple[float, float] | None = None,
    y: tuple[float, float] | None = None,
    theta: tuple[float, float] = (-math.pi, math.pi),
) -> PoseGrid:
    """A grid over the hand's workspace: between the finger bases, from the palm to full reach.

    Bounds not given default to ``x`` spanning the finger bases and the palm face, ``y`` from
    the palm face to the longest finger's reach.  Poses where the open hand overlaps the part
    are skipped at build time, as are poses where the closed hand touches nothing.
    """
    xs = [p[0] for f in hand.fingers for p in (f.base,)] + [hand.palm.start[0], hand.palm.end[0]]
    reach = max(f.reach for f in hand.fingers)
    y0 = max(hand.palm.start[1], hand.palm.end[1])
    return PoseGrid(
        x=x if x is not None else (min(xs), max(xs)),
        y=y if y is not None else (y0, y0 + reach),
        theta=theta,
        step_xy=step_xy,
        step_theta=step_theta,
    )


# --------------------------------------------------------------------------- entries


@dataclass(frozen=True)
class GridEntry:
    """One simulated grasp: the hand shape and the pose that produced it.

    Attributes
    ----------
    object_id : str
    pose : Pose
        The grid pose of the object.
    joint_angles, torque_flags, link_contacts : tuple of tuples
        The simulated reading (one row per finger).
    palm_contact : bool
    contacts : tuple of Contact
        Every contact at the pose (the contact configuration).
    triple : tuple of 3 Contact or None
        A contact triple whose closed-form pose for these joint angles reproduces ``pose``;
        ``None`` when no triple does (fewer than three independent contacts).
    index : int
        Position of the pose in the flattened (object, grid pose) list.
    """

    object_id: str
    pose: Pose
    joint_angles: tuple[tuple[float, ...], ...]
    torque_flags: tuple[tuple[bool, ...], ...]
    link_contacts: tuple[tuple[bool, ...], ...]
    palm_contact: bool
    contacts: tuple[Contact, ...]
    triple: Triple | None
    index: int

    @property
    def q(self) -> FloatArray:
        """Joint angles flattened over the fingers, shape (J,)."""
        return np.array([a for row in self.joint_angles for a in row], dtype=float)

    @property
    def flags(self) -> tuple[bool, ...]:
        return tuple(bool(b) for row in self.torque_flags for b in row)

    def reading(self, sensing: bool = False) -> GraspReading:
        """The entry's hand shape as a reading (with link / palm contact flags if ``sensing``)."""
        return GraspReading(
            joint_angles=self.joint_angles,
            torque_flags=self.torque_flags,
            link_contacts=self.link_contacts if sensing else None,
            palm_contact=self.palm_contact if sensing else None,
        )


def bucket_key(
    joint_angles: Sequence[Sequence[float]], flags: Sequence[Sequence[bool]], scale: float
) -> BucketKey:
    """The bucket of a hand shape at bucket width ``scale`` (rad): ``floor(q / scale)`` + flags."""
    q = tuple(math.floor(a / scale) for row in joint_angles for a in row)
    return q, tuple(bool(b) for row in flags for b in row)


def simulate_entry(
    hand: Hand, obj: ObjectModel, pose: Pose, index: int, find_triple: bool = True
) -> GridEntry | None:
    """Simulate one grid pose; ``None`` when the open hand overlaps the part or nothing touches.

    With ``find_triple`` the contact triples of the grasp (at most :data:`MAX_TRIPLES_TRIED`)
    are re-solved for the simulated reading and the first whose pose reproduces ``pose`` is
    kept as the entry's generating triple.
    """
    try:
        grasp = simulate_grasp(hand, obj, pose)
    except GraspSimulationError:
        return None
    if not grasp.contacts:
        return None
    triple: Triple | None = None
    if find_triple and len(grasp.contacts) >= 3:
        combos = list(
            itertools.islice(itertools.combinations(grasp.contacts, 3), MAX_TRIPLES_TRIED)
        )
        reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
        found = resolve(hand, [obj], reading, SolveOptions(), [(obj.id, t) for t in combos])
        eps = 1e-6 * hand.scale
        for cand in found.candidates:
            if cand.triple is not None and pose_equivalent(obj, cand.pose, pose, eps):
                triple = cand.triple
                break
    return GridEntry(
        object_id=obj.id,
        pose=pose,
        joint_angles=grasp.joint_angles,
        torque_flags=grasp.torque_flags,
        link_contacts=grasp.link_contacts,
        palm_contact=grasp.palm_contact,
        contacts=grasp.contacts,
        triple=triple,
        index=index,
    )


def simulate_chunk(
    hand: Hand,
    objects: Sequence[ObjectModel],
    grid: PoseGrid,
    chunk: int,
    chunk_size: int,
    find_triple: bool,
) -> tuple[int, list[GridEntry]]:
    """Worker: simulate grid chunk ``chunk`` (module level so the spawn context can run it)."""
    poses = grid.poses()
    n = poses.shape[0]
    out: list[GridEntry] = []
    for flat in range(chunk * chunk_size, min((chunk + 1) * chunk_size, n * len(objects))):
        obj = objects[flat // n]
        x, y, t = poses[flat % n]
        entry = simulate_entry(hand, obj, Pose(float(x), float(y), float(t)), flat, find_triple)
        if entry is not None:
            out.append(entry)
    return chunk, out
