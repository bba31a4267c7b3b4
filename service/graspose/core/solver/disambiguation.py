"""What the hand could sense or do next to tell an ambiguous answer's candidates apart.

For each action, every candidate (taken as the truth) predicts an outcome; candidates that
predict the same outcome stay together.  An action is scored by the expected entropy
(bits) of the candidates' probabilities once its outcome is known, and by the expected
number of candidates left (``docs/solver.md``, "What would tell the candidates apart").
Actions considered:

* ``sense_link_contact`` / ``sense_palm_contact``: a binary contact sensor on one link or
  on the palm that this reading did not report: does the candidate touch that body?
* ``close_joint_further``: a joint that did not stop on the part (at a limit) closed
  further by ``by`` rad, the rest held: would it be blocked by the part?
* ``regrasp_rotated`` (with ``options.disambiguation: regrasp``, and with ``auto`` when no
  sensing is likely to narrow the answer): open the hand, turn the part by ``angle`` about
  ``about`` (the candidates' mean centre, palm frame) and close again (move-until-contact,
  simulated): which reading would each candidate give?  A part that would overlap the
  open hand is an outcome of its own (``blocked``).

``auto`` weighs the cost: the re-grasps take one simulation per candidate pose and turn
(tens of ms), the rest is geometry (about a millisecond).  They are simulated only when no
sensing action's chance of leaving fewer candidates (:func:`narrowing_chance`) reaches
:data:`AUTO_NARROWING`.  Such an answer is most often one whose candidates are all families:
a contact sensor cuts a family's range, but in its likely outcome every family stays.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.kinematics import (
    HandGeometry,
    hand_arrays,
    link_corners_rows,
    padded_angles,
)
from graspose.core.geometry.overlap import bodies_overlap
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import (
    Advice,
    Candidate,
    Disambiguation,
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
)
from graspose.core.simulation.grasp import find_contacts, simulate_grasp
from graspose.core.solver.verify import Tolerances

FloatArray = NDArray[np.float64]

#: Candidates considered (the most probable, those with probability).
MAX_CANDIDATES = 8
#: How far a joint at its limit is closed further (rad), and the turns tried for a re-grasp.
CLOSE_BY = 0.2
REGRASP_ANGLES = (-math.pi / 2, math.pi / 2, math.pi)
#: At most this many pieces of advice are returned.
MAX_ADVICE = 8
#: ``auto`` simulates re-grasps when no sensing action leaves fewer candidates with at least
#: this probability (any value from 0.5 to 0.9 chose the same advice on the benchmark's 77
#: ambiguous grasps: ``bench/ranking.py``, ``docs/benchmarks.md``).
AUTO_NARROWING = 0.5


def advise(
    hand: Hand,
    objects: Sequence[ObjectModel],
    reading: GraspReading,
    tol: Tolerances,
    geo: HandGeometry,
    candidates: Sequence[Candidate],
    kind: Disambiguation = "auto",
    deadline: float = math.inf,
) -> list[Advice]:
    """Ranked advice for ``candidates`` (ranked, with probabilities), best first.

    ``kind``: ``sensing`` (geometry only), ``regrasp`` (adds the simulated re-grasps, the
    costly kind), ``auto`` (adds them when no sensing action is likely to narrow the
    answer) or ``none``.  No turn is simulated once ``time.perf_counter()`` has passed
    ``deadline``.  Empty when fewer than two candidates carry probability.
    """
    if kind == "none":
        return []
    considered = [i for i, c in enumerate(candidates) if c.score > 0][:MAX_CANDIDATES]
    if len(considered) < 2:
        return []
    by_id = {o.id: o for o in objects}
    probs = np.array([candidates[i].score for i in considered], dtype=float)
    probs = probs / probs.sum()
    # a family stands for many poses: its pose and its branches' ends speak for it, and
    # when they predict different outcomes its probability is shared among them
    poses = [_poses_of(candidates[i]) for i in considered]
    objs = [by_id[candidates[i].object_id] for i in considered]
    polygons = [
        [world_from_object(o.vertex_array, p.as_array()) for p in ps]
        for o, ps in zip(objs, poses, strict=True)
    ]
    Predict = Callable[[], list[tuple[str, dict[str, float], list[list[str]]]]]

    def scored(predictors: tuple[Predict, ...]) -> list[Advice]:
        out: list[Advice] = []
        for predict in predictors:
            try:
                with np.errstate(all="ignore"):
                    predicted = predict()
            except (ArithmeticError, ValueError, np.linalg.LinAlgError):
                continue  # a hand far outside any physical size: no advice of this kind
            out.extend(
                _score(a, params, labels, considered, probs) for a, params, labels in predicted
            )
        return [a for a in out if len(a.outcomes) > 1]

    useful = scored(
        (
            lambda: _sensing(hand, geo, reading, tol, polygons),
            lambda: _closing(hand, reading, tol, polygons),
        )
    )
    if kind == "regrasp" or (
        kind == "auto" and all(narrowing_chance(a) < AUTO_NARROWING for a in useful)
    ):
        useful += scored((lambda: _regrasps(hand, objs, poses, probs, tol, deadline),))
    useful.sort(key=lambda a: (a.expected_entropy, a.expected_candidates, a.action))
    return useful[:MAX_ADVICE]


def narrowing_chance(advice: Advice) -> float:
    """The probability that ``advice``'s outcome leaves fewer of the candidates it weighed:
    the summed probability of the outcomes that some of them do not predict."""
    weighed = {k for _, _, members in advice.outcomes for k in members}
    return float(sum(p for _, p, members in advice.outcomes if len(members) < len(weighed)))


def _poses_of(c: Candidate) -> list[Pose]:
    if c.family is None:
        return [c.pose]
    return [c.pose, *(b.end for b in c.family.branches)]


def _entropy(p: FloatArray) -> float:
    p = p[p > 0]
    return float(-np.sum(p * np.log2(p))) if p.size else 0.0


def _score(
    action: str,
    params: dict[str, float],
    labels: list[list[str]],
    considered: list[int],
    probs: FloatArray,
) -> Advice:
    """``labels[k]``: the outcomes candidate ``k``'s poses predict (its probability split
    evenly among the distinct ones)."""
    weight: dict[str, dict[int, float]] = {}
    for k, mine in enumerate(labels):
        distinct = sorted(set(mine))
        for label in distinct:
            weight.setdefault(label, {})[k] = float(probs[k]) / len(distinct)
    outcomes = []
    expected_n = 0.0
    expected_h = 0.0
    for label, members in sorted(weight.items()):
        p = sum(members.values())
        outcomes.append((label, round(p, 6), tuple(considered[k] for k in sorted(members))))
        expected_n += p * len(members)
        if p > 0:
            expected_h += p * _entropy(np.array(list(members.values())) / p)
    return Advice(action, params, tuple(outcomes), round(expected_n, 6), round(expected_h, 6))


def _bodies_touched(geo: HandGeometry, polygon: FloatArray, tol: Tolerances) -> set[int]:
    touched = set()
    for c in find_contacts(geo, polygon, tol.distance):
        if c.kind in ("vertex_on_palm", "palm_point_on_edge"):
            touched.add(0)
        elif c.finger is not None and c.link is not None:
            touched.add(int(geo.finger_bodies[c.finger][c.link]))
    return touched


def _sensing(
    hand: Hand,
    geo: HandGeometry,
    reading: GraspReading,
    tol: Tolerances,
    polygons: list[list[FloatArray]],
) -> list[tuple[str, dict[str, float], list[list[str]]]]:
    touched = [[_bodies_touched(geo, poly, tol) for poly in polys] for polys in polygons]
    out: list[tuple[str, dict[str, float], list[list[str]]]] = []
    for f, finger in enumerate(hand.fingers):
        for j in range(finger.n_joints):
            sensed = reading.link_contacts is not None and reading.link_contacts[f][j] is not None
            if sensed:
                continue
            body = int(geo.finger_bodies[f][j])
            labels = [["touch" if body in t else "none" for t in ts] for ts in touched]
            out.append(("sense_link_contact", {"finger": f, "link": j}, labels))
    if reading.palm_contact is None:
        labels = [["touch" if 0 in t else "none" for t in ts] for ts in touched]
        out.append(("sense_palm_contact", {}, labels))
    return out


def _closing(
    hand: Hand, reading: GraspReading, tol: Tolerances, polygons: list[list[FloatArray]]
) -> list[tuple[str, dict[str, float], list[list[str]]]]:
    out: list[tuple[str, dict[str, float], list[list[str]]]] = []
    steps = np.linspace(0.0, CLOSE_BY, 9)[1:]
    arrays = hand_arrays(hand)
    q0 = padded_angles(arrays, reading.joint_angles)  # (F, K)
    for f, finger in enumerate(hand.fingers):
        for j in range(finger.n_joints):
            if reading.torque_flags[f][j] is True:
                continue  # stopped on the part: blocked whatever the pose
            q = np.repeat(q0[:, None, :], steps.size, axis=1)  # (F, S, K): one row per step
            q[f, :, j] += steps
            moved = link_corners_rows(arrays, q)[f, :, j : finger.n_joints]  # (S, L, 4, 2)
            labels = [
                ["blocked" if b else "free" for b in _blocked(polys, moved, tol)]
                for polys in polygons
            ]
            out.append(("close_joint_further", {"finger": f, "joint": j, "by": CLOSE_BY}, labels))
    return out


def _blocked(polygons: list[FloatArray], moved: FloatArray, tol: Tolerances) -> list[bool]:
    """Whether the moved links ``moved`` (S steps, L links, 4, 2) hit each placed polygon
    (one object's candidates, each of shape (V, 2)) at any step: one overlap test over every
    candidate, step and link at once."""
    if not polygons:
        return []
    corners = moved.reshape(-1, 4, 2)
    hits = bodies_overlap(np.stack(polygons), corners, inset=tol.distance)  # (N, S * L)
    return [bool(b) for b in np.any(hits, axis=-1)]


def _regrasps(
    hand: Hand,
    objs: list[ObjectModel],
    poses: list[list[Pose]],
    probs: FloatArray,
    tol: Tolerances,
    deadline: float,
) -> list[tuple[str, dict[str, float], list[list[str]]]]:
    centres = [
        world_from_object(o.vertex_array, ps[0].as_array()).mean(0)
        for o, ps in zip(objs, poses, strict=True)
    ]
    about = np.sum(np.array(centres) * probs[:, None], axis=0)
    out: list[tuple[str, dict[str, float], list[list[str]]]] = []
    for angle in REGRASP_ANGLES:
        if time.perf_counter() > deadline:
            break  # the solve's time is up: the turns simulated so far
        flags: list[tuple[tuple[bool, ...], ...] | None] = []
        angles: list[FloatArray | None] = []
        owner: list[int] = []
        for k, (obj, ps) in enumerate(zip(objs, poses, strict=True)):
            for pose in ps:
                owner.append(k)
                try:
                    grasp = simulate_grasp(hand, obj, _turned(pose, angle, about))
                except GraspSimulationError:
                    flags.append(None)
                    angles.append(None)
                    continue
                flags.append(grasp.torque_flags)
                angles.append(
                    np.concatenate([np.asarray(r, dtype=float) for r in grasp.joint_angles])
                )
        flat = _cluster(flags, angles, 2.0 * tol.angle + 1e-6)
        labels: list[list[str]] = [[] for _ in objs]
        for k, label in zip(owner, flat, strict=True):
            labels[k].append(label)
        params = {"angle": angle, "about_x": float(about[0]), "about_y": float(about[1])}
        out.append(("regrasp_rotated", params, labels))
    return out


def _turned(pose: Pose, angle: float, about: FloatArray) -> Pose:
    """``pose`` turned by ``angle`` about the palm-frame point ``about``."""
    c, s = math.cos(angle), math.sin(angle)
    x, y = pose.x - float(about[0]), pose.y - float(about[1])
    return Pose(
        float(about[0]) + c * x - s * y, float(about[1]) + s * x + c * y, pose.theta + angle
    )


def _cluster(
    flags: list[tuple[tuple[bool, ...], ...] | None],
    angles: list[FloatArray | None],
    tol: float,
) -> list[str]:
    """Outcome labels: readings with the same flags and angles within ``tol`` share one
    (in order, each joining the first group it matches)."""
    reps: list[tuple[tuple[tuple[bool, ...], ...], FloatArray]] = []
    labels = []
    for f, q in zip(flags, angles, strict=True):
        if f is None or q is None:
            labels.append("blocked")
            continue
        for k, (rf, rq) in enumerate(reps):
            if rf == f and float(np.max(np.abs(rq - q))) <= tol:
                labels.append(f"reading {k}")
                break
        else:
            reps.append((f, q))
            labels.append(f"reading {len(reps) - 1}")
    return labels
