"""The paper's chapter-3 simulations 1-8 (tables 3.1-3.8) and Utah-MIT trials, as cases.

``graspose experiments solver [--out DIR] [--quick] [--seed S]`` runs every case of
:data:`CASES` over many random placements and writes ``<out>/paper_solver.json`` and
``<out>/paper_solver.md``: the paper's row next to ours.

What a case is (the paper's figures are missing from the text, so the geometry is a guess,
stated here and in the markdown):

* The hand: a palm and two opposed fingers of equal link count
  (:func:`graspose.core.simulation.scenarios.random_hand`: palm 7-12 cm, fingers 9-14 cm),
  so that "finger segments (links), including the palm" (§3.5) is ``1 + 2 n``: the paper's
  two-, four-, six- and eight-jointed hands are 1, 2, 3 and 4 links per finger.
* The part: a random polygon (:func:`random_polygon`) with the paper's vertex count, convex
  and star-shaped in turn, at a random placement; the hand closes on it by move-until-contact
  (sequential, as the paper's simulator, §3.5).  A three-segment hand makes a determinate grasp
  only with the part resting on the palm (:func:`palm_share` measures that), so its cases
  place the part on the palm; the others put it on the palm on one try in five.
* Simulation 8 is simulation 7's case with a wider verification tolerance (the text: "more
  tolerance was allowed in the verification stage"); here a declared joint noise of 1e-3 rad.
* The Utah-MIT trials (§3.6; a thumb and a finger of three joints each, closing with a fixed
  torque on every joint at once): MuJoCo grasps (:mod:`graspose.physics`) of a two-finger,
  three-link hand, with sigma = 0.003 rad of joint noise added and declared (the engine's
  contacts are soft; the paper's hand had real sensors), answered with ``closing:
  simultaneous``.

The paper's interpretation tree (§3.4.2) has one level per object vertex and, at each node, one
child per finger segment plus a no-contact child: its "full tree paths" is
``sum_k (S + 1)^k`` (1,365 for 5 vertices and 3 segments, table 3.1).  :func:`paper_tree`
expands that tree breadth first with the vertex-pair test on every pair of a path's
assignments (two vertices on one segment: their distance at most the segment's length; on two
segments: a distance the two segments can span).  It leaves out the paper's range
propagation and vertex-triplet test, which only prune more: its expanded-node count is an upper
bound of what the paper's tree would expand on the same grasp.  Our own search is organised
otherwise (a table of contact hypotheses, vertex on a hand face and hand corner on a part
edge, then consistent pairs and triples), and counts its own nodes (``stats.expanded_nodes``).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.kinematics import hand_geometry
from graspose.core.geometry.planar import segment_segment_range, world_from_object
from graspose.core.model import GraspReading, Hand, ObjectModel, Pose, SolveOptions
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.simulation.scenarios import (
    conditioning,
    contact_jacobian,
    pose_equivalent,
    random_hand,
    random_polygon,
    random_scenario,
)
from graspose.core.solver.search import solve
from graspose_bench.solver import stood_for

#: Joint noise (rad) added to and declared with the MuJoCo grasps of the Utah-MIT trials.
PHYSICS_NOISE = 0.003
#: Expanded nodes past which :func:`paper_tree` stops counting (the count is then a floor).
TREE_CAP = 3_000_000


@dataclass(frozen=True)
class PaperRow:
    """One of the paper's tables 3.1-3.8 (None: not legible in the text)."""

    vertices: int
    segments: int
    expanded_nodes: int
    expanded_paths: int
    placement_paths: int
    full_tree_paths: int
    generated_poses: int
    verified_poses: int | None


@dataclass(frozen=True)
class PaperCase:
    name: str
    table: str
    links: int  # per finger (two fingers)
    vertices: int
    on_palm: bool
    joint_noise: float
    paper: PaperRow


