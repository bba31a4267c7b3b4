"""Ranking, calibration, determinacy and disambiguation on grasps the solver did not make.

Run ``python bench/ranking.py [--n-ve 200] [--n-ev 100] [--n-physics 100] [--n-any 300] [--n-two 40]
[--seed 2026] [--quick] [--skip-physics] [--out FILE]``.  Writes
``bench/results/ranking.json`` by default and prints a summary.  Every body is answered by
``graspose.cli.solve_request`` (the CLI's path) and every check reads the wire dictionaries
only, so the same script measures an older checkout (``PYTHONPATH=<old>/service``): that is
how the "before" figures were taken.

Sets (the grasps come from ``tests/support/refsim.py``, an independent sequential
move-until-contact simulator, and from MuJoCo):

* ``ve``: ``refsim.random_grasps(rng(seed), n_ve, ve_only=True)``, noise-free;
* ``ev``: ``refsim.random_grasps(rng(seed + 1), n_ev, require_ev=True)``, noise-free;
* ``noisy``: the ``ve`` grasps with Gaussian noise sigma = 0.003 rad on every joint
  (``options.joint_noise`` = sigma);
* ``physics``: MuJoCo grasps (``closing: simultaneous``, sigma = 0.003 declared);
* ``noisy_any``: ``refsim.random_grasps(rng(seed + 5), n_any)`` (any contacts, EV ones
  included, as ``bench/real_grasps.py``'s set) with sigma = 0.003, its own noise and prior
  draws (``rng(seed + 6)``, ``rng(seed + 7)``), so the sets above keep theirs.

For each: **top-1** (``candidates[0]`` stands for the truth: the same point set within
1e-6 m noise-free, or within 2 mm / 2 deg or the same point set within 2 mm under noise
(``bench/physics_recall.matches``, the rule of ``real_grasps``; until 2026-12-25 this
bench took the pose test alone under noise and so counted a symmetric part's other images
as wrong); a family stands for it when one of its
branch ends or samples does), with no prior and with an *honest* prior of 1 cm / 15 deg (the
prior's mean drawn from a Gaussian of that size around the true pre-grasp pose, so the truth
is a draw from the prior); **calibration** (every candidate's probability against whether it
is the truth, in ten bins); recall; determinate share; candidates; solve time.

``two``: grasps of the example cell's square (``clients/python/examples/cell_controller.py``)
that the reference closes with exactly two contacts and no palm contact: the answer must say
``determinate: false`` and a family must contain the truth.

``advice``: for every ambiguous noise-free ``ve``/``ev`` grasp (sequential closing), the advice
ranked first is applied with the *reference* simulator: a sensed link or palm flag is added to
the request and it is solved again; a joint closed further is checked against the true pose
(shapely overlap); a re-grasp turns the true pose about the advised point and closes the
reference hand again, and a candidate is left when one of its poses (its own, or a family's
branch end) turned the same way gives that reading within 1e-4 rad in the solver's simulator
(``READING_TOL``); none left means the truth was lost, which does not count as fewer.
The figure: the share of grasps where fewer candidates are left, for each of
``options.disambiguation``'s ``auto`` (the default), ``sensing`` and ``regrasp``.
"""

from __future__ import annotations

import argparse
import copy
import itertools
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import real_grasps  # noqa: E402
from physics_recall import matches as point_set_close  # noqa: E402
from report import finish, invocation, machine, mujoco_version, pc, source  # noqa: E402

from graspose.cli import solve_request  # noqa: E402
from graspose.core.errors import GraspSimulationError  # noqa: E402
from graspose.core.model import Pose  # noqa: E402
from graspose.core.simulation.grasp import simulate_grasp  # noqa: E402
from graspose.wire_json import hand_from_dict, object_from_dict  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402
from support.neighbours import family_holds  # type: ignore[import-not-found]  # noqa: E402
from support.neighbours import stands_for as stands_exactly  # noqa: E402

EXACT_TOL = 1e-6
#: Two readings are one re-grasp outcome within this (rad): a family's end is found to
#: 1.5e-5 of the hand's size, which moves a reading by up to about 1e-5 rad; distinct
#: candidates' readings differ by 1e-3 rad and more.
READING_TOL = 1e-4
SIGMA = 0.003
PRIOR_XY = 0.01
PRIOR_THETA = math.radians(15)
BINS = np.linspace(0.0, 1.0, 11)
#: ``options.disambiguation`` values measured: the default first.
ADVICE_KINDS = ("auto", "sensing", "regrasp")
QUICK = {"n_ve": 30, "n_ev": 20, "n_physics": 10, "n_any": 20, "n_two": 10}


