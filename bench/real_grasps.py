"""Recall, ambiguity, ranking, covariance coverage and solve time on grasps the solver did not make.

Run ``python bench/real_grasps.py [--n-ref 300] [--n-ev 100] [--n-physics 200] [--seed 2026]
[--quick] [--skip-physics] [--out FILE]`` (the physics part needs ``graspose[physics]``).
Writes ``bench/results/real_grasps.json`` by default and prints a summary.  Every figure is
given for both closing strategies (``options.closing`` ``sequential`` and ``simultaneous``);
every body is answered by ``graspose.cli.solve_request``, the CLI's own path.

A. **Reference simulator, noise-free** (``tests/support/refsim.py``, an independent
   sequential move-until-contact simulator that shares no code with the solver):
   ``refsim.random_grasps(rng(seed), n_ref)`` and a second set with ``require_ev=True``
   (``rng(seed + 1)``, ``n_ev``), each request as generated (``options.joint_noise: 0``).
   Recall: the truth among the candidates, i.e. a candidate places the part's vertices on
   the same point set as the truth within 1e-6 m (symmetric parts), the candidate's pose or,
   for a family, a branch's end (a verified pose at a family's end is merged into it;
   ``recall_own_pose`` counts candidates' own poses only); top-1: ``candidates[0]``
   is the truth; candidates per grasp; share ambiguous (> 1 candidate); solve time.
   *False poses* (sequential only): every other candidate is re-simulated with
   ``refsim.consistent(..., tol_angle=1e-6)``; one that puts a part vertex within 1e-9 m of a
   finger joint's pivot is skipped and counted as ``degenerate_pivot`` (the reference's
   first-touch search is slow and ambiguous there).  ``inconsistent`` candidates do not
   reproduce the reading (a solver false positive); ``consistent`` ones are real ambiguity.
B. **Reference simulator, noisy**: the same grasps with Gaussian noise sigma = 0.003 rad on
   every joint angle (clipped to ``[lo - 3 sigma, hi + 3 sigma]``) and
   ``options.joint_noise = sigma``.  Recall within 2 mm / 2 deg (theta modulo 2 pi, or the
   same placed vertex set within 2 mm), on all grasps and on the well-conditioned ones
   (``refsim.contact_singular_values`` at the true pose and angles: smallest / largest
   >= 0.05); covariance coverage: the truth within Mahalanobis distance 3 (and the
   chi-square(3) 99 % radius sqrt(11.345) = 3.368) of some candidate with a covariance
   (``d`` = truth - candidate, theta wrapped to [-pi, pi)); the first candidate's 1-sigma
   sizes (``uncertainty.semi_axes_mm[0]``, ``theta_deg``).
C. **Physics engine** (:func:`graspose.physics.scenarios.random_physics_grasps`, MuJoCo,
   every joint closing at once, friction, the part sliding; sigma = 0.003 rad declared):
   the request as generated (``closing: simultaneous``) and the same body with
   ``closing: sequential``; recall within 2 mm / 2 deg (``bench/physics_recall.py``'s
   ``matches``), candidates, top-1, solve time, coverage as in B, grasps with no candidate.

The machine this was written for has 2 cores shared with other work: solve times are noisy.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

from report import finish, fmt, invocation, machine, mujoco_version, pc, pct, source  # noqa: E402

from graspose.cli import solve_request  # noqa: E402
from graspose.core.geometry.planar import world_from_object  # noqa: E402
from graspose.core.model import ObjectModel, Pose  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402
from support.neighbours import poses_of  # type: ignore[import-not-found]  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "real_grasps.json"
STRATEGIES = ("sequential", "simultaneous")
EXACT_TOL = 1e-6  # m, vertex-set test on noise-free grasps
PIVOT_TOL = 1e-9  # m, a vertex this close to a joint pivot: degenerate for the reference
SIGMA = 0.003  # rad
WELL_CONDITIONED = 0.05  # smallest / largest contact singular value
R3 = 3.0
R99 = math.sqrt(11.345)  # chi-square(3) 99 % quantile
POS_TOL = 0.002  # m, as bench/physics_recall.py
ANG_TOL = math.radians(2.0)
QUICK = {"n_ref": 20, "n_ev": 8, "n_physics": 10}


# ----------------------------------------------------------------------------- helpers


def _share(flags: list[bool]) -> float | None:
    return sum(flags) / len(flags) if flags else None


def _obj_model(obj: dict[str, Any]) -> ObjectModel:
    return ObjectModel(
        id=str(obj["id"]), vertices=tuple((float(a), float(b)) for a, b in obj["vertices"])
    )


def same_vertex_set(obj: ObjectModel, truth: Pose, cand: dict[str, float], tol: float) -> bool:
    """Whether a candidate puts the part's vertices on the truth's point set within ``tol``."""
    pa = world_from_object(obj.vertex_array, truth.as_array())
    pb = world_from_object(obj.vertex_array, np.array([cand["x"], cand["y"], cand["theta"]]))
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    return bool(d.min(axis=1).max() <= tol and d.min(axis=0).max() <= tol)


#: ``--family-samples``: poses asked for along each family, and counted as ones it stands for.
FAMILY_SAMPLES = 0


def stood_for(cand: dict[str, Any]) -> list[dict[str, float]]:
    """The poses a candidate stands for, by the suite's rule (``support.neighbours.poses_of``:
    its own and, for a family, each branch's end), and its family's samples when asked for
    (``--family-samples``), as pose dicts."""
    family = cand.get("family") or {}
    return [{"x": x, "y": y, "theta": t} for x, y, t in poses_of(cand)] + list(
        family.get("samples", [])
    )


def pivots(hand: dict[str, Any], angles: list[list[float]]) -> np.ndarray:
    """Every finger joint's pivot (the start of its link) at ``angles``, shape (J, 2)."""
    out: list[np.ndarray] = []
    for finger, q in zip(hand["fingers"], angles, strict=True):
        p = np.asarray(finger["base"], dtype=float)
        phi = float(finger["base_angle"])
        for link, qi in zip(finger["links"], q, strict=True):
            out.append(p.copy())
            phi += float(finger["flex"]) * float(qi)
            p = p + float(link["length"]) * np.array([math.cos(phi), math.sin(phi)])
    return np.array(out)