CASES = (
    PaperCase("simulation 1", "3.1", 1, 5, True, 0.0, PaperRow(5, 3, 833, 584, 258, 1365, 16, 1)),
    PaperCase(
        "simulation 2", "3.2", 1, 8, True, 0.0, PaperRow(8, 3, 17643, 11776, 1664, 87381, 108, 3)
    ),
    PaperCase("simulation 3", "3.3", 1, 4, True, 0.0, PaperRow(4, 3, 211, 146, 46, 341, 4, 2)),
    PaperCase(
        "simulation 4", "3.4", 1, 8, True, 0.0, PaperRow(8, 3, 9121, 5776, 1066, 87381, 58, 2)
    ),
    # table 3.5's "verified poses" is not legible in the text; its prose and figure 3.21 show
    # one pose, the correct one
    PaperCase(
        "simulation 5", "3.5", 2, 5, False, 0.0, PaperRow(5, 5, 1381, 972, 360, 9331, 5, None)
    ),
    PaperCase(
        "simulation 6", "3.6", 3, 6, False, 0.0, PaperRow(6, 7, 7791, 5432, 1858, 299593, 32, 1)
    ),
    PaperCase(
        "simulation 7",
        "3.7",
        4,
        9,
        False,
        0.0,
        PaperRow(9, 9, 84844, 48406, 8746, 1111111111, 158, 2),
    ),
    PaperCase(
        "simulation 8",
        "3.8",
        4,
        9,
        False,
        1e-3,
        PaperRow(9, 9, 137871, 84717, 10485, 1111111111, 250, 5),
    ),
)

#: §3.6: trial 1 generated 17 placements and verified the correct one only; trial 2 verified
#: the correct pose and two symmetric ones, and its verifier removed six more.
UTAH_MIT = {
    "trial 1": {"generated_poses": 17, "verified_poses": 1},
    "trial 2": {"generated_poses": 9, "verified_poses": 3},
}


# ----------------------------------------------------------------------------- the tree


def segments_of(hand: Hand, joint_angles: Any) -> np.ndarray:
    """Each body's contact face (its face 0: the palm's top, a link's inner side), (S, 2, 2)."""
    corners = hand_geometry(hand, joint_angles).corners
    return np.stack([corners[:, 0], corners[:, 1]], axis=1)


def pair_table(segments: np.ndarray, vertices: np.ndarray, slack: float = 1e-9) -> np.ndarray:
    """``ok[i, j, s, t]``: vertices ``i`` and ``j`` may lie on segments ``s`` and ``t``."""
    n_s, n_v = segments.shape[0], vertices.shape[0]
    dist = np.linalg.norm(vertices[:, None] - vertices[None], axis=-1)
    # two segments: the distances their points span; one segment: up to its length
    lo, hi = segment_segment_range(
        segments[:, None, 0], segments[:, None, 1], segments[None, :, 0], segments[None, :, 1]
    )
    same = np.arange(n_s)
    lo[same, same] = 0.0
    hi[same, same] = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=-1)
    d = dist[:, :, None, None]
    ok = (d >= lo[None, None] - slack) & (d <= hi[None, None] + slack)
    ok[np.arange(n_v), np.arange(n_v)] = False  # one vertex is not a pair
    return np.asarray(ok, dtype=bool)


@dataclass
class TreeCounts:
    expanded_nodes: int  # nodes examined (children tested), the root included
    expanded_paths: int  # nodes that passed the tests
    placement_paths: int  # passed nodes with at least three assignments
    full_tree_paths: int
    capped: bool


def paper_tree(segments: np.ndarray, vertices: np.ndarray, cap: int = TREE_CAP) -> TreeCounts:
    """Expand the paper's interpretation tree breadth first with the vertex-pair test.

    Parameters
    ----------
    segments : ndarray, shape (S, 2, 2)
        The hand's finger segments, palm included (palm frame).
    vertices : ndarray, shape (V, 2)
        The object's vertices (object frame: only their distances matter).
    cap : int
        Stop after this many expanded nodes (``capped`` then says the counts are floors).
    """
    n_s, n_v = segments.shape[0], vertices.shape[0]
    ok = pair_table(segments, vertices)
    full = sum((n_s + 1) ** k for k in range(n_v + 1))
    level = np.zeros((1, 0), dtype=np.int8)  # the root: no vertex assigned
    expanded, passed, placements = 1, 1, 0
    for k in range(n_v):
        children = []
        for s in range(-1, n_s):
            expanded += level.shape[0]
            keep = np.ones(level.shape[0], dtype=bool)
            if s >= 0:
                for j in range(k):
                    a = level[:, j]
                    keep &= (a < 0) | ok[j, k, np.maximum(a, 0), s]
            kept = level[keep]
            children.append(np.concatenate([kept, np.full((kept.shape[0], 1), s, np.int8)], 1))
        level = np.concatenate(children)
        passed += level.shape[0]
        placements += int(np.count_nonzero((level >= 0).sum(axis=1) >= 3))
        if expanded >= cap:
            return TreeCounts(expanded, passed, placements, full, True)
    return TreeCounts(expanded, passed, placements, full, False)


