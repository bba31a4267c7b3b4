"""Whether a memory hit for a re-grasp "a little off" answers what a fresh solve answers.

Run ``python bench/memory_equivalence.py [--n 150] [--seed 2026] [--shifts 0.0001 0.0003
0.001] [--noise 1e-6] [--quick] [--out FILE]``.  Writes
``bench/results/memory_equivalence.json`` by default and prints a summary.  It measures the
service as it is (the issue: memory hits must be as complete as a fresh solve); it changes
nothing.

The app is built in process as the tests do (``create_app(Settings())``, embedded store, its
lifespan run) and every body goes to ``POST /v1/poses`` through ``httpx.ASGITransport``.

For every reference grasp (``refsim.random_grasps(rng(seed), n)``, the independent sequential
simulator in ``tests/support/refsim.py``), every shift and every closing strategy
(``options.closing`` ``sequential`` and ``simultaneous``):

1. the hand's memory is cleared (``DELETE /v1/memory/hands/{fingerprint}``), so no answer
   stored for another shift or strategy can be hit;
2. the grasp's own request is sent with ``mode: memory`` and the same ``joint_noise`` and
   ``closing`` as the neighbour below (the options are part of the memory context, so a
   store with other options could never be hit): a miss, which solves and stores;
3. a *neighbour*: the true pose moved by a translation of length ``shift`` (m) in a random
   direction and a rotation uniform in ``[-shift / 0.066, shift / 0.066]`` rad
   (0.3 mm <-> 0.26 deg), re-simulated with ``refsim.simulate`` (a ``RefSimError`` drops the
   neighbour, counted); its body is the grasp's with the neighbour's ``joint_angles`` and
   ``torque_flags``, ``mode: memory``; ``source`` says hit (``memory``) or miss (``solver``);
   whether the neighbour's torque flags equal the grasp's is recorded;
4. the same neighbour body with ``mode: exact`` (a fresh solve).

A hit *mismatches* when the neighbour's true pose is among the exact answer's candidates but
not among the hit's (``missing_truth``), when the exact answer has a candidate the hit lacks
(``exact_has_more``) or when the hit has one the exact answer lacks (``hit_has_extra``);
"among" / "has" = the same object id and the part's placed vertices on the same point set
within 1e-6 m (symmetric parts; ``same_points`` of ``tests/test_real_grasps.py``).  The exact
path's own recall is the share of neighbours whose truth is among its candidates.  Times are
the client's wall time per request (``time.perf_counter`` around the ASGI call) and the
answer's ``stats.solve_ms``.

The neighbour pose is the reference simulator's (sequential) truth; with ``closing:
simultaneous`` the solver models another closing, so its recall there is not expected to be
100 %: the hit/exact comparison is what matters.  The machine this was written for has 2 cores
shared with other work: times are noisy.
"""

from __future__ import annotations

import argparse
import asyncio
import copy
import math
import sys
import time
from collections import Counter
from datetime import date
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from report import finish, fmt, machine, pc, pct, source  # noqa: E402

from graspose.app.memory import hand_fingerprint  # noqa: E402
from graspose.app.settings import Settings  # noqa: E402
from graspose.core.geometry import world_from_object  # noqa: E402
from graspose.rest import create_app  # noqa: E402
from graspose.wire_json import parse_pose_request  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "memory_equivalence.json"
STRATEGIES = ("sequential", "simultaneous")
EXACT_TOL = 1e-6  # m, vertex-set test
ROT_PER_M = 1.0 / 0.066  # rad of rotation per m of shift (0.3 mm <-> 0.26 deg)
QUICK_N = 20


# ----------------------------------------------------------------------------- helpers


def _share(num: int, den: int) -> float | None:
    return num / den if den else None


def placed(obj: dict[str, Any], pose: tuple[float, float, float]) -> np.ndarray:
    return world_from_object(np.asarray(obj["vertices"], dtype=float), np.asarray(pose))


def same_points(
    obj: dict[str, Any], a: tuple[float, float, float], b: tuple[float, float, float]
) -> bool:
    """Whether two poses put the part's vertices on one point set within EXACT_TOL."""
    d = np.linalg.norm(placed(obj, a)[:, None] - placed(obj, b)[None], axis=-1)
    return bool(d.min(axis=1).max() <= EXACT_TOL and d.min(axis=0).max() <= EXACT_TOL)


def pose_of(cand: dict[str, Any]) -> tuple[float, float, float]:
    p = cand["pose"]
    return (float(p["x"]), float(p["y"]), float(p["theta"]))


def has_pose(
    obj: dict[str, Any], cands: list[dict[str, Any]], pose: tuple[float, float, float]
) -> bool:
    return any(c["object_id"] == obj["id"] and same_points(obj, pose_of(c), pose) for c in cands)