def _pose(p: dict[str, float]) -> tuple[float, float, float]:
    return (p["x"], p["y"], p["theta"])


def poses_of(c: dict[str, Any]) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    """A candidate's own pose and branch ends (exact), and its family's samples."""
    family = c.get("family")
    if not family:
        return [c["pose"]], []
    return [c["pose"], *(b["end"] for b in family["branches"])], list(family["samples"])


def stands_for(
    obj: dict[str, Any], truth: tuple[float, ...], c: dict[str, Any], noisy: bool
) -> bool:
    if c["object_id"] != obj["id"]:
        return False
    exact, samples = poses_of(c)
    if noisy:
        # the rule of real_grasps: within 2 mm / 2 deg, or the same point set within 2 mm
        # (a symmetric part's other images are the truth too, as the noise-free rule says)
        model = object_from_dict(obj)
        return any(point_set_close(model, Pose(*truth), p) for p in exact + samples)
    return bool(stands_exactly(obj, c, truth, EXACT_TOL) or family_holds(obj, c, truth))


def honest_prior(rng: np.random.Generator, truth: tuple[float, ...]) -> dict[str, Any]:
    sd = np.array([PRIOR_XY, PRIOR_XY, PRIOR_THETA])
    mean = np.asarray(truth, dtype=float) + rng.normal(0.0, 1.0, 3) * sd
    return {
        "mean": {"x": float(mean[0]), "y": float(mean[1]), "theta": float(mean[2])},
        "covariance": np.diag(sd**2).tolist(),
    }


def answer(body: dict[str, Any]) -> tuple[dict[str, Any] | None, float]:
    t0 = time.perf_counter()
    try:
        out = solve_request(body)
    except Exception as exc:  # a refused body is a figure too
        print(f"  refused: {exc}", file=sys.stderr)
        return None, (time.perf_counter() - t0) * 1000
    return out, (time.perf_counter() - t0) * 1000


#: ``--baseline``: measure a checkout from before ranking (no prior, no family options).
BASELINE = False


def with_options(body: dict[str, Any], **options: Any) -> dict[str, Any]:
    out = copy.deepcopy(body)
    if not BASELINE:
        out["options"] = {**out.get("options", {}), **options}
    return out


def noisy_body(case: Any, rng: np.random.Generator) -> dict[str, Any]:
    """The reference grasp re-read with Gaussian noise :data:`SIGMA` (real_grasps' rule)."""
    return real_grasps.noisy_body(case, rng, SIGMA)


def rank_of(
    obj: dict[str, Any], truth: tuple[float, ...], out: dict[str, Any] | None, noisy: bool
) -> int | None:
    if out is None:
        return None
    for i, c in enumerate(out["candidates"]):
        if stands_for(obj, truth, c, noisy):
            return i
    return None