def on_pivot(obj: ObjectModel, cand: dict[str, float], piv: np.ndarray) -> bool:
    world = world_from_object(obj.vertex_array, np.array([cand["x"], cand["y"], cand["theta"]]))
    return bool(np.linalg.norm(world[:, None] - piv[None], axis=-1).min() <= PIVOT_TOL)


def mahalanobis(truth: Pose, cand: dict[str, Any]) -> float | None:
    """``sqrt(d' C^-1 d)``, ``d`` = truth - candidate (theta wrapped); None without covariance."""
    cov = cand.get("covariance")
    if cov is None:
        return None
    p = cand["pose"]
    d = np.array(
        [
            truth.x - p["x"],
            truth.y - p["y"],
            (truth.theta - p["theta"] + math.pi) % (2 * math.pi) - math.pi,
        ]
    )
    try:
        m2 = float(d @ np.linalg.solve(np.asarray(cov, dtype=float), d))
    except np.linalg.LinAlgError:
        return math.inf
    return math.sqrt(max(m2, 0.0))


def timed_solve(body: dict[str, Any]) -> tuple[dict[str, Any] | None, float, str | None]:
    """The response, the wall time (ms) of ``solve_request`` and an error text, if any."""
    if FAMILY_SAMPLES:
        body = {**body, "options": {**body.get("options", {}), "family_samples": FAMILY_SAMPLES}}
    t0 = time.perf_counter()
    try:
        response = solve_request(body)
    except Exception as exc:  # a benchmark records a failure and goes on
        return None, 1e3 * (time.perf_counter() - t0), f"{type(exc).__name__}: {exc}"
    return response, 1e3 * (time.perf_counter() - t0), None


def with_closing(body: dict[str, Any], closing: str) -> dict[str, Any]:
    out = copy.deepcopy(body)
    out.setdefault("options", {})["closing"] = closing
    return out


def common_row(response: dict[str, Any] | None, ms: float, error: str | None) -> dict[str, Any]:
    row: dict[str, Any] = {"solve_ms": ms}
    if error is not None:
        row["error"] = error
        row["candidates"] = 0
        return row
    assert response is not None
    row["candidates"] = len(response.get("candidates", []))
    row["complete"] = bool(response.get("complete", True))
    return row