def lacking(obj: dict[str, Any], have: list[dict[str, Any]], other: list[dict[str, Any]]) -> int:
    """How many of ``have``'s candidates ``other`` has no equal of (same id, same point set)."""
    n = 0
    for c in have:
        if not any(
            o["object_id"] == c["object_id"] and same_points(obj, pose_of(o), pose_of(c))
            for o in other
        ):
            n += 1
    return n


def neighbour_pose(
    rng: np.random.Generator, pose: tuple[float, float, float], shift: float
) -> tuple[float, float, float]:
    phi = rng.uniform(0.0, 2.0 * math.pi)
    dth = rng.uniform(-1.0, 1.0) * shift * ROT_PER_M
    return (pose[0] + shift * math.cos(phi), pose[1] + shift * math.sin(phi), pose[2] + dth)


def body_for(
    request: dict[str, Any],
    angles: list[list[float]],
    flags: list[list[bool]],
    mode: str,
    closing: str,
    noise: float,
) -> dict[str, Any]:
    out = copy.deepcopy(request)
    out["joint_angles"] = [list(map(float, q)) for q in angles]
    out["torque_flags"] = [list(map(bool, f)) for f in flags]
    opts = out.setdefault("options", {})
    opts["mode"] = mode
    opts["closing"] = closing
    opts["joint_noise"] = noise
    return out


async def post(
    client: httpx.AsyncClient, body: dict[str, Any]
) -> tuple[dict[str, Any] | None, float, str | None]:
    t0 = time.perf_counter()
    try:
        r = await client.post("/v1/poses", json=body)
    except Exception as exc:  # a benchmark records a failure and goes on
        return None, 1e3 * (time.perf_counter() - t0), f"{type(exc).__name__}: {exc}"
    ms = 1e3 * (time.perf_counter() - t0)
    if r.status_code != 200:
        return None, ms, f"HTTP {r.status_code}: {r.text[:300]}"
    return r.json(), ms, None


# ----------------------------------------------------------------------------- run