# ----------------------------------------------------------------------------- one case


def _grasps(rng: np.random.Generator, case: PaperCase, n: int) -> list[Any]:
    out: list[Any] = []
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        on_palm = case.on_palm or tries % 5 == 0
        sc = random_scenario(
            rng, 2, case.links, case.vertices, convex=bool(tries % 2), on_palm=on_palm
        )
        if sc.determinate:
            out.append(sc)
    return out


def run_case(rng: np.random.Generator, case: PaperCase, n: int) -> dict[str, Any]:
    """Our figures for one case over ``n`` random determinate grasps (medians and shares)."""
    rows: list[dict[str, Any]] = []
    for sc in _grasps(rng, case, n):
        reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
        options = SolveOptions(mode="exact", joint_noise=case.joint_noise)
        t0 = time.perf_counter()
        res = solve(sc.hand, [sc.obj], reading, options)
        ms = 1e3 * (time.perf_counter() - t0)
        tree = paper_tree(segments_of(sc.hand, sc.grasp.joint_angles), sc.obj.vertex_array)
        tol = 1e-6 if case.joint_noise == 0 else 2e-3
        found = [
            any(pose_equivalent(sc.obj, p, sc.pose, tol) for p in stood_for(c))
            for c in res.candidates
        ]
        on_palm: dict[str, Any] = {}
        if sc.grasp.palm_contact:  # the part rests on the palm: said so, as the paper assumes
            told = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags, palm_contact=True)
            palm = solve(sc.hand, [sc.obj], told, options)
            on_palm = {
                "verified_poses": palm.stats.verified_poses,
                "isolated": sum(c.family is None for c in palm.candidates),
                "families": sum(c.family is not None for c in palm.candidates),
                "recall": any(
                    pose_equivalent(sc.obj, p, sc.pose, tol)
                    for c in palm.candidates
                    for p in stood_for(c)
                ),
            }
        rows.append(
            {
                "on_palm_told": on_palm,
                "paper_tree": asdict(tree),
                "expanded_nodes": res.stats.expanded_nodes,
                "generated_poses": res.stats.generated_poses,
                "verified_poses": res.stats.verified_poses,
                "candidates": len(res.candidates),
                "isolated": sum(c.family is None for c in res.candidates),
                "families": sum(c.family is not None for c in res.candidates),
                "determinate": res.determinate,
                "recall": any(found),
                "recall_own_pose": any(
                    pose_equivalent(sc.obj, c.pose, sc.pose, tol) for c in res.candidates
                ),
                "solve_ms": ms,
            }
        )
    return {"case": asdict(case), "grasps": len(rows), "rows": rows, "summary": _summary(rows)}


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def med(key: str) -> float | None:
        return _median([float(r[key]) for r in rows])

    def share(key: str) -> float | None:
        return sum(bool(r[key]) for r in rows) / len(rows) if rows else None

    told = [r["on_palm_told"] for r in rows if r["on_palm_told"]]
    return {
        "on_palm_told": {
            "grasps": len(told),
            "verified_poses": _median([t["verified_poses"] for t in told]),
            "isolated": _median([t["isolated"] for t in told]),
            "families": _median([t["families"] for t in told]),
            "recall": sum(t["recall"] for t in told) / len(told) if told else None,
        },
        "paper_tree_expanded_nodes": _median([r["paper_tree"]["expanded_nodes"] for r in rows]),
        "paper_tree_expanded_paths": _median([r["paper_tree"]["expanded_paths"] for r in rows]),
        "paper_tree_placement_paths": _median([r["paper_tree"]["placement_paths"] for r in rows]),
        "paper_tree_capped": sum(r["paper_tree"]["capped"] for r in rows),
        "full_tree_paths": rows[0]["paper_tree"]["full_tree_paths"] if rows else None,
        "expanded_nodes": med("expanded_nodes"),
        "generated_poses": med("generated_poses"),
        "verified_poses": med("verified_poses"),
        "candidates": med("candidates"),
        "isolated": med("isolated"),
        "families": med("families"),
        "determinate": share("determinate"),
        "recall": share("recall"),
        "recall_own_pose": share("recall_own_pose"),
        "solve_ms_p50": med("solve_ms"),
    }