def basic_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if "error" not in r]
    counts = [r["candidates"] for r in ok]
    errors = [r for r in rows if "error" in r]
    return {
        "grasps": len(rows),
        "recall": _share([r["found"] for r in rows]),
        "recall_pose_only": _share([r["found_pose_only"] for r in rows])
        if rows and "found_pose_only" in rows[0]
        else None,
        "recall_own_pose": _share([r["found_own_pose"] for r in rows])
        if rows and "found_own_pose" in rows[0]
        else None,
        "top1": _share([r.get("rank") == 0 for r in rows]),
        "candidates_median": pct(counts, 50),
        "candidates_mean": float(np.mean(counts)) if counts else None,
        "candidates_p90": pct(counts, 90),
        "candidates_max": max(counts, default=None),
        "ambiguous_share": _share([c > 1 for c in counts]),
        "no_candidate": sum(r["candidates"] == 0 for r in rows),
        "incomplete": sum(not r.get("complete", True) for r in ok),
        "solver_errors": len(errors),
        "solver_error_example": errors[0]["error"] if errors else None,
        "solve_ms_p50": pct([r["solve_ms"] for r in rows], 50),
        "solve_ms_p99": pct([r["solve_ms"] for r in rows], 99),
        "solve_ms_max": max((r["solve_ms"] for r in rows), default=None),
    }


def coverage_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Covariance coverage and the first candidate's 1-sigma sizes."""
    semi = [r["first_semi_major_mm"] for r in rows if r.get("first_semi_major_mm") is not None]
    th = [r["first_theta_deg"] for r in rows if r.get("first_theta_deg") is not None]
    maha = [r["mahalanobis_min"] for r in rows if r.get("mahalanobis_min") is not None]
    return {
        "coverage_3sigma": _share(
            [
                r.get("mahalanobis_min", None) is not None and r["mahalanobis_min"] <= R3
                for r in rows
            ]
        ),
        "coverage_chi2_99": _share(
            [
                r.get("mahalanobis_min", None) is not None and r["mahalanobis_min"] <= R99
                for r in rows
            ]
        ),
        "coverage_3sigma_first": _share(
            [r.get("mahalanobis_first") is not None and r["mahalanobis_first"] <= R3 for r in rows]
        ),
        "no_covariance_any": sum(r["candidates"] > 0 and not r.get("any_covariance") for r in rows),
        "mahalanobis_min_p50": pct(maha, 50),
        "mahalanobis_min_p90": pct(maha, 90),
        "first_semi_major_mm": {
            "p50": pct(semi, 50),
            "p90": pct(semi, 90),
            "max": max(semi, default=None),
        },
        "first_theta_deg": {"p50": pct(th, 50), "p90": pct(th, 90), "max": max(th, default=None)},
    }


def _pose_close(truth: Pose, p: dict[str, float]) -> bool:
    """The pose test alone: within 2 mm and 2 deg (theta modulo 2 pi)."""
    dx = math.hypot(p["x"] - truth.x, p["y"] - truth.y)
    dth = abs((p["theta"] - truth.theta + math.pi) % (2 * math.pi) - math.pi)
    return dx <= POS_TOL and dth <= ANG_TOL


def noisy_row(
    response: dict[str, Any] | None, ms: float, error: str | None, obj: ObjectModel, truth: Pose
) -> dict[str, Any]:
    """Recall within 2 mm / 2 deg, rank, covariance coverage and 1-sigma sizes of one answer."""
    from physics_recall import best_error, matches

    row = common_row(response, ms, error)
    cands = [] if response is None else response.get("candidates", [])
    hits = [any(matches(obj, truth, p) for p in stood_for(c)) for c in cands]
    row["found"] = any(hits)
    row["found_pose_only"] = any(_pose_close(truth, c["pose"]) for c in cands)
    row["rank"] = hits.index(True) if any(hits) else None
    err = best_error(truth, cands)
    row["best_error"] = None if err is None else {"m": err[0], "rad": err[1]}
    dists = [d for d in (mahalanobis(truth, c) for c in cands) if d is not None]
    row["any_covariance"] = bool(dists)
    row["mahalanobis_min"] = min(dists) if dists else None
    row["mahalanobis_first"] = mahalanobis(truth, cands[0]) if cands else None
    u = cands[0].get("uncertainty") if cands else None
    row["first_semi_major_mm"] = None if u is None else float(u["semi_axes_mm"][0])
    row["first_theta_deg"] = None if u is None else float(u["theta_deg"])
    return row


