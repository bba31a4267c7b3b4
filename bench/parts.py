"""3-D parts: recall, the right face first, and solve time per number of stable faces.

Run ``python bench/parts.py [--grasps 8] [--seed 2026] [--hand thumb_finger] [--out FILE]``.
Writes ``bench/results/parts.json`` by default and prints a table.

For each example mesh (``examples/meshes/*.stl``) and each of its stable faces, poses are drawn
(x in +-10 mm, y 30-50 mm, theta uniform) until ``--grasps`` of them give a move-until-contact
grasp with at least three contacts (fewer leave a family of poses, whose inside is no
candidate's own pose). Each grasp is solved as a request with the whole mesh, one planar
problem per stable face, at ``joint_noise`` 0 and at sigma = 0.003 (seeded Gaussian noise on
the joint angles). Reported per mesh:

- recall: some candidate (or a family branch end) puts every mesh vertex within 1e-6 m of
  the truth at noise 0; at sigma 0.003 within 2 mm plus 2 deg times the vertex's distance
  from the part's centre (the 3-D form of the suite's "2 mm / 2 deg"); vertex sets are
  compared, so symmetric images count;
- right face first: ``candidates[0]`` rests on the true face, or on one placing the part on
  the same points;
- truth first: ``candidates[0]`` is the truth (the recall rule);
- solve time (in process, one core), and the same grasp solved on the true face's slice
  alone as a planar part, so the cost of solving every face shows against one.
"""

from __future__ import annotations

import argparse
import base64
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from report import finish, invocation, machine, pct, source

from graspose.core.errors import GraspSimulationError
from graspose.core.geometry.frames import palm_from_mesh
from graspose.core.model import Candidate, Pose, PoseRequest
from graspose.core.simulation.grasp import simulate_grasp
from graspose.core.solid.mesh import MeshPart
from graspose.core.solver.faces import planar_part_of
from graspose.core.solver.search import solve
from graspose.wire_json import (
    grasp_to_dict,
    object_to_dict,
    parse_pose_request,
    parse_simulate_request,
    part_from_dict,
)

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT / "examples" / "meshes"
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "parts.json"
NOISE = 0.003
EXACT_TOL = 1e-6
NOISY_TOL = 0.002
NOISY_TURN = np.radians(2.0)


def placed(part: MeshPart, pose: Pose, obj: Any) -> np.ndarray[Any, Any]:
    m = palm_from_mesh(pose, obj.section)
    out: np.ndarray[Any, Any] = part.vertices @ m[:3, :3].T + m[:3, 3]
    return out


def same_points(a: np.ndarray[Any, Any], b: np.ndarray[Any, Any], tol: float) -> bool:
    """Whether the vertex sets ``a`` and ``b`` (N, 3) match within ``tol`` (m) plus, under
    noise, ``NOISY_TURN`` rad times each vertex's distance from the part's centre: the 3-D
    form of the planar "within 2 mm / 2 deg"."""
    turn = NOISY_TURN if tol >= NOISY_TOL else 0.0
    slack = tol + turn * np.linalg.norm(b - b.mean(axis=0), axis=1)
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return bool(np.all(d.min(axis=0) <= slack) and np.all(d.min(axis=1) <= slack.max()))


def stands_for(
    c: Candidate, req: PoseRequest, part: MeshPart, truth: np.ndarray[Any, Any], tol: float
) -> bool:
    obj = planar_part_of(c, req.objects)
    assert obj is not None and obj.section is not None
    poses = [c.pose] + ([b.end for b in c.family.branches] if c.family else [])
    return any(same_points(placed(part, p, obj), truth, tol) for p in poses)


