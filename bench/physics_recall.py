"""Recall on grasps closed by a physics engine (target: >= 97 % within 2 mm / 2 deg).

Run ``python bench/physics_recall.py [--n 200] [--seed 2026] [--out FILE] [--omit-closing]
[--faces auto|inner|all] [--contact-sensing]``
(needs ``graspose[physics]``).  Writes ``bench/results/physics_recall.json`` by default and
prints a summary.

Each grasp comes from :func:`graspose.physics.scenarios.random_physics_grasps`: MuJoCo closes
every joint of a random 2-3 finger hand at once under a torque limit, the part slides and turns
(friction 0.2-0.8), and the engine's final joint angles plus Gaussian noise sigma (0.003 rad by
default, declared in ``options.joint_noise``) and its torque flags make the request body, with
``options.closing: "simultaneous"``.  Each body is answered by ``graspose.cli.solve_request``,
the CLI's own path (``graspose solve``).

* **Determinate**: the engine's final contacts give three independent constraints on the
  part's pose: rows ``[n_x, n_y, (r x n) / hand size]`` (``n`` the contact normal, ``r`` the
  contact point from the part's origin) with smallest / largest singular value above
  :data:`graspose.physics.mujoco_grasp.DETERMINATE_COND`.
* **Recall**: some candidate is within 2 mm (origin) and 2 deg (theta compared modulo 2 pi) of
  the engine's final pose, or places the part's vertices on the same point set within 2 mm (a
  symmetric part; random parts never are, so the pose test decides in practice).
* ``--omit-closing`` drops ``options.closing`` (for a solver that does not know it yet: it
  then verifies the grasp as a sequential one, and recall is expected to be low).
* ``--contact-sensing`` also sends the engine's final link and palm contact flags
  (``link_contacts``, ``palm_contact``), as a hand with contact sensors would.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
from report import mujoco_version

from graspose.cli import solve_request
from graspose.core.errors import GrasposeError
from graspose.core.geometry.planar import world_from_object
from graspose.core.model import ObjectModel, Pose
from graspose.physics.mujoco_grasp import conditioning, contact_jacobian, is_determinate
from graspose.physics.scenarios import PhysicsScenario, random_physics_grasps

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "physics_recall.json"
POS_TOL = 0.002
ANG_TOL = math.radians(2.0)


def matches(obj: ObjectModel, truth: Pose, cand: dict[str, float]) -> bool:
    """Whether a candidate pose is the truth (pose test, or the same placed vertex set)."""
    dx = math.hypot(cand["x"] - truth.x, cand["y"] - truth.y)
    dth = abs((cand["theta"] - truth.theta + math.pi) % (2 * math.pi) - math.pi)
    if dx <= POS_TOL and dth <= ANG_TOL:
        return True
    pa = world_from_object(obj.vertex_array, truth.as_array())
    pb = world_from_object(obj.vertex_array, np.array([cand["x"], cand["y"], cand["theta"]]))
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    return bool(d.min(axis=1).max() <= POS_TOL and d.min(axis=0).max() <= POS_TOL)


def best_error(truth: Pose, cands: list[dict[str, Any]]) -> tuple[float, float] | None:
    """Translation (m) and angle (rad) error of the candidate nearest the truth."""
    best: tuple[float, float] | None = None
    for c in cands:
        p = c["pose"]
        dx = math.hypot(p["x"] - truth.x, p["y"] - truth.y)
        dth = abs((p["theta"] - truth.theta + math.pi) % (2 * math.pi) - math.pi)
        if best is None or dx / POS_TOL + dth / ANG_TOL < best[0] / POS_TOL + best[1] / ANG_TOL:
            best = (dx, dth)
    return best


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def evaluate(
    sc: PhysicsScenario, omit_closing: bool, faces: str = "auto", sensing: bool = False
) -> dict[str, Any]:
    """Solve one grasp's request body and compare with the engine's final pose."""
    body = copy.deepcopy(sc.grasp.request)
    body["options"]["faces"] = faces
    if omit_closing:
        body["options"].pop("closing", None)
    if sensing:
        body["link_contacts"], body["palm_contact"] = sc.grasp.contact_flags()
    truth = sc.grasp.final_pose
    row: dict[str, Any] = {
        "fingers": len(sc.hand.fingers),
        "links": [f.n_joints for f in sc.hand.fingers],
        "vertices": len(sc.obj.vertices),
        "friction": sc.friction,
        "slide": sc.grasp.slide,
        "turn": sc.grasp.turn,
        "contacts": len(sc.grasp.contacts),
        "final_penetration": sc.grasp.final_penetration,
        "determinate": is_determinate(sc.grasp, sc.hand),
        "conditioning": conditioning(contact_jacobian(sc.grasp, sc.hand.scale)),
    }
    t0 = time.perf_counter()
    try:
        response = solve_request(body)
    except GrasposeError as exc:
        row.update(error=str(exc), solve_ms=1e3 * (time.perf_counter() - t0), found=False)
        return row
    row["solve_ms"] = 1e3 * (time.perf_counter() - t0)
    cands = response.get("candidates", [])
    row["candidates"] = len(cands)
    row["complete"] = bool(response.get("complete", True))
    row["found"] = any(matches(sc.obj, truth, c["pose"]) for c in cands)
    row["rank"] = next((i for i, c in enumerate(cands) if matches(sc.obj, truth, c["pose"])), None)
    err = best_error(truth, cands)
    row["best_error"] = None if err is None else {"m": err[0], "rad": err[1]}
    return row


def run(
    n: int,
    seed: int,
    sigma: float,
    omit_closing: bool,
    faces: str = "auto",
    sensing: bool = False,
) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    gen = random_physics_grasps(rng, n, joint_noise=sigma)
    gen_s = time.perf_counter() - t0
    rows = [evaluate(sc, omit_closing, faces, sensing) for sc in gen.scenarios]
    found = [r for r in rows if r["found"]]
    det = [r for r in rows if r["determinate"]]
    errors = [r for r in rows if "error" in r]
    sim_times = gen.wall_times
    kept = gen.scenarios
    out: dict[str, Any] = {
        "seed": seed,
        "sigma": sigma,
        "closing": None if omit_closing else "simultaneous",
        "faces": faces,
        "contact_sensing": sensing,
        "machine": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "mujoco": mujoco_version(),
        },
        "recall_rule": "some candidate within 2 mm and 2 deg (theta mod 2 pi), or the same "
        "placed vertex set within 2 mm",
        "grasps": len(rows),
        "attempts": gen.attempts,
        "rejected": dict(gen.rejected),
        "determinate": len(det),
        "recall": len(found) / len(rows) if rows else None,
        "recall_determinate": (sum(r["found"] for r in det) / len(det)) if det else None,
        "top1": (sum(r.get("rank") == 0 for r in rows) / len(rows)) if rows else None,
        "solver_errors": len(errors),
        "solver_error_example": errors[0]["error"] if errors else None,
        "incomplete": sum(not r.get("complete", True) for r in rows),
        "candidates_median": _pct([r["candidates"] for r in rows if "candidates" in r], 50),
        "candidates_p90": _pct([r["candidates"] for r in rows if "candidates" in r], 90),
        "no_candidate": sum(r.get("candidates", 0) == 0 for r in rows),
        "solve_ms_p50": _pct([r["solve_ms"] for r in rows], 50),
        "solve_ms_p99": _pct([r["solve_ms"] for r in rows], 99),
        "slide_m": {
            "p50": _pct([r["slide"] for r in rows], 50),
            "p90": _pct([r["slide"] for r in rows], 90),
            "max": max((r["slide"] for r in rows), default=None),
        },
        "turn_rad": {
            "p50": _pct([r["turn"] for r in rows], 50),
            "p90": _pct([r["turn"] for r in rows], 90),
            "max": max((r["turn"] for r in rows), default=None),
        },
        "simulation": {
            "generate_s": gen_s,
            "wall_s_p50": _pct(sim_times, 50),
            "wall_s_p90": _pct(sim_times, 90),
            "wall_s_max": max(sim_times, default=None),
            "sim_s_p50": _pct([sc.grasp.sim_time for sc in kept], 50),
            "final_penetration_m_p50": _pct([sc.grasp.final_penetration for sc in kept], 50),
            "final_penetration_m_max": max(
                (sc.grasp.final_penetration for sc in kept), default=None
            ),
            "max_penetration_m_max": max((sc.grasp.max_penetration for sc in kept), default=None),
        },
        "misses": [dict(index=i, **r) for i, r in enumerate(rows) if not r["found"]][:20],
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=200, help="grasps to keep")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--noise", type=float, default=0.003, help="joint noise sigma (rad)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument(
        "--omit-closing", action="store_true", help="send no options.closing (older solver)"
    )
    parser.add_argument(
        "--faces", choices=("auto", "inner", "all"), default="auto", help="options.faces"
    )
    parser.add_argument(
        "--contact-sensing",
        action="store_true",
        help="also send the engine's final link and palm contact flags",
    )
    args = parser.parse_args()
    out = run(args.n, args.seed, args.noise, args.omit_closing, args.faces, args.contact_sensing)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    sim = out["simulation"]
    print(
        f"physics grasps {out['grasps']} (of {out['attempts']} attempts; rejected "
        f"{out['rejected']}), closing {out['closing']}, sigma {out['sigma']}, contact "
        f"sensing {out['contact_sensing']}"
    )
    print(
        f"determinate {out['determinate']}  recall {_fmt(out['recall'])}  "
        f"recall (determinate) {_fmt(out['recall_determinate'])}  top-1 {_fmt(out['top1'])}  "
        f"solver errors {out['solver_errors']}  no candidate {out['no_candidate']}"
    )
    print(
        f"candidates median {out['candidates_median']} p90 {out['candidates_p90']}  "
        f"solve p50 {_fmt(out['solve_ms_p50'])} ms p99 {_fmt(out['solve_ms_p99'])} ms"
    )
    print(
        f"slide p50 {_fmt(out['slide_m']['p50'], 1e3)} mm p90 {_fmt(out['slide_m']['p90'], 1e3)}"
        f" mm max {_fmt(out['slide_m']['max'], 1e3)} mm; turn p50 "
        f"{_fmt(out['turn_rad']['p50'])} rad"
    )
    print(
        f"simulation wall p50 {_fmt(sim['wall_s_p50'], 1e3)} ms p90 "
        f"{_fmt(sim['wall_s_p90'], 1e3)} ms max {_fmt(sim['wall_s_max'], 1e3)} ms; final "
        f"penetration p50 {sim['final_penetration_m_p50']:.1e} m max "
        f"{sim['final_penetration_m_max']:.1e} m"
    )
    print(f"wrote {args.out}")


def _fmt(value: float | None, scale: float = 1.0) -> str:
    return "-" if value is None else f"{value * scale:.3g}"


if __name__ == "__main__":
    main()