# ----------------------------------------------------------------------------- explanations


def palm_share(rng: np.random.Generator, tries: int) -> dict[str, int]:
    """Determinate grasps of a three-segment hand (one link per finger) in ``tries`` tries with
    the part on the palm and in as many off it."""
    out = {"tries": tries}
    for on_palm in (True, False):
        out["on_palm" if on_palm else "off_palm"] = sum(
            random_scenario(rng, 2, 1, 5, convex=bool(k % 2), on_palm=on_palm).determinate
            for k in range(tries)
        )
    return out


def _palm_grasp(
    rng: np.random.Generator, hand: Hand, n_vertices: int, radius: float
) -> tuple[ObjectModel, Pose, Any] | None:
    """A part of about ``radius`` resting on the palm, closed on; None if the hand misses it."""
    verts = random_polygon(rng, n_vertices, radius, True)
    obj = ObjectModel(id="part", vertices=tuple((float(x), float(y)) for x, y in verts))
    theta = float(rng.uniform(-math.pi, math.pi))
    rot = world_from_object(verts, np.array([0.0, 0.0, theta]))
    palm_w = hand.palm.end[0] - hand.palm.start[0]
    pose = Pose(float(rng.uniform(-0.1, 0.1)) * palm_w, float(-rot[:, 1].min()), theta)
    try:
        grasp = simulate_grasp(hand, obj, pose)
    except GraspSimulationError:
        return None
    if not all(flag is True for row in grasp.torque_flags for flag in row):
        return None  # a finger missed the part: the paper's grasps have both on it
    if conditioning(contact_jacobian(hand, grasp, obj, pose)) <= 1e-6:
        return None  # not determinate (as random_scenario judges it)
    return obj, pose, grasp


def size_sweep(rng: np.random.Generator, n: int, ratios: tuple[float, ...]) -> list[dict[str, Any]]:
    """Three-segment hands on five-vertex parts of ``ratio`` x the palm's width resting on
    the palm: median verified poses, isolated candidates and families, per ratio."""
    out = []
    for ratio in ratios:
        rows: list[dict[str, Any]] = []
        tries = 0
        while len(rows) < n and tries < 40 * n:
            tries += 1
            hand = random_hand(rng, 2, 1)
            palm_w = hand.palm.end[0] - hand.palm.start[0]
            got = _palm_grasp(rng, hand, 5, ratio * palm_w)
            if got is None:
                continue
            obj, pose, grasp = got
            reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
            res = solve(hand, [obj], reading, SolveOptions(mode="exact"))
            rows.append(
                {
                    "verified_poses": res.stats.verified_poses,
                    "isolated": sum(c.family is None for c in res.candidates),
                    "families": sum(c.family is not None for c in res.candidates),
                    "recall": any(
                        pose_equivalent(obj, p, pose, 1e-6)
                        for c in res.candidates
                        for p in stood_for(c)
                    ),
                }
            )
        out.append(
            {
                "ratio": ratio,
                "grasps": len(rows),
                "verified_poses": _median([r["verified_poses"] for r in rows]),
                "isolated": _median([r["isolated"] for r in rows]),
                "families": _median([r["families"] for r in rows]),
                "recall": sum(r["recall"] for r in rows) / len(rows) if rows else None,
            }
        )
    return out