def _misses(rows: list[dict[str, Any]], limit: int = 10) -> list[dict[str, Any]]:
    return [dict(index=i, **r) for i, r in enumerate(rows) if not r["found"]][:limit]


def _uncovered(rows: list[dict[str, Any]], limit: int = 10) -> list[dict[str, Any]]:
    """Grasps whose truth lies outside every candidate's 3-sigma ellipsoid."""
    keys = (
        "found",
        "rank",
        "candidates",
        "best_error",
        "mahalanobis_min",
        "mahalanobis_first",
        "first_semi_major_mm",
        "first_theta_deg",
        "conditioning",
    )
    return [
        {"index": i, **{k: r.get(k) for k in keys}}
        for i, r in enumerate(rows)
        if r.get("mahalanobis_min") is None or r["mahalanobis_min"] > R3
    ][:limit]


# ----------------------------------------------------------------------------- A and B


def exact_rows(case: refsim.RefCase, closing: str) -> dict[str, Any]:
    """Part A for one noise-free grasp and one strategy."""
    obj = _obj_model(case.obj)
    truth = Pose(*case.pose)
    response, ms, error = timed_solve(with_closing(case.request, closing))
    row = common_row(response, ms, error)
    cands = [] if response is None else response.get("candidates", [])
    hits = [any(same_vertex_set(obj, truth, p, EXACT_TOL) for p in stood_for(c)) for c in cands]
    row["found"] = any(hits)
    row["found_own_pose"] = any(same_vertex_set(obj, truth, c["pose"], EXACT_TOL) for c in cands)
    row["rank"] = hits.index(True) if any(hits) else None
    if closing == "sequential":
        piv = pivots(case.hand, case.grasp.joint_angles)
        fp = {"checked": 0, "consistent": 0, "inconsistent": 0, "degenerate_pivot": 0}
        examples: list[dict[str, float]] = []
        for c, hit in zip(cands, hits, strict=True):
            if hit:
                continue
            if on_pivot(obj, c["pose"], piv):
                fp["degenerate_pivot"] += 1
                continue
            fp["checked"] += 1
            p = c["pose"]
            if refsim.consistent(
                case.hand,
                case.obj,
                (p["x"], p["y"], p["theta"]),
                case.grasp.joint_angles,
                case.grasp.torque_flags,
                tol_angle=1e-6,
            ):
                fp["consistent"] += 1
            else:
                fp["inconsistent"] += 1
                examples.append(dict(p))
        row["false_poses"] = fp
        if examples:
            row["inconsistent_example"] = examples[0]
    return row


def noisy_body(case: refsim.RefCase, rng: np.random.Generator, sigma: float) -> dict[str, Any]:
    body: dict[str, Any] = copy.deepcopy(case.request)
    angles = []
    for finger, q in zip(case.hand["fingers"], case.grasp.joint_angles, strict=True):
        lim = np.asarray(finger["joint_limits"], dtype=float).reshape(-1, 2)
        noisy = np.asarray(q, dtype=float) + rng.normal(0.0, sigma, len(q))
        angles.append(
            [float(a) for a in np.clip(noisy, lim[:, 0] - 3 * sigma, lim[:, 1] + 3 * sigma)]
        )
    body["joint_angles"] = angles
    body.setdefault("options", {})["joint_noise"] = sigma
    return body


def well_conditioned(case: refsim.RefCase) -> tuple[bool, float]:
    sv = refsim.contact_singular_values(case.hand, case.obj, case.pose, case.grasp.joint_angles)
    ratio = float(sv[-1] / sv[0]) if sv.size >= 3 and sv[0] > 0 else 0.0
    return ratio >= WELL_CONDITIONED, ratio