def evaluate(
    items: list[tuple[dict[str, Any], dict[str, Any], tuple[float, ...]]],
    noisy: bool,
    rng: np.random.Generator,
) -> dict[str, Any]:
    """``items``: (body, object, true pose) triples."""
    rows = []
    pairs: dict[str, list[tuple[float, bool]]] = {"none": [], "prior": []}
    listed: dict[str, list[tuple[float, bool]]] = {"none": [], "prior": []}
    for body, obj, truth in items:
        row: dict[str, Any] = {}
        for label, b in (
            ("none", with_options(body, family_samples=50)),
            ("prior", with_options(body, family_samples=50, prior=honest_prior(rng, truth))),
        ):
            out, ms = answer(b)
            rank = rank_of(obj, truth, out, noisy)
            row[label] = {"rank": rank, "ms": ms, "top1_shared": shared_top1(out, rank)}
            if out is not None:
                if label == "none":
                    row["candidates"] = len(out["candidates"])
                    row["determinate"] = out.get("determinate")
                    row["families"] = sum(1 for c in out["candidates"] if c.get("family"))
                for i, c in enumerate(out["candidates"]):
                    pairs[label].append((float(c["score"]), i == rank))
                    if rank is not None:  # the truth is among the candidates
                        listed[label].append((float(c["score"]), i == rank))
            if out is not None and out["candidates"]:
                # the client's act_on rule: act on candidates[0] when the answer is
                # determinate and its probability is at least 0.9
                first = float(out["candidates"][0]["score"])
                row[label]["first_p"] = first
                row[label]["acted"] = bool(out.get("determinate")) and first >= 0.9
        rows.append(row)
    n = len(rows)
    summary: dict[str, Any] = {"n": n}
    for label in ("none", "prior"):
        ranks = [r[label]["rank"] for r in rows]
        summary[label] = {
            "recall": sum(x is not None for x in ranks) / n,
            "top1": sum(x == 0 for x in ranks) / n,
            "top1_ties_shared": sum(r[label]["top1_shared"] for r in rows) / n,
            "solve_ms_p50": float(np.median([r[label]["ms"] for r in rows])),
            "solve_ms_p90": float(np.percentile([r[label]["ms"] for r in rows], 90)),
            "reliability": reliability(pairs[label]),
            # the same over the grasps whose candidates hold the truth: what is left of the
            # overconfidence once the grasps that lose the truth are out
            "reliability_when_listed": reliability(listed[label]),
            # calibrated probabilities make this the expected top-1
            "first_probability_mean": float(np.mean([r[label].get("first_p", 0.0) for r in rows])),
            "acted": sum(bool(r[label].get("acted")) for r in rows),
            "acted_right": sum(bool(r[label].get("acted")) and r[label]["rank"] == 0 for r in rows),
        }
    cands = [r.get("candidates", 0) for r in rows]
    summary["candidates_median"] = float(np.median(cands))
    summary["ambiguous"] = sum(c > 1 for c in cands) / n
    dets = [r.get("determinate") for r in rows]
    summary["determinate"] = (
        sum(bool(d) for d in dets) / n if any(d is not None for d in dets) else None
    )
    summary["with_family"] = sum(bool(r.get("families")) for r in rows) / n
    return summary


def shared_top1(out: dict[str, Any] | None, rank: int | None) -> float:
    """Top-1 with exact ties broken at random: 1/m when the truth shares the first score with
    m - 1 others (a notched part turned half a turn touches the hand at the same points: the
    reading cannot tell them apart, and which one a solver lists first is chance)."""
    if out is None or rank is None:
        return 0.0
    scores = [float(c["score"]) for c in out["candidates"]]
    if abs(scores[rank] - scores[0]) > 1e-9 * max(abs(scores[0]), 1e-300):
        return 0.0
    tied = sum(abs(x - scores[0]) <= 1e-9 * max(abs(scores[0]), 1e-300) for x in scores)
    return 1.0 / tied


def reliability(pairs: list[tuple[float, bool]]) -> list[dict[str, Any]]:
    """Candidates binned by probability: the mean probability and how often they were true."""
    out = []
    for lo, hi in itertools.pairwise(BINS):
        inside = [(p, t) for p, t in pairs if lo <= p < hi or (hi == 1.0 and p == 1.0)]
        if not inside:
            continue
        out.append(
            {
                "bin": [round(float(lo), 1), round(float(hi), 1)],
                "count": len(inside),
                "mean_probability": float(np.mean([p for p, _ in inside])),
                "true_share": float(np.mean([t for _, t in inside])),
            }
        )
    return out


# ------------------------------------------------------------------- two contacts