def utah_mit(rng: np.random.Generator, n: int) -> dict[str, Any]:
    """MuJoCo grasps of a two-finger, three-link hand, every joint closing at once."""
    try:
        from graspose.physics.scenarios import random_physics_grasps
    except ImportError as exc:  # the physics extra is not installed
        return {"skipped": f"needs graspose[physics] ({exc})"}
    from graspose.wire_json import parse_pose_request

    # the engine's contacts are soft and the paper's hand had real sensors: joint noise
    # sigma = 0.003 rad added and declared, as bench/real_grasps.py does for MuJoCo grasps
    made = random_physics_grasps(
        rng, n, joint_noise=PHYSICS_NOISE, fingers=(2, 2), links=(3, 3), n_vertices=(4, 6)
    )
    rows = []
    for sc in made.scenarios:
        request = parse_pose_request(sc.grasp.request)
        options = SolveOptions(mode="exact", joint_noise=PHYSICS_NOISE, closing="simultaneous")
        res = solve(request.hand, request.objects, request.reading, options)
        truth = sc.grasp.final_pose
        rows.append(
            {
                "generated_poses": res.stats.generated_poses,
                "verified_poses": res.stats.verified_poses,
                "candidates": len(res.candidates),
                "recall": any(
                    math.hypot(p.x - truth.x, p.y - truth.y) <= 0.002
                    and abs((p.theta - truth.theta + math.pi) % (2 * math.pi) - math.pi)
                    <= math.radians(2)
                    for c in res.candidates
                    for p in stood_for(c)
                ),
            }
        )
    return {
        "grasps": len(rows),
        "generated_poses": _median([r["generated_poses"] for r in rows]),
        "verified_poses": _median([r["verified_poses"] for r in rows]),
        "candidates": _median([r["candidates"] for r in rows]),
        "recall": sum(r["recall"] for r in rows) / len(rows) if rows else None,
    }


# ----------------------------------------------------------------------------- the run


def run(quick: bool, out_dir: Path, seed: int = 2026) -> dict[str, Any]:
    """Every case, the explanations, and the files; returns what it wrote to the JSON."""
    rng = np.random.default_rng(seed)
    n = 3 if quick else 20
    t0 = time.perf_counter()
    cases = [run_case(rng, case, n) for case in CASES]
    result = {
        "command": "graspose experiments solver" + (" --quick" if quick else ""),
        "seed": seed,
        "quick": quick,
        "machine": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
        },
        "cases": cases,
        "palm_share": palm_share(rng, 10 if quick else 60),
        "size_sweep": size_sweep(rng, 3 if quick else 20, (0.15, 0.25, 0.35, 0.45)),
        "utah_mit": {"paper": UTAH_MIT, "ours": utah_mit(rng, 2 if quick else 10)},
    }
    result["wall_s"] = time.perf_counter() - t0
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "paper_solver.json").write_text(json.dumps(result, indent=1) + "\n")
    md = markdown(result)
    (out_dir / "paper_solver.md").write_text(md)
    return result


def _f(value: Any, digits: int = 0) -> str:
    if value is None:
        return "—"
    if isinstance(value, float) and not value.is_integer():
        return f"{value:,.{digits}f}" if digits else f"{value:,.1f}"
    return f"{int(value):,}"


def _pc(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.0f} %"