async def run(args: argparse.Namespace, cases: list[Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    app = create_app(Settings())
    rng = np.random.default_rng(args.seed + 1000)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(
            transport=transport, base_url="http://graspose", timeout=120.0
        ) as client:
            t_last = time.perf_counter()
            for i, case in enumerate(cases):
                hand_fp = hand_fingerprint(parse_pose_request(case.request).hand)
                for shift in args.shifts:
                    npose = neighbour_pose(rng, case.pose, shift)
                    try:
                        ng = refsim.simulate(case.hand, case.obj, npose)
                    except refsim.RefSimError as exc:
                        for closing in STRATEGIES:
                            rows.append(
                                {
                                    "case": i,
                                    "shift": shift,
                                    "closing": closing,
                                    "refsim_error": str(exc)[:200],
                                }
                            )
                        continue
                    flags_same = [list(map(bool, f)) for f in ng.torque_flags] == [
                        list(map(bool, f)) for f in case.grasp.torque_flags
                    ]
                    dq = max(
                        abs(a - b)
                        for qa, qb in zip(ng.joint_angles, case.grasp.joint_angles, strict=True)
                        for a, b in zip(qa, qb, strict=True)
                    )
                    for closing in STRATEGIES:
                        row = await one_trial(client, case, hand_fp, npose, ng, closing, args.noise)
                        row.update(
                            {
                                "case": i,
                                "shift": shift,
                                "closing": closing,
                                "flags_same": flags_same,
                                "max_dq": dq,
                                "shape": case.shape,
                            }
                        )
                        rows.append(row)
                if time.perf_counter() - t_last > 20 or i + 1 == len(cases):
                    t_last = time.perf_counter()
                    hits = sum(r.get("hit", False) for r in rows)
                    bad = sum(r.get("mismatch", False) for r in rows)
                    print(
                        f"  {i + 1}/{len(cases)} grasps, {len(rows)} trials, {hits} hits, "
                        f"{bad} mismatching",
                        flush=True,
                    )
    return rows


async def one_trial(
    client: httpx.AsyncClient,
    case: Any,
    hand_fp: str,
    npose: tuple[float, float, float],
    ng: Any,
    closing: str,
    noise: float,
) -> dict[str, Any]:
    row: dict[str, Any] = {}
    r = await client.delete(f"/v1/memory/hands/{hand_fp}")
    if r.status_code != 200:
        row["error"] = f"clear: HTTP {r.status_code}: {r.text[:200]}"
        return row
    store = body_for(
        case.request, case.grasp.joint_angles, case.grasp.torque_flags, "memory", closing, noise
    )
    first, _, err = await post(client, store)
    if err is not None or first is None:
        row["error"] = f"store: {err}"
        return row
    row["store_source"] = first["source"]
    nb_mem = body_for(case.request, ng.joint_angles, ng.torque_flags, "memory", closing, noise)
    nb_exact = body_for(case.request, ng.joint_angles, ng.torque_flags, "exact", closing, noise)
    mem, mem_ms, err = await post(client, nb_mem)
    if err is not None or mem is None:
        row["error"] = f"memory: {err}"
        return row
    exact, exact_ms, err = await post(client, nb_exact)
    if err is not None or exact is None:
        row["error"] = f"exact: {err}"
        return row
    obj = case.obj
    mc, ec = mem["candidates"], exact["candidates"]
    truth_exact = has_pose(obj, ec, npose)
    truth_mem = has_pose(obj, mc, npose)
    exact_more = lacking(obj, ec, mc)
    hit_extra = lacking(obj, mc, ec)
    hit = mem["source"] == "memory"
    row.update(
        {
            "hit": hit,
            "mem_ms": mem_ms,
            "exact_ms": exact_ms,
            "mem_solve_ms": mem["stats"]["solve_ms"],
            "exact_solve_ms": exact["stats"]["solve_ms"],
            "mem_candidates": len(mc),
            "exact_candidates": len(ec),
            "mem_complete": bool(mem["complete"]),
            "exact_complete": bool(exact["complete"]),
            "truth_in_exact": truth_exact,
            "truth_in_mem": truth_mem,
            "exact_has_more": exact_more,
            "hit_has_extra": hit_extra,
            "missing_truth": truth_exact and not truth_mem,
        }
    )
    row["mismatch"] = bool(row["missing_truth"] or exact_more or hit_extra)
    return row


# ----------------------------------------------------------------------------- summary


def summarise(rows: list[dict[str, Any]], shift: float, closing: str) -> dict[str, Any]:
    sel = [r for r in rows if r["shift"] == shift and r["closing"] == closing]
    ok = [r for r in sel if "hit" in r]
    hits = [r for r in ok if r["hit"]]
    misses = [r for r in ok if not r["hit"]]
    bad = [r for r in hits if r["mismatch"]]
    return {
        "shift_m": shift,
        "closing": closing,
        "trials": len(sel),
        "refsim_errors": sum("refsim_error" in r for r in sel),
        "refsim_error_kinds": dict(
            Counter(r["refsim_error"] for r in sel if "refsim_error" in r).most_common()
        ),
        "request_errors": sum("error" in r for r in sel),
        "request_error_example": next((r["error"] for r in sel if "error" in r), None),
        "pairs": len(ok),
        "flags_same": sum(r["flags_same"] for r in ok),
        "hits": len(hits),
        "hit_rate": _share(len(hits), len(ok)),
        "hits_flags_same": sum(r["flags_same"] for r in hits),
        "hit_rate_flags_same": _share(
            sum(r["flags_same"] for r in hits), sum(r["flags_same"] for r in ok)
        ),
        "hits_missing_truth": sum(r["missing_truth"] for r in hits),
        "hits_fewer_than_exact": sum(r["exact_has_more"] > 0 for r in hits),
        "hits_with_extra": sum(r["hit_has_extra"] > 0 for r in hits),
        "hits_mismatching": len(bad),
        "hit_mismatch_rate": _share(len(bad), len(hits)),
        "hits_incomplete": sum(not r["mem_complete"] for r in hits),
        "exact_incomplete": sum(not r["exact_complete"] for r in ok),
        "misses_mismatching": sum(r["mismatch"] for r in misses),
        "exact_recall": _share(sum(r["truth_in_exact"] for r in ok), len(ok)),
        "hit_recall": _share(sum(r["truth_in_mem"] for r in hits), len(hits)),
        "exact_recall_on_hits": _share(sum(r["truth_in_exact"] for r in hits), len(hits)),
        "hit_ms_p50": pct([r["mem_ms"] for r in hits], 50),
        "miss_ms_p50": pct([r["mem_ms"] for r in misses], 50),
        "exact_ms_p50": pct([r["exact_ms"] for r in ok], 50),
        "exact_ms_p50_on_hits": pct([r["exact_ms"] for r in hits], 50),
        "hit_solve_ms_p50": pct([r["mem_solve_ms"] for r in hits], 50),
        "exact_solve_ms_p50": pct([r["exact_solve_ms"] for r in ok], 50),
        "mismatch_examples": [
            {
                k: r[k]
                for k in (
                    "case",
                    "shape",
                    "max_dq",
                    "mem_candidates",
                    "exact_candidates",
                    "truth_in_exact",
                    "truth_in_mem",
                    "exact_has_more",
                    "hit_has_extra",
                )
            }
            for r in bad[:10]
        ],
    }


def print_summary(out: dict[str, Any]) -> None:
    m = out["machine"]
    print(
        f"machine: {m['platform']}, {m['cpu_count']} cpus, python {m['python']}, load "
        f"{m['loadavg_start']} -> {m.get('loadavg_end')}"
    )
    print(
        f"{out['grasps']} reference grasps (seed {out['seed']}), joint_noise {out['noise']}, "
        f"wall {out['wall_s']:.0f} s"
    )
    head = (
        f"{'shift':>7s} {'closing':12s} {'pairs':>5s} {'hits':>5s} {'hit%':>6s} "
        f"{'noTruth':>7s} {'fewer':>5s} {'extra':>5s} {'bad':>4s} {'bad%':>6s} "
        f"{'exRecall':>8s} {'hitRecall':>9s} {'hit p50':>8s} {'exact p50':>9s}"
    )
    print(head)
    for s in out["summary"]:
        print(
            f"{1e3 * s['shift_m']:5.2f}mm {s['closing']:12s} {s['pairs']:5d} {s['hits']:5d} "
            f"{pc(s['hit_rate']):>6s} {s['hits_missing_truth']:7d} "
            f"{s['hits_fewer_than_exact']:5d} {s['hits_with_extra']:5d} "
            f"{s['hits_mismatching']:4d} {pc(s['hit_mismatch_rate']):>6s} "
            f"{pc(s['exact_recall']):>8s} {pc(s['hit_recall']):>9s} "
            f"{fmt(s['hit_ms_p50']):>6s}ms {fmt(s['exact_ms_p50']):>7s}ms"
        )
    print(
        "  noTruth: hits lacking the truth the exact answer has; fewer: hits lacking an exact "
        "candidate; extra: hits with a candidate exact lacks; bad: any of these"
    )
    for s in out["summary"]:
        extra = []
        if s["refsim_errors"] or s["request_errors"]:
            extra.append(
                f"refsim errors {s['refsim_errors']}, request errors {s['request_errors']}"
            )
        for kind, k in s["refsim_error_kinds"].items():
            extra.append(f"refsim {k}x {kind!r}")
        extra.append(
            f"flags same {s['flags_same']}/{s['pairs']}, hit rate when flags same "
            f"{pc(s['hit_rate_flags_same'])}; exact incomplete {s['exact_incomplete']}, "
            f"hits incomplete {s['hits_incomplete']}, misses mismatching "
            f"{s['misses_mismatching']}"
        )
        print(f"  {1e3 * s['shift_m']:.2f}mm {s['closing']}: " + "; ".join(extra))


# ----------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=150, help="reference grasps")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument(
        "--shifts", type=float, nargs="+", default=[0.0001, 0.0003, 0.001], help="m"
    )
    parser.add_argument("--noise", type=float, default=1e-6, help="options.joint_noise (rad)")
    parser.add_argument("--quick", action="store_true", help=f"smoke run, n = {QUICK_N}")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    if args.quick:
        args.n = QUICK_N

    t_all = time.perf_counter()
    out: dict[str, Any] = {
        "command": "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]),
        "date": date.today().isoformat(),
        "seed": args.seed,
        "quick": args.quick,
        "noise": args.noise,
        "shifts_m": args.shifts,
        "machine": machine(
            "2 cores shared with other work while this ran; times are noisy",
            httpx=httpx.__version__,
        ),
        "source": source(),
        "rules": {
            "neighbour": "true pose + translation of length shift in a random direction + "
            "rotation uniform in [-shift/0.066, shift/0.066] rad, re-simulated by refsim",
            "store": "hand memory cleared, then the grasp's own reading sent with mode memory "
            "and the neighbour's options (closing, joint_noise)",
            "same": f"same object id and placed vertex set within {EXACT_TOL:g} m",
            "mismatch": "a hit lacking the truth the exact answer has, lacking an exact "
            "candidate, or having a candidate the exact answer lacks",
            "times": "client wall time per POST /v1/poses through httpx.ASGITransport",
        },
        "target": "0 mismatching hits",
    }
    t0 = time.perf_counter()
    cases = refsim.random_grasps(np.random.default_rng(args.seed), args.n)
    gen_s = time.perf_counter() - t0
    print(f"{len(cases)} reference grasps generated in {gen_s:.1f} s", flush=True)
    out["grasps"] = len(cases)
    out["generation_s"] = gen_s
    rows = asyncio.run(run(args, list(cases)))
    out["summary"] = [summarise(rows, s, c) for s in args.shifts for c in STRATEGIES]
    out["rows"] = rows
    finish(out, args.out, t_all)
    print()
    print_summary(out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