def run_reference_set(
    name: str, cases: refsim.RefCaseList, gen_s: float, seed: int, sigma: float
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "grasps": len(cases),
        "generation": {"tries": cases.tries, "rejected": dict(cases.rejected), "seconds": gen_s},
        "shapes": {s: sum(c.shape == s for c in cases) for s in sorted({c.shape for c in cases})},
        "with_ev_contact": sum("EV" in c.grasp.kinds for c in cases),
        "exact": {},
        "noisy": {"sigma": sigma},
    }
    # A: noise-free
    for closing in STRATEGIES:
        t0 = time.perf_counter()
        rows = [exact_rows(c, closing) for c in cases]
        summary = basic_summary(rows)
        if closing == "sequential":
            fp = (
                {k: sum(r["false_poses"][k] for r in rows) for k in rows[0]["false_poses"]}
                if rows
                else {}
            )
            fp["grasps_with_inconsistent"] = sum(r["false_poses"]["inconsistent"] > 0 for r in rows)
            fp["example"] = next(
                (
                    {"index": i, "pose": r["inconsistent_example"], "truth": list(cases[i].pose)}
                    for i, r in enumerate(rows)
                    if "inconsistent_example" in r
                ),
                None,
            )
            summary["false_poses"] = fp
        summary["misses"] = _misses(rows)
        summary["wall_s"] = time.perf_counter() - t0
        out["exact"][closing] = summary
        print(f"  [{name}] exact {closing}: done in {summary['wall_s']:.1f} s", flush=True)
    # B: noisy (the same noisy reading for both strategies)
    rng = np.random.default_rng([seed, 3])
    bodies = [noisy_body(c, rng, sigma) for c in cases]
    cond = [well_conditioned(c) for c in cases]
    out["noisy"]["well_conditioned"] = sum(w for w, _ in cond)
    out["noisy"]["conditioning_p10"] = pct([r for _, r in cond], 10)
    for closing in STRATEGIES:
        t0 = time.perf_counter()
        rows = []
        for c, body, (wc, ratio) in zip(cases, bodies, cond, strict=True):
            response, ms, error = timed_solve(with_closing(body, closing))
            row = noisy_row(response, ms, error, _obj_model(c.obj), Pose(*c.pose))
            row["well_conditioned"] = wc
            row["conditioning"] = ratio
            rows.append(row)
        summary = basic_summary(rows)
        good = [r for r in rows if r["well_conditioned"]]
        summary["recall_well_conditioned"] = _share([r["found"] for r in good])
        summary["recall_well_conditioned_pose_only"] = _share([r["found_pose_only"] for r in good])
        summary["top1_well_conditioned"] = _share([r.get("rank") == 0 for r in good])
        summary.update(coverage_summary(rows))
        summary["misses"] = _misses(rows)
        summary["uncovered"] = _uncovered(rows)
        summary["wall_s"] = time.perf_counter() - t0
        out["noisy"][closing] = summary
        print(f"  [{name}] noisy {closing}: done in {summary['wall_s']:.1f} s", flush=True)
    return out


# ----------------------------------------------------------------------------- C


def run_physics(n: int, seed: int, sigma: float) -> dict[str, Any]:
    from graspose.physics.mujoco_grasp import conditioning, contact_jacobian, is_determinate
    from graspose.physics.scenarios import random_physics_grasps

    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    gen = random_physics_grasps(rng, n, joint_noise=sigma)
    gen_s = time.perf_counter() - t0
    print(f"  [physics] {len(gen.scenarios)} grasps generated in {gen_s:.1f} s", flush=True)
    out: dict[str, Any] = {
        "grasps": len(gen.scenarios),
        "sigma": sigma,
        "generation": {"attempts": gen.attempts, "rejected": dict(gen.rejected), "seconds": gen_s},
        "determinate": sum(is_determinate(sc.grasp, sc.hand) for sc in gen.scenarios),
    }
    det = [is_determinate(sc.grasp, sc.hand) for sc in gen.scenarios]
    cond = [conditioning(contact_jacobian(sc.grasp, sc.hand.scale)) for sc in gen.scenarios]
    for closing in ("simultaneous", "sequential"):
        t0 = time.perf_counter()
        rows = []
        for sc, d, k in zip(gen.scenarios, det, cond, strict=True):
            body = copy.deepcopy(sc.grasp.request)
            if closing != body.get("options", {}).get("closing"):
                body = with_closing(body, closing)
            response, ms, error = timed_solve(body)
            row = noisy_row(response, ms, error, sc.obj, sc.grasp.final_pose)
            row["determinate"] = d
            row["conditioning"] = k
            row["slide_mm"] = 1e3 * sc.grasp.slide
            rows.append(row)
        summary = basic_summary(rows)
        summary["closing_in_request"] = closing
        summary["recall_determinate"] = _share([r["found"] for r in rows if r["determinate"]])
        summary.update(coverage_summary(rows))
        summary["misses"] = _misses(rows)
        summary["uncovered"] = _uncovered(rows)
        summary["wall_s"] = time.perf_counter() - t0
        out[closing] = summary
        print(f"  [physics] {closing}: done in {summary['wall_s']:.1f} s", flush=True)
    return out