def markdown(result: dict[str, Any]) -> str:
    """The side-by-side tables."""
    lines = [
        "# The paper's simulations 1-8 (tables 3.1-3.8), side by side",
        "",
        f"`{result['command']}` (seed {result['seed']}); medians over each case's grasps "
        "(ours: random geometry to the paper's sizes, see `bench/graspose_bench/"
        "paper_solver.py`). 'Paper tree' is the paper's interpretation tree expanded with the "
        "vertex-pair test alone (no range propagation or triplet test): an upper bound of its "
        "count.",
        "",
        "| case | V x S | grasps | expanded nodes: paper / paper tree / ours | expanded paths: "
        "paper / paper tree | placement paths: paper / paper tree | full tree paths | generated"
        " poses: paper / ours | verified poses: paper / ours | answers: isolated + families |"
        " determinate | recall | solve p50 ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in result["cases"]:
        p, s = c["case"]["paper"], c["summary"]
        capped = f" ({s['paper_tree_capped']} capped)" if s["paper_tree_capped"] else ""
        lines.append(
            f"| {c['case']['name']} (table {c['case']['table']}) | {p['vertices']} x "
            f"{p['segments']} | {c['grasps']} | {_f(p['expanded_nodes'])} / "
            f"{_f(s['paper_tree_expanded_nodes'])}{capped} / {_f(s['expanded_nodes'])} | "
            f"{_f(p['expanded_paths'])} / {_f(s['paper_tree_expanded_paths'])} | "
            f"{_f(p['placement_paths'])} / {_f(s['paper_tree_placement_paths'])} | "
            f"{_f(p['full_tree_paths'])} (ours {_f(s['full_tree_paths'])}) | "
            f"{_f(p['generated_poses'])} / {_f(s['generated_poses'])} | "
            f"{_f(p['verified_poses'])} / {_f(s['verified_poses'])} | "
            f"{_f(s['isolated'])} + {_f(s['families'])} | {_pc(s['determinate'])} | "
            f"{_pc(s['recall'])} (own pose {_pc(s['recall_own_pose'])}) | "
            f"{_f(s['solve_ms_p50'], 1)} |"
        )
    lines += [
        "",
        "## The part on the palm, told (`palm_contact: true`)",
        "",
        "The paper assumes the part is in static equilibrium (§3.3). Held by a three-segment "
        "hand it must rest on the palm, but the joint angles and flags alone do not say so: a "
        "part lifted off the palm and held by the two links is consistent with them, so each "
        "answer is a family (the part sliding between the links, its ends where it touches the "
        "palm). The same grasps with the reading's `palm_contact: true`:",
        "",
        "| case | grasps on the palm | verified poses: paper / ours, not told / ours, told | "
        "answers told: isolated + families | recall told |",
        "|---|---|---|---|---|",
    ]
    for c in result["cases"]:
        p, s, t = c["case"]["paper"], c["summary"], c["summary"]["on_palm_told"]
        if not t["grasps"]:
            continue
        lines.append(
            f"| {c['case']['name']} | {t['grasps']} | {_f(p['verified_poses'])} / "
            f"{_f(s['verified_poses'])} / {_f(t['verified_poses'])} | {_f(t['isolated'])} + "
            f"{_f(t['families'])} | {_pc(t['recall'])} |"
        )
    ps = result["palm_share"]
    lines += [
        "",
        "Table 3.5's verified count is not legible in the text; its prose and figure 3.21 show "
        "one pose. Simulation 8 is simulation 7's case with joint_noise 1e-3 rad declared (the "
        "text: more verification tolerance).",
        "",
        f"Three-segment hands make determinate grasps with the part on the palm: "
        f"{ps['on_palm']} of {ps['tries']} tries on the palm, {ps['off_palm']} of {ps['tries']} "
        "off it.",
        "",
        "## Three-segment hands: verified poses by part size",
        "",
        "Five-vertex convex parts resting on the palm, both single-link fingers on the part.",
        "",
        "| part size / palm width | grasps | verified poses | answers: isolated + families "
        "| recall |",
        "|---|---|---|---|---|",
    ]
    for r in result["size_sweep"]:
        lines.append(
            f"| {r['ratio']:.2f} | {r['grasps']} | {_f(r['verified_poses'])} | "
            f"{_f(r['isolated'])} + {_f(r['families'])} | {_pc(r['recall'])} |"
        )
    u = result["utah_mit"]
    ours = u["ours"]
    lines += ["", "## Utah-MIT trials (§3.6): thumb and finger of three joints, all at once", ""]
    if "skipped" in ours:
        lines.append(f"Skipped: {ours['skipped']}.")
    else:
        lines += [
            f"MuJoCo grasps, joint noise {PHYSICS_NOISE} rad added and declared.",
            "",
            "| | grasps | generated poses | verified poses | answers | recall (2 mm / 2 deg) |",
            "|---|---|---|---|---|---|",
            f"| paper, trial 1 | 1 | {u['paper']['trial 1']['generated_poses']} | "
            f"{u['paper']['trial 1']['verified_poses']} | | |",
            f"| paper, trial 2 | 1 | {u['paper']['trial 2']['generated_poses']} | "
            f"{u['paper']['trial 2']['verified_poses']} | | |",
            f"| ours (MuJoCo, `closing: simultaneous`) | {ours['grasps']} | "
            f"{_f(ours['generated_poses'])} | {_f(ours['verified_poses'])} | "
            f"{_f(ours['candidates'])} | {_pc(ours['recall'])} |",
        ]
    lines += ["", f"Wall time {result['wall_s']:.0f} s.", ""]
    return "\n".join(lines)