def run(args: argparse.Namespace) -> dict[str, Any]:
    hand = json.loads((ROOT / "examples" / "hands" / f"{args.hand}.json").read_text())
    rng = np.random.default_rng(args.seed)
    meshes: dict[str, Any] = {}
    for path in sorted(MESHES.glob("*.stl")):
        name = path.stem
        wire = {
            "id": name,
            "mesh": {"format": "stl", "data": base64.b64encode(path.read_bytes()).decode()},
        }
        part = part_from_dict(wire, "object")
        assert isinstance(part, MeshPart)
        rows: dict[str, list[Any]] = {
            k: []
            for k in (
                "recall_0",
                "recall_noisy",
                "face_first_0",
                "face_first_noisy",
                "truth_first_0",
                "truth_first_noisy",
                "ms_all",
                "ms_one",
                "ms_noisy",
                "candidates_0",
            )
        }
        for face in part.faces:
            found = tries = 0
            while found < args.grasps and tries < 40 * args.grasps:
                tries += 1
                pose = {
                    "x": float(rng.uniform(-0.01, 0.01)),
                    "y": float(rng.uniform(0.03, 0.05)),
                    "theta": float(rng.uniform(-np.pi, np.pi)),
                }
                sim = parse_simulate_request(
                    {"hand": hand, "object": wire, "pose": pose, "face": face.index}
                )
                try:
                    grasp = grasp_to_dict(simulate_grasp(sim.hand, sim.obj, sim.pose))
                except GraspSimulationError:
                    continue
                if len(grasp["contacts"]) < 3:
                    continue
                found += 1
                truth = placed(part, sim.pose, sim.obj)
                # every face at once, exact
                body = {
                    "hand": hand,
                    "objects": [wire],
                    "joint_angles": grasp["joint_angles"],
                    "torque_flags": grasp["torque_flags"],
                    "options": {"mode": "exact"},
                }
                req = parse_pose_request(body)
                t0 = time.perf_counter()
                result = solve(req.hand, req.objects, req.reading, req.options)
                rows["ms_all"].append((time.perf_counter() - t0) * 1000.0)
                _score(rows, "0", result.candidates, req, part, truth, EXACT_TOL)
                rows["candidates_0"].append(len(result.candidates))
                # the true face's slice alone, as a planar part
                alone = {**body, "objects": [object_to_dict(sim.obj)]}
                alone["objects"][0]["id"] = "slice"
                one = parse_pose_request(alone)
                t0 = time.perf_counter()
                solve(one.hand, one.objects, one.reading, one.options)
                rows["ms_one"].append((time.perf_counter() - t0) * 1000.0)
                # noisy
                noisy_angles = [
                    [q + float(rng.normal(0.0, NOISE)) for q in row]
                    for row in grasp["joint_angles"]
                ]
                noisy = {
                    **body,
                    "joint_angles": noisy_angles,
                    "options": {"mode": "exact", "joint_noise": NOISE},
                }
                req_n = parse_pose_request(noisy)
                t0 = time.perf_counter()
                result_n = solve(req_n.hand, req_n.objects, req_n.reading, req_n.options)
                rows["ms_noisy"].append((time.perf_counter() - t0) * 1000.0)
                _score(rows, "noisy", result_n.candidates, req_n, part, truth, NOISY_TOL)
        meshes[name] = _summary(part, rows)
        print(_line(name, meshes[name]), flush=True)
    return meshes


def _score(
    rows: dict[str, list[Any]],
    tag: str,
    candidates: list[Candidate],
    req: PoseRequest,
    part: MeshPart,
    truth: np.ndarray[Any, Any],
    tol: float,
) -> None:
    hits = [c for c in candidates if stands_for(c, req, part, truth, tol)]
    rows[f"recall_{tag}"].append(bool(hits))
    first = candidates[0] if candidates else None
    rows[f"truth_first_{tag}"].append(first is not None and first in hits)
    # the right face first: the first candidate rests on a face whose placements include the
    # truth's (the true face, or one a symmetry of the part makes the same)
    rows[f"face_first_{tag}"].append(first is not None and any(h.face == first.face for h in hits))


def _summary(part: MeshPart, rows: dict[str, list[Any]]) -> dict[str, Any]:
    def share(key: str) -> float:
        return float(np.mean(rows[key])) if rows[key] else float("nan")

    return {
        "faces": len(part.faces),
        "grasps": len(rows["recall_0"]),
        "recall_0": share("recall_0"),
        "recall_noisy": share("recall_noisy"),
        "face_first_0": share("face_first_0"),
        "face_first_noisy": share("face_first_noisy"),
        "truth_first_0": share("truth_first_0"),
        "truth_first_noisy": share("truth_first_noisy"),
        "candidates_median_0": float(np.median(rows["candidates_0"])),
        "solve_ms_all_faces": {"p50": pct(rows["ms_all"], 50), "p90": pct(rows["ms_all"], 90)},
        "solve_ms_true_face_alone": {
            "p50": pct(rows["ms_one"], 50),
            "p90": pct(rows["ms_one"], 90),
        },
        "solve_ms_noisy_all_faces": {
            "p50": pct(rows["ms_noisy"], 50),
            "p90": pct(rows["ms_noisy"], 90),
        },
    }


def _line(name: str, s: dict[str, Any]) -> str:
    ms, one = s["solve_ms_all_faces"], s["solve_ms_true_face_alone"]
    return (
        f"{name:10s} faces {s['faces']}  grasps {s['grasps']:3d}  recall {s['recall_0']:.1%} / "
        f"{s['recall_noisy']:.1%} (0 / 0.003)  right face first {s['face_first_0']:.1%} / "
        f"{s['face_first_noisy']:.1%}  truth first {s['truth_first_0']:.1%} / "
        f"{s['truth_first_noisy']:.1%}  solve p50 {ms['p50']:.1f} ms (one face alone "
        f"{one['p50']:.1f} ms)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=8, help="grasps per stable face")
    parser.add_argument("--seed", type=int, default=2026, help="seed of the poses and noise")
    parser.add_argument("--hand", default="thumb_finger", help="an examples/hands/ name")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    args = parser.parse_args()
    started = time.perf_counter()
    meshes = run(args)
    out = {
        "what": "3-D parts: recall, the right face first, solve time per number of faces",
        "invocation": invocation(),
        "source": source(),
        "machine": machine("in-process solves, one core"),
        "params": {"grasps_per_face": args.grasps, "seed": args.seed, "hand": args.hand},
        "meshes": meshes,
    }
    finish(out, args.out, started)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