def two_contact_grasps(rng: np.random.Generator, n: int) -> list[Any]:
    sys.path.insert(0, str(ROOT / "clients" / "python" / "examples"))
    from cell_controller import HAND, PARTS  # type: ignore[import-not-found]

    obj = {"id": "square", "vertices": PARTS["square"]}
    out: list[Any] = []
    tries = 0
    while len(out) < n and tries < 200 * n:
        tries += 1
        pose = (
            float(rng.uniform(-0.01, 0.01)),
            float(rng.uniform(0.03, 0.07)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        try:
            g = refsim.simulate(HAND, obj, pose)
        except refsim.RefSimError:
            continue
        if len(g.contacts) != 2 or g.palm_contact:
            continue
        body = {
            "hand": HAND,
            "objects": [obj],
            "joint_angles": g.joint_angles,
            "torque_flags": g.torque_flags,
        }
        out.append((body, obj, pose))
    return out


def evaluate_two(items: list[Any]) -> dict[str, Any]:
    det = fam = 0
    for body, obj, truth in items:
        out, _ = answer(with_options(body, family_samples=100))
        if out is None:
            continue
        det += not out.get("determinate", True)
        fam += any(c.get("family") and stands_for(obj, truth, c, False) for c in out["candidates"])
    n = len(items)
    return {
        "n": n,
        "determinate_false": det / n if n else None,
        "family_holds_truth": fam / n if n else None,
    }


# ------------------------------------------------------------------------ advice


def apply_advice(case: Any, out: dict[str, Any]) -> tuple[str, int, int] | None:
    """The first advice applied with the reference: (action, candidates before, after)."""
    advice = out.get("disambiguation") or []
    if not advice:
        return None
    best = advice[0]
    action, params = best["action"], best["params"]
    before = len(out["candidates"])
    obj, truth = case.obj, case.pose
    if action in ("sense_link_contact", "sense_palm_contact"):
        body = copy.deepcopy(case.request)
        if action == "sense_palm_contact":
            body["palm_contact"] = bool(case.grasp.palm_contact)
        else:
            f, j = int(params["finger"]), int(params["link"])
            rows: list[list[bool | None]] = [[None] * len(r) for r in case.grasp.joint_angles]
            rows[f][j] = bool(case.grasp.link_contacts[f][j])
            body["link_contacts"] = rows
        again, _ = answer(body)
        return action, before, len(again["candidates"]) if again else before
    if action == "close_joint_further":
        f, j, by = int(params["finger"]), int(params["joint"]), float(params["by"])
        blocked = reference_blocked(case, f, j, by)
        label = "blocked" if blocked else "free"
        left = sum(len(o["candidates"]) for o in best["outcomes"] if o["label"] == label)
        return action, before, left
    # regrasp_rotated: turn the truth about the advised point, close the reference hand again
    angle = float(params["angle"])
    about = np.array([params["about_x"], params["about_y"]])
    turned = turn(truth, angle, about)
    try:
        g = refsim.simulate(case.hand, obj, turned)
    except refsim.RefSimError:
        label = "blocked"
        left = sum(len(o["candidates"]) for o in best["outcomes"] if o["label"] == label)
        return action, before, left
    # a candidate is left when one of its poses, turned the same way and closed on by the
    # solver's own simulator, gives the reading the reference gave for the truth
    hand = hand_from_dict(case.hand, "hand")
    part = object_from_dict(obj, "object")
    seen = np.concatenate([np.asarray(r, dtype=float) for r in g.joint_angles])
    left = 0
    for c in out["candidates"]:
        for p in poses_of(c)[0]:
            moved = turn(_pose(p), angle, about)
            try:
                pred = simulate_grasp(hand, part, Pose(*moved))
            except GraspSimulationError:
                continue
            q = np.concatenate([np.asarray(r, dtype=float) for r in pred.joint_angles])
            flags = [list(r) for r in pred.torque_flags] == [list(r) for r in g.torque_flags]
            if flags and float(np.max(np.abs(q - seen))) <= READING_TOL:
                left += 1
                break
    return action, before, left


def turn(pose: tuple[float, ...], angle: float, about: np.ndarray) -> tuple[float, float, float]:
    c, s = math.cos(angle), math.sin(angle)
    x, y = pose[0] - about[0], pose[1] - about[1]
    return (
        float(about[0] + c * x - s * y),
        float(about[1] + s * x + c * y),
        float(pose[2] + angle),
    )


def reference_blocked(case: Any, f: int, j: int, by: float) -> bool:
    import shapely

    hand = refsim._Hand.from_dict(case.hand)
    world = refsim._world_vertices(case.obj, case.pose)
    poly = shapely.Polygon(world)
    for step in np.linspace(0.0, by, 41)[1:]:
        q = [list(r) for r in case.grasp.joint_angles]
        q[f][j] += float(step)
        for body_id, corners in hand.bodies(q):
            if body_id == "palm" or body_id[0] != f or body_id[1] < j:
                continue
            if shapely.Polygon(corners).intersection(poly).area > 1e-12:
                return True
    return False


def evaluate_advice(cases: list[Any], kind: str) -> dict[str, Any]:
    """The first advice of ``options.disambiguation: kind`` applied to every ambiguous grasp."""
    results = []
    ambiguous = 0
    hindsight = 0
    ms: list[float] = []
    for case in cases:
        out, took = answer(with_options(case.request, family_samples=20, disambiguation=kind))
        if out is None or not out.get("ambiguous"):
            continue
        ambiguous += 1
        ms.append(took)
        # every listed action applied alone: the first is the advice's figure, and one of
        # them picked in hindsight bounds any ranking of this answer's advice
        alone = ({**out, "disambiguation": [a]} for a in out.get("disambiguation") or [])
        each = [apply_advice(case, o) for o in alone]
        if each and each[0] is not None:
            results.append(each[0])
            hindsight += any(r is not None and 1 <= r[2] < r[1] for r in each)
    n = len(results)
    by_action: dict[str, list[int]] = {}
    for action, before, after in results:
        by_action.setdefault(action, []).append(int(1 <= after < before))
    return {
        "disambiguation": kind,
        "ambiguous": ambiguous,
        "ambiguous_with_advice": n,
        # fewer, and not none: an outcome no candidate predicted means the truth was lost
        "fewer_left": sum(1 <= a < b for _, b, a in results) / n if n else None,
        "none_left": sum(a == 0 for _, _, a in results),
        "fewer_left_best_in_hindsight": hindsight / n if n else None,
        "by_action": {
            k: {"n": len(v), "fewer_left": sum(v) / len(v)} for k, v in by_action.items()
        },
        "mean_before": float(np.mean([b for _, b, _ in results])) if n else None,
        "mean_after": float(np.mean([a for _, _, a in results])) if n else None,
        # what the advice costs: the whole solve of the ambiguous grasps, advice included
        "solve_ms_p50": float(np.median(ms)) if ms else None,
        "solve_ms_p90": float(np.percentile(ms, 90)) if ms else None,
    }


# -------------------------------------------------------------------------- main


def physics_items(n: int, seed: int) -> list[Any]:
    from graspose.physics.scenarios import random_physics_grasps
    from graspose.wire_json import hand_to_dict

    rng = np.random.default_rng(seed)
    found = random_physics_grasps(rng, n)
    out = []
    noise = np.random.default_rng(seed + 7)
    for sc in found.scenarios:
        hand = hand_to_dict(sc.hand)
        obj = {"id": sc.obj.id, "vertices": [list(v) for v in sc.obj.vertices]}
        angles = [
            [float(a + noise.normal(0.0, SIGMA)) for a in row] for row in sc.grasp.joint_angles
        ]
        body = {
            "hand": hand,
            "objects": [obj],
            "joint_angles": angles,
            "torque_flags": [list(r) for r in sc.grasp.torque_flags],
            "options": {"joint_noise": SIGMA, "closing": "simultaneous"},
        }
        p = sc.grasp.final_pose
        out.append((body, obj, (p.x, p.y, p.theta)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-ve", type=int, default=200)
    ap.add_argument("--n-ev", type=int, default=100)
    ap.add_argument("--n-physics", type=int, default=100)
    ap.add_argument("--n-any", type=int, default=300)
    ap.add_argument("--n-two", type=int, default=40)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--quick", action="store_true", help=f"small sets {QUICK}")
    ap.add_argument("--skip-physics", action="store_true")
    ap.add_argument("--skip-advice", action="store_true")
    ap.add_argument(
        "--only-advice",
        action="store_true",
        help="only the advice part (both kinds), into --out",
    )
    ap.add_argument(
        "--baseline",
        action="store_true",
        help="an older checkout (PYTHONPATH=<old>/service): no prior, no family samples; "
        "implies --skip-advice",
    )
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "ranking.json"))
    args = ap.parse_args()
    if args.quick:
        for k, v in QUICK.items():
            setattr(args, k, v)
    global BASELINE
    BASELINE = args.baseline
    if BASELINE:
        args.skip_advice = True
    t0 = time.perf_counter()
    ve = refsim.random_grasps(np.random.default_rng(args.seed), args.n_ve, ve_only=True)
    ev = refsim.random_grasps(np.random.default_rng(args.seed + 1), args.n_ev, require_ev=True)
    prior_rng = np.random.default_rng(args.seed + 2)
    noise_rng = np.random.default_rng(args.seed + 3)
    out: dict[str, Any] = {
        "invocation": invocation(),
        "machine": machine(
            "2 cores shared with other work: solve times are noisy upper bounds",
            mujoco=mujoco_version(),
        ),
        "source": source(),
        "rules": {
            "prior": "Gaussian, sd 1 cm in x and y and 15 deg in theta; its mean drawn from that "
            "Gaussian around the true pre-grasp pose",
            "match": "same point set within 1e-6 m (noise-free); within 2 mm / 2 deg, or the same "
            "point set within 2 mm (noisy)",
        },
        "sets": {},
    }
    sets = out["sets"]
    if args.only_advice:
        out["advice"] = {kind: evaluate_advice(list(ve) + list(ev), kind) for kind in ADVICE_KINDS}
        for kind, a in out["advice"].items():
            print(f"advice ({kind}): {a}")
        finish(out, Path(args.out), t0)
        return
    sets["ve"] = evaluate([(c.request, c.obj, c.pose) for c in ve], False, prior_rng)
    print_set("ve (noise-free, VE only)", sets["ve"])
    sets["ev"] = evaluate([(c.request, c.obj, c.pose) for c in ev], False, prior_rng)
    print_set("ev (noise-free, an EV contact each)", sets["ev"])
    sets["noisy"] = evaluate(
        [(noisy_body(c, noise_rng), c.obj, c.pose) for c in ve], True, prior_rng
    )
    print_set(f"noisy (ve, sigma {SIGMA})", sets["noisy"])
    if not args.skip_physics:
        sets["physics"] = evaluate(physics_items(args.n_physics, args.seed), True, prior_rng)
        print_set("physics (MuJoCo, simultaneous, sigma 0.003)", sets["physics"])
    if args.n_any > 0:
        mixed = refsim.random_grasps(np.random.default_rng(args.seed + 5), args.n_any)
        any_noise = np.random.default_rng(args.seed + 6)
        sets["noisy_any"] = evaluate(
            [(noisy_body(c, any_noise), c.obj, c.pose) for c in mixed],
            True,
            np.random.default_rng(args.seed + 7),
        )
        print_set(f"noisy_any (any contacts, sigma {SIGMA})", sets["noisy_any"])
    out["two_contacts"] = evaluate_two(
        two_contact_grasps(np.random.default_rng(args.seed + 4), args.n_two)
    )
    print(f"two-contact grasps: {out['two_contacts']}")
    if not args.skip_advice:
        out["advice"] = {kind: evaluate_advice(list(ve) + list(ev), kind) for kind in ADVICE_KINDS}
        for kind, a in out["advice"].items():
            print(f"advice ({kind}): {a}")
    finish(out, Path(args.out), t0)


def print_set(name: str, s: dict[str, Any]) -> None:
    print(
        f"{name}: n {s['n']}, candidates median {s['candidates_median']}, ambiguous "
        f"{pc(s['ambiguous'])}, determinate {pc(s['determinate'])}, with a family "
        f"{pc(s['with_family'])}"
    )
    for label in ("none", "prior"):
        r = s[label]
        print(
            f"  {label:5s} recall {pc(r['recall'])} top-1 {pc(r['top1'])} (ties shared "
            f"{pc(r['top1_ties_shared'])}) solve p50 {r['solve_ms_p50']:.0f} ms p90 "
            f"{r['solve_ms_p90']:.0f} ms"
        )
        print(
            f"    mean p of candidates[0] {r['first_probability_mean']:.3f}; act_on's rule "
            f"(determinate, p >= 0.9) acts on {r['acted']} of {s['n']}, right in "
            f"{r['acted_right']}"
        )
        for b in r["reliability"]:
            print(
                f"    p in [{b['bin'][0]:.1f}, {b['bin'][1]:.1f}): {b['count']:5d} candidates, "
                f"mean p {b['mean_probability']:.3f}, true {b['true_share']:.3f}"
            )
        top = r.get("reliability_when_listed", [])[-1:]
        for b in top:
            print(
                f"    when the truth is listed, p in [{b['bin'][0]:.1f}, {b['bin'][1]:.1f}): "
                f"{b['count']:5d} candidates, mean p {b['mean_probability']:.3f}, "
                f"true {b['true_share']:.3f}"
            )


if __name__ == "__main__":
    main()