# ----------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n-ref", type=int, default=300, help="reference grasps (any contacts)")
    parser.add_argument("--n-ev", type=int, default=100, help="reference grasps with an EV contact")
    parser.add_argument("--n-physics", type=int, default=200, help="physics-engine grasps")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--noise", type=float, default=SIGMA, help="joint noise sigma (rad)")
    parser.add_argument("--quick", action="store_true", help=f"small sets for a smoke run {QUICK}")
    parser.add_argument("--skip-physics", action="store_true", help="omit part C (no MuJoCo)")
    parser.add_argument(
        "--family-samples",
        type=int,
        default=0,
        help="poses sampled along each family; a family then stands for them too (default 0: "
        "its pose and its branches' ends)",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    if args.quick:
        args.n_ref, args.n_ev, args.n_physics = QUICK["n_ref"], QUICK["n_ev"], QUICK["n_physics"]
    global FAMILY_SAMPLES
    FAMILY_SAMPLES = args.family_samples

    t_all = time.perf_counter()
    out: dict[str, Any] = {
        **invocation(),
        "seed": args.seed,
        "quick": args.quick,
        "family_samples": args.family_samples,
        "machine": machine(
            "machine loaded: 2 cores shared with other engineers' processes while this ran; "
            "solve times are noisy (read them as upper bounds, not as the solver's speed)",
            mujoco=mujoco_version(),
        ),
        "source": source(),
        "rules": {
            "exact_recall": f"a candidate places the part's vertices on the truth's point set "
            f"within {EXACT_TOL:g} m",
            "noisy_recall": "a candidate within 2 mm and 2 deg (theta mod 2 pi), or the same "
            "placed vertex set within 2 mm",
            "well_conditioned": f"refsim contact singular values smallest/largest >= "
            f"{WELL_CONDITIONED} at the true pose and angles",
            "coverage": f"truth within Mahalanobis {R3:g} (and {R99:.3f}, chi2(3) 99 %) of some "
            "candidate's covariance; theta wrapped to [-pi, pi)",
            "false_poses": "sequential only: a non-truth candidate re-simulated by "
            f"refsim.consistent(tol_angle=1e-6); vertex within {PIVOT_TOL:g} m of a joint "
            "pivot: degenerate_pivot, not checked",
            "noise": f"sigma {args.noise} rad on every reference joint angle, clipped to "
            "[lo - 3 sigma, hi + 3 sigma]",
        },
        "targets": {
            "noise_free_recall": "100 %",
            "noisy_recall_well_conditioned": ">= 99 %",
            "coverage_3sigma": ">= 99 %",
            "physics_recall": ">= 97 % within 2 mm / 2 deg",
            "top1": ">= 90 % (with an honest prior)",
        },
        "reference": {},
    }
    print(f"reference grasps: {args.n_ref} (any contacts), {args.n_ev} (with EV)", flush=True)
    for name, n, seed, kw in (
        ("any", args.n_ref, args.seed, {}),
        ("ev", args.n_ev, args.seed + 1, {"require_ev": True}),
    ):
        if n <= 0:
            continue
        t0 = time.perf_counter()
        cases = refsim.random_grasps(np.random.default_rng(seed), n, **kw)
        gen_s = time.perf_counter() - t0
        print(f"  [{name}] {len(cases)} grasps generated in {gen_s:.1f} s", flush=True)
        res = run_reference_set(name, cases, gen_s, seed, args.noise)
        res["seed"] = seed
        res["require_ev"] = bool(kw)
        out["reference"][name] = res
    if not args.skip_physics and args.n_physics > 0:
        print(f"physics grasps: {args.n_physics}", flush=True)
        out["physics"] = run_physics(args.n_physics, args.seed, args.noise)
    finish(out, args.out, t_all)
    print()
    print_summary(out)
    print(f"wrote {args.out}")


def print_summary(out: dict[str, Any]) -> None:
    m = out["machine"]
    print(
        f"machine: {m['platform']}, {m['cpu_count']} cpus, python {m['python']}, load "
        f"{m['loadavg_start']} -> {m.get('loadavg_end')} ({m['note'].split(':')[0]})"
    )
    for name, res in out["reference"].items():
        print(
            f"reference set '{name}': {res['grasps']} grasps (seed {res['seed']}, "
            f"{res['with_ev_contact']} with an EV contact, {res['generation']['tries']} tries)"
        )
        for closing, s in res["exact"].items():
            line = (
                f"  noise-free {closing:12s} recall {pc(s['recall'])} (own pose "
                f"{pc(s['recall_own_pose'])}) top-1 {pc(s['top1'])} "
                f"cands med {fmt(s['candidates_median'])} mean {fmt(s['candidates_mean'])} "
                f"p90 {fmt(s['candidates_p90'])} ambiguous {pc(s['ambiguous_share'])} "
                f"solve p50 {fmt(s['solve_ms_p50'])} ms p99 {fmt(s['solve_ms_p99'])} ms "
                f"errors {s['solver_errors']}"
            )
            print(line)
            if "false_poses" in s:
                fp = s["false_poses"]
                print(
                    f"    false poses (sequential): checked {fp.get('checked', 0)} consistent "
                    f"{fp.get('consistent', 0)} inconsistent {fp.get('inconsistent', 0)} "
                    f"(in {fp['grasps_with_inconsistent']} grasps) degenerate_pivot "
                    f"{fp.get('degenerate_pivot', 0)}"
                )
        nz = res["noisy"]
        print(
            f"  noisy sigma {nz['sigma']}: {nz['well_conditioned']} well-conditioned "
            f"(sv ratio >= {WELL_CONDITIONED})"
        )
        for closing in STRATEGIES:
            _print_noisy(f"  noisy {closing:12s}", nz[closing], "recall_well_conditioned", "wc")
            print(
                f"  {'':12s}       well-conditioned, pose test alone "
                f"{pc(nz[closing]['recall_well_conditioned_pose_only'])}"
            )
    if "physics" in out:
        ph = out["physics"]
        print(
            f"physics grasps: {ph['grasps']} (of {ph['generation']['attempts']} attempts), "
            f"{ph['determinate']} determinate, sigma {ph['sigma']}"
        )
        for closing in ("simultaneous", "sequential"):
            _print_noisy(f"  physics {closing:12s}", ph[closing], "recall_determinate", "det")
    print(f"total wall {out['wall_s']:.0f} s")


def _print_noisy(head: str, s: dict[str, Any], sub_key: str, sub_name: str) -> None:
    print(
        f"{head} recall {pc(s['recall'])} ({sub_name} {pc(s[sub_key])}, pose test alone "
        f"{pc(s['recall_pose_only'])}) top-1 "
        f"{pc(s['top1'])} cands med {fmt(s['candidates_median'])} p90 "
        f"{fmt(s['candidates_p90'])} none {s['no_candidate']} solve p50 "
        f"{fmt(s['solve_ms_p50'])} ms p99 {fmt(s['solve_ms_p99'])} ms errors "
        f"{s['solver_errors']}"
    )
    print(
        f"{' ' * len(head)} coverage 3sigma {pc(s['coverage_3sigma'])} chi2-99% "
        f"{pc(s['coverage_chi2_99'])} (first cand 3sigma {pc(s['coverage_3sigma_first'])}, "
        f"no cov {s['no_covariance_any']}); 1sigma of cand 0: semi-major p50 "
        f"{fmt(s['first_semi_major_mm']['p50'])} p90 {fmt(s['first_semi_major_mm']['p90'])} "
        f"max {fmt(s['first_semi_major_mm']['max'])} mm, theta p50 "
        f"{fmt(s['first_theta_deg']['p50'])} p90 {fmt(s['first_theta_deg']['p90'])} max "
        f"{fmt(s['first_theta_deg']['max'])} deg"
    )


if __name__ == "__main__":
    main()
