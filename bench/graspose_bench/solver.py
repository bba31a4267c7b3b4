"""Solver benchmark: the paper's tables 3.1-3.8 on random determinate grasps.

Hands of 3, 5, 7 and 9 faces (palm + two fingers of 1-4 links) and objects of
4, 5, 8 and 9 vertices.  For each size: p50/p99 cold solve time on one core,
expanded nodes against the full tree, generated and verified poses, and recall
(noise-free: the true pose among the candidates or their families' ends; noisy: one of
those within 2 mm / 2 deg).  A naive baseline (dense (x, y, theta) sampling checked by the
same verifier) is timed at equal recall on a few grasps.

Run ``graspose bench solver`` (or ``python bench/solver.py``); ``--quick`` for
a smoke run.  Figures go to ``<out>/solver.json`` and ``<out>/solver.md``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspose.core.model import Candidate, GraspReading, Hand, ObjectModel, Pose, SolveOptions
from graspose.core.simulation.scenarios import (
    Scenario,
    noisy_reading,
    pose_equivalent,
    pose_error,
    random_scenario,
)
from graspose.core.solver.search import solve
from graspose.core.solver.verify import Tolerances, make_context, tolerances_for, verify_poses

SIZES = [(3, 4), (5, 5), (7, 8), (9, 9)]  # (hand faces, object vertices), like the paper's runs
#: sigma_min / sigma_max of the contact Jacobian from which a grasp counts as well conditioned
WELL_CONDITIONED = 0.05


def _pin_one_core() -> str:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        return "pinned to one core"
    except (AttributeError, OSError):
        return "not pinned"


def stood_for(candidate: Candidate) -> list[Pose]:
    """A candidate's pose and, for a family, its branches' ends (the poses it stands for)."""
    family = candidate.family
    return [candidate.pose, *(b.end for b in family.branches)] if family else [candidate.pose]


def _scenarios(rng: np.random.Generator, faces: int, vertices: int, n: int) -> list[Scenario]:
    links = (faces - 1) // 2
    out: list[Scenario] = []
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        # every fifth try on the palm (a three-face hand grasps determinately only there: a
        # count of kept grasps here left every later try off the palm, and the row with one)
        sc = random_scenario(
            rng, 2, links, vertices, convex=bool(tries % 2), on_palm=(tries % 5 == 0)
        )
        if sc.determinate:
            out.append(sc)
    return out


@dataclass
class SizeRow:
    faces: int
    vertices: int
    grasps: int
    p50_ms: float
    p99_ms: float
    max_ms: float
    expanded_nodes: float
    full_tree_paths: float
    generated_poses: float
    verified_poses: float
    candidates: float
    recall: float
    noisy_recall: float
    well_conditioned: float
    noisy_recall_well: float
    noisy_p50_ms: float
    incomplete: int


def bench_size(
    rng: np.random.Generator, faces: int, vertices: int, n: int, sigma: float
) -> SizeRow:
    scs = _scenarios(rng, faces, vertices, n)
    times, nodes, full, gen, ver, cands, found, incomplete = [], [], [], [], [], [], 0, 0
    for sc in scs:
        reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
        t0 = time.perf_counter()
        res = solve(sc.hand, [sc.obj], reading, SolveOptions())
        times.append((time.perf_counter() - t0) * 1000.0)
        st = res.stats
        nodes.append(st.expanded_nodes)
        full.append(st.full_tree_paths)
        gen.append(st.generated_poses)
        ver.append(st.verified_poses)
        cands.append(len(res.candidates))
        incomplete += not res.complete
        found += any(  # a candidate's pose, or a family's end (docs/solver.md, families)
            pose_equivalent(sc.obj, p, sc.pose, 1e-6) for c in res.candidates for p in stood_for(c)
        )
    noisy_times, noisy_found, well, well_found = [], 0, 0, 0
    for sc in scs:
        reading = noisy_reading(rng, sc, sigma)
        t0 = time.perf_counter()
        res = solve(sc.hand, [sc.obj], reading, SolveOptions(joint_noise=sigma))
        noisy_times.append((time.perf_counter() - t0) * 1000.0)
        good = any(  # a candidate's pose or a family's end, as for the exact recall
            d <= 0.002 and a <= math.radians(2)
            for d, a in (pose_error(p, sc.pose) for c in res.candidates for p in stood_for(c))
        )
        noisy_found += good
        if sc.conditioning >= WELL_CONDITIONED:
            well += 1
            well_found += good
    k = max(len(scs), 1)
    return SizeRow(
        faces=faces,
        vertices=vertices,
        grasps=len(scs),
        p50_ms=float(np.percentile(times, 50)),
        p99_ms=float(np.percentile(times, 99)),
        max_ms=float(np.max(times)),
        expanded_nodes=float(np.mean(nodes)),
        full_tree_paths=float(np.mean(full)),
        generated_poses=float(np.mean(gen)),
        verified_poses=float(np.mean(ver)),
        candidates=float(np.mean(cands)),
        recall=found / k,
        noisy_recall=noisy_found / k,
        well_conditioned=well / k,
        noisy_recall_well=well_found / max(well, 1),
        noisy_p50_ms=float(np.percentile(noisy_times, 50)),
        incomplete=incomplete,
    )


def naive_baseline(
    hand: Hand, obj: ObjectModel, reading: GraspReading, step: float, dtheta: float
) -> tuple[list[Pose], float, int]:
    """Dense sampling of (x, y, theta) over the hand's workspace, checked by the verifier.

    A sampled pose is off the true contact by up to half a cell, so the
    verifier's distance tolerance is widened to that (the only way sampling
    can accept anything).  Returns accepted poses, seconds and poses checked.
    """
    radius = float(np.max(np.linalg.norm(obj.vertex_array, axis=1)))
    reach = max(f.reach for f in hand.fingers)
    half = 0.5 * (hand.palm.end[0] - hand.palm.start[0]) + reach
    xs = np.arange(-half, half, step)
    ys = np.arange(0.0, reach + radius, step)
    ths = np.arange(-math.pi, math.pi, dtheta)
    slack = 0.5 * math.hypot(step, step) + radius * dtheta / 2
    base = tolerances_for(hand, 0.0)
    tol = Tolerances(
        distance=slack,
        angle=base.angle,
        direction=1.0,
        sigma=base.sigma,
        resolution=base.resolution,
    )
    ctx = make_context(hand, reading, tol)
    grid = np.stack(np.meshgrid(xs, ys, ths, indexing="ij"), axis=-1).reshape(-1, 3)
    accepted: list[Pose] = []
    t0 = time.perf_counter()
    for chunk in np.array_split(grid, max(1, grid.shape[0] // 4000)):
        ok = verify_poses(ctx, obj.vertex_array, chunk)
        accepted.extend(Pose(*map(float, p)) for p in chunk[ok])
    return accepted, time.perf_counter() - t0, int(grid.shape[0])


def bench_baseline(
    rng: np.random.Generator, n: int, steps: list[tuple[float, float]]
) -> dict[str, Any]:
    """Time the naive baseline on ``n`` grasps of the 5-face hand / 5-vertex object."""
    scs = _scenarios(rng, 5, 5, n)
    rows = []
    solver_ms = []
    for sc in scs:
        reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
        t0 = time.perf_counter()
        solve(sc.hand, [sc.obj], reading, SolveOptions())
        solver_ms.append((time.perf_counter() - t0) * 1000.0)
    for step, dth in steps:
        found, secs, checked = 0, [], 0
        for sc in scs:
            reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
            acc, sec, checked = naive_baseline(sc.hand, sc.obj, reading, step, dth)
            secs.append(sec)
            found += any(
                d <= 0.002 and a <= math.radians(2)
                for d, a in (pose_error(p, sc.pose) for p in acc)
            )
        rows.append(
            {
                "step_mm": step * 1000,
                "dtheta_deg": math.degrees(dth),
                "poses_checked": checked,
                "recall_2mm_2deg": found / max(len(scs), 1),
                "median_s": float(np.median(secs)),
            }
        )
    return {"grasps": len(scs), "solver_median_ms": float(np.median(solver_ms)), "grids": rows}


def run(quick: bool, out_dir: Path, seed: int = 2026) -> dict[str, Any]:
    pinned = _pin_one_core()
    rng = np.random.default_rng(seed)
    n = 8 if quick else 60
    sigma = 0.003
    rows = [bench_size(rng, faces, verts, n, sigma) for faces, verts in SIZES]
    steps = (
        [(0.004, math.radians(4))]
        if quick
        else [
            (0.004, math.radians(4)),
            (0.002, math.radians(2)),
        ]
    )
    baseline = bench_baseline(rng, 2 if quick else 4, steps)
    machine = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
        "affinity": pinned,
    }
    result = {
        "quick": quick,
        "seed": seed,
        "machine": machine,
        "sigma": sigma,
        "sizes": [r.__dict__ for r in rows],
        "baseline": baseline,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "solver.json").write_text(json.dumps(result, indent=2) + "\n")
    md = render_markdown(result)
    (out_dir / "solver.md").write_text(md)
    print(md)
    return result


def render_markdown(result: dict[str, Any]) -> str:
    lines = [
        "# Solver benchmark",
        "",
        f"Machine: {result['machine']}. Seed {result['seed']}"
        + (" (quick run)." if result["quick"] else "."),
        "",
        "| faces | vertices | grasps | p50 ms | p99 ms | max ms | expanded nodes | full tree paths"
        " | generated poses | verified poses | candidates | recall (exact) |"
        f" recall sigma={result['sigma']} (2 mm/2 deg) | well-conditioned share"
        " | recall sigma, well-conditioned | noisy p50 ms | incomplete |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["sizes"]:
        lines.append(
            f"| {r['faces']} | {r['vertices']} | {r['grasps']} | {r['p50_ms']:.1f} |"
            f" {r['p99_ms']:.1f} | {r['max_ms']:.1f} | {r['expanded_nodes']:.0f} |"
            f" {r['full_tree_paths']:.2e} | {r['generated_poses']:.0f} |"
            f" {r['verified_poses']:.1f} | {r['candidates']:.1f} | {100 * r['recall']:.1f} % |"
            f" {100 * r['noisy_recall']:.1f} % | {100 * r['well_conditioned']:.0f} % |"
            f" {100 * r['noisy_recall_well']:.1f} % |"
            f" {r['noisy_p50_ms']:.1f} | {r['incomplete']} |"
        )
    b = result["baseline"]
    lines += [
        "",
        f"Naive baseline (dense x, y, theta grid through the same verifier), 5 faces / 5 vertices,"
        f" {b['grasps']} grasps; solver median {b['solver_median_ms']:.1f} ms:",
        "",
        "| grid step | dtheta | poses checked | recall (2 mm/2 deg) | median s"
        " | slower than solver |",
        "|---|---|---|---|---|---|",
    ]
    for g in b["grids"]:
        ratio = 1000.0 * g["median_s"] / max(b["solver_median_ms"], 1e-9)
        lines.append(
            f"| {g['step_mm']:.1f} mm | {g['dtheta_deg']:.1f} deg | {g['poses_checked']} |"
            f" {100 * g['recall_2mm_2deg']:.0f} % | {g['median_s']:.2f} | {ratio:.0f}x |"
        )
    return "\n".join(lines) + "\n"
