"""Whether the memory answers a re-grasp "a little off", and its repeat, as a fresh solve does.

Run ``python bench/memory_equivalence.py [--n 150] [--seed 2026] [--shifts 0.0001 0.0003
0.001] [--noise 1e-6 0.001] [--neighbours 4] [--quick] [--rows] [--out FILE]``.  Writes
``bench/results/memory_equivalence.json`` by default and prints a summary (issue 17: every
hit must be as complete as a fresh solve).

The app is built in process as the tests do (``create_app(Settings(memory_local_answers=0))``,
embedded store, its lifespan run: every hit is the store's entry re-solved, not an answer the
replica kept) and every body goes to ``POST /v1/poses`` through ``httpx.ASGITransport``.

For every reference grasp (``refsim.random_grasps(rng(seed), n)``, the independent sequential
simulator in ``tests/support/refsim.py``), every declared noise, every closing strategy
(``options.closing`` ``sequential`` and ``simultaneous``) and every shift:

1. the hand's memory is cleared (``DELETE /v1/memory/hands/{fingerprint}``);
2. the grasp's own reading is sent with ``mode: memory`` (a miss: it solves and stores);
3. ``--neighbours`` re-grasps follow, each the true pose moved by a translation of length
   ``shift`` (m) in a random direction (away from the palm for a part resting on it) and a
   rotation uniform in ``[-shift / 0.066, shift / 0.066]`` rad (0.3 mm <-> 0.26 deg),
   re-simulated with ``refsim.simulate`` (a ``RefSimError`` drops it, counted).  Each is
   sent with ``mode: memory`` (``source`` tells a hit, ``memory``, from a miss, ``solver``:
   a *neighbour hit* is an answer from another reading's entry, which the memory never
   gives, docs/memory.md), then sent again, as a retry or another robot would (a *repeat*);
4. every repeat that was a hit is compared with the same body in ``mode: exact`` (a fresh
   solve).

Under a declared noise above 1e-5 rad every reading sent (the grasp's and the neighbours')
has Gaussian noise of that sigma added to each joint angle, as an encoder would give it.

A hit *mismatches* when the exact answer has a candidate the hit lacks, or the hit has one
the exact answer lacks (``missing_truth`` when the lacking one is the true pose); "has" =
the same object id and the part's placed vertices on the same point set within 1e-6 m, or
under a declared noise within half the solver's distance tolerance (``pose_tolerance``), the
truth within four times that (symmetric parts; ``same_points`` of
``tests/core/test_real_grasps.py``).  Times are the client's
wall time per request (``time.perf_counter`` around the ASGI call).

The neighbour pose is the reference simulator's (sequential) truth; with ``closing:
simultaneous`` the solver models another closing, so its recall there is not expected to be
100 %: the hit/exact comparison is what matters.  The machine this was written for has 2 cores
shared with other work: times are noisy.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from report import finish, fmt, invocation, machine, pc, pct, source  # noqa: E402

from graspose.app.memory import hand_fingerprint  # noqa: E402
from graspose.app.settings import Settings  # noqa: E402
from graspose.rest import create_app  # noqa: E402
from graspose.wire_json import parse_pose_request  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402
from support.neighbours import (  # type: ignore[import-not-found]  # noqa: E402
    body_for,
    has_pose,
    lacking,
    neighbour_pose,
    pose_tolerance,
)

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "memory_equivalence.json"
STRATEGIES = ("sequential", "simultaneous")
QUICK_N = 20


# ----------------------------------------------------------------------------- helpers


def _share(num: int, den: int) -> float | None:
    return num / den if den else None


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
    app = create_app(Settings(memory_local_answers=0))
    rng = np.random.default_rng(args.seed + 1000)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(
            transport=transport, base_url="http://graspose", timeout=120.0
        ) as client:
            t_last = time.perf_counter()
            for i, case in enumerate(cases):
                hand_fp = hand_fingerprint(parse_pose_request(case.request).hand)
                for noise in args.noise:
                    for closing in STRATEGIES:
                        for shift in args.shifts:
                            trial = Trial(client, case, hand_fp, closing, noise, shift, rng)
                            for row in await trial.run(args.neighbours):
                                row.update(
                                    {
                                        "case": i,
                                        "shift": shift,
                                        "closing": closing,
                                        "noise": noise,
                                        "shape": case.shape,
                                    }
                                )
                                rows.append(row)
                if time.perf_counter() - t_last > 30 or i + 1 == len(cases):
                    t_last = time.perf_counter()
                    hits = sum(r.get("hit", False) for r in rows)
                    bad = sum(r.get("mismatch", False) for r in rows)
                    print(
                        f"  {i + 1}/{len(cases)} grasps, {len(rows)} neighbours, {hits} hits, "
                        f"{bad} mismatching",
                        flush=True,
                    )
    return rows


NOISY = 1e-5  # rad: declared noise above this perturbs every reading sent


class Trial:
    """One reference grasp's stored reading and its neighbours, at one noise, closing, shift."""

    def __init__(
        self,
        client: httpx.AsyncClient,
        case: Any,
        hand_fp: str,
        closing: str,
        noise: float,
        shift: float,
        rng: np.random.Generator,
    ) -> None:
        self.client, self.case, self.hand_fp = client, case, hand_fp
        self.closing, self.noise, self.shift, self.rng = closing, noise, shift, rng
        self.tol = pose_tolerance(case.request, noise)

    def angles(self, angles: list[list[float]]) -> list[list[float]]:
        if self.noise <= NOISY:
            return [list(map(float, q)) for q in angles]
        return [[float(a + self.rng.normal(0.0, self.noise)) for a in q] for q in angles]

    def body(self, angles: list[list[float]], flags: list[list[bool]], mode: str) -> dict[str, Any]:
        out: dict[str, Any] = body_for(
            self.case.request, angles, flags, mode, self.closing, self.noise
        )
        return out

    async def run(self, neighbours: int) -> list[dict[str, Any]]:
        case = self.case
        r = await self.client.delete(f"/v1/memory/hands/{self.hand_fp}")
        if r.status_code != 200:
            return [{"error": f"clear: HTTP {r.status_code}: {r.text[:200]}"}]
        stored = self.body(self.angles(case.grasp.joint_angles), case.grasp.torque_flags, "memory")
        first, _, err = await post(self.client, stored)
        if err is not None or first is None:
            return [{"error": f"store: {err}"}]
        rows = []
        for _ in range(neighbours):
            npose = neighbour_pose(self.rng, case.pose, self.shift, bool(case.resting))
            try:
                ng = refsim.simulate(case.hand, case.obj, npose)
            except refsim.RefSimError as exc:
                rows.append({"refsim_error": str(exc)[:200]})
                continue
            row = await self.neighbour(npose, ng)
            row["flags_same"] = [list(map(bool, f)) for f in ng.torque_flags] == [
                list(map(bool, f)) for f in case.grasp.torque_flags
            ]
            row["max_dq"] = max(
                abs(a - b)
                for qa, qb in zip(ng.joint_angles, case.grasp.joint_angles, strict=True)
                for a, b in zip(qa, qb, strict=True)
            )
            rows.append(row)
        return rows

    async def neighbour(self, npose: tuple[float, float, float], ng: Any) -> dict[str, Any]:
        angles = self.angles(ng.joint_angles)
        body = self.body(angles, ng.torque_flags, "memory")
        first, first_ms, err = await post(self.client, body)
        if err is not None or first is None:
            return {"error": f"memory: {err}"}
        mem, mem_ms, err = await post(self.client, body)
        if err is not None or mem is None:
            return {"error": f"memory (repeat): {err}"}
        hit = mem["source"] == "memory"
        row: dict[str, Any] = {
            "neighbour_hit": first["source"] == "memory",
            "first_ms": first_ms,
            "hit": hit,
            "mem_ms": mem_ms,
            "mem_candidates": len(mem["candidates"]),
            "mem_complete": bool(mem["complete"]),
            "truth_in_mem": has_pose(self.case.obj, mem["candidates"], npose, 4.0 * self.tol),
            "mismatch": False,
        }
        if not hit:
            return row
        exact, exact_ms, err = await post(self.client, self.body(angles, ng.torque_flags, "exact"))
        if err is not None or exact is None:
            return {"error": f"exact: {err}"}
        obj = self.case.obj
        mc, ec = mem["candidates"], exact["candidates"]
        truth_exact = has_pose(obj, ec, npose, 4.0 * self.tol)
        exact_more = lacking(obj, ec, mc, self.tol)
        hit_extra = lacking(obj, mc, ec, self.tol)
        row.update(
            {
                "exact_ms": exact_ms,
                "exact_candidates": len(ec),
                "exact_complete": bool(exact["complete"]),
                "truth_in_exact": truth_exact,
                "exact_has_more": exact_more,
                "hit_has_extra": hit_extra,
                "missing_truth": truth_exact and not row["truth_in_mem"],
                "mismatch": bool(exact_more or hit_extra),
            }
        )
        return row


# ----------------------------------------------------------------------------- summary


def summarise(rows: list[dict[str, Any]], **where: Any) -> dict[str, Any]:
    sel = [r for r in rows if all(r.get(k) == v for k, v in where.items())]
    ok = [r for r in sel if "hit" in r]
    hits = [r for r in ok if r["hit"]]
    bad = [r for r in hits if r["mismatch"]]
    return {
        **where,
        "neighbours": len(sel),
        "refsim_errors": sum("refsim_error" in r for r in sel),
        "request_errors": sum("error" in r for r in sel),
        "request_error_example": next((r["error"] for r in sel if "error" in r), None),
        "pairs": len(ok),
        "flags_same": sum(r["flags_same"] for r in ok),
        "neighbour_hits": sum(r["neighbour_hit"] for r in ok),
        "hits": len(hits),
        "hit_rate": _share(len(hits), len(ok)),
        "hits_missing_truth": sum(r["missing_truth"] for r in hits),
        "hits_fewer_than_exact": sum(r["exact_has_more"] > 0 for r in hits),
        "hits_with_extra": sum(r["hit_has_extra"] > 0 for r in hits),
        "hits_mismatching": len(bad),
        "hits_incomplete": sum(not r["mem_complete"] for r in hits),
        "exact_incomplete_on_hits": sum(not r["exact_complete"] for r in hits),
        "exact_recall_on_hits": _share(sum(r["truth_in_exact"] for r in hits), len(hits)),
        "hit_recall": _share(sum(r["truth_in_mem"] for r in hits), len(hits)),
        "hit_ms_p50": pct([r["mem_ms"] for r in hits], 50),
        "hit_ms_p90": pct([r["mem_ms"] for r in hits], 90),
        "miss_ms_p50": pct([r["first_ms"] for r in ok if not r["neighbour_hit"]], 50),
        "exact_ms_p50_on_hits": pct([r["exact_ms"] for r in hits], 50),
        "mismatch_examples": [
            {
                k: r[k]
                for k in (
                    "case",
                    "shape",
                    "noise",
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
        f"{out['grasps']} reference grasps (seed {out['seed']}), {out['neighbours']} neighbours "
        f"each per (noise, closing, shift), wall {out['wall_s']:.0f} s"
    )
    head = (
        f"{'shift':>7s} {'noise':>7s} {'closing':12s} {'pairs':>5s} {'nbHit':>5s} "
        f"{'hits':>5s} {'hit%':>6s} {'noTruth':>7s} {'fewer':>5s} {'extra':>5s} {'bad':>4s} "
        f"{'miss p50':>8s} {'hit p50':>8s} {'exact p50':>9s}"
    )
    print(head)
    for s in out["summary"]:
        print(
            f"{1e3 * s['shift']:5.2f}mm {s.get('noise', 'all')!s:>7s} "
            f"{s.get('closing', 'both'):12s} {s['pairs']:5d} {s['neighbour_hits']:5d} "
            f"{s['hits']:5d} {pc(s['hit_rate']):>6s} {s['hits_missing_truth']:7d} "
            f"{s['hits_fewer_than_exact']:5d} {s['hits_with_extra']:5d} "
            f"{s['hits_mismatching']:4d} {fmt(s['miss_ms_p50']):>6s}ms "
            f"{fmt(s['hit_ms_p50']):>6s}ms {fmt(s['exact_ms_p50_on_hits']):>7s}ms"
        )
    print(
        "  nbHit: neighbours answered from another reading's entry (never expected); hits: "
        "repeats of the neighbour's reading answered from memory; noTruth: hits lacking the "
        "truth the exact answer has; fewer: hits lacking an exact candidate; extra: hits "
        "with a candidate exact lacks; bad: any of these"
    )
    errors = sum(s["refsim_errors"] + s["request_errors"] for s in out["summary"])
    if errors:
        print(f"  refsim / request errors: {errors}")


# ----------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=150, help="reference grasps")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument(
        "--shifts", type=float, nargs="+", default=[0.0001, 0.0003, 0.001], help="m"
    )
    parser.add_argument(
        "--noise", type=float, nargs="+", default=[1e-6, 0.001], help="options.joint_noise (rad)"
    )
    parser.add_argument("--neighbours", type=int, default=4, help="re-grasps per stored grasp")
    parser.add_argument("--quick", action="store_true", help=f"smoke run, n = {QUICK_N}")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--rows", action="store_true", help="write every neighbour's row")
    parser.add_argument(
        "--resummarise",
        action="store_true",
        help="recompute --out's summary from its rows (a run written with --rows)",
    )
    args = parser.parse_args()
    if args.resummarise:
        resummarise(args.out)
        return
    if args.quick:
        args.n = QUICK_N

    t_all = time.perf_counter()
    out: dict[str, Any] = {
        **invocation(),
        "seed": args.seed,
        "quick": args.quick,
        "noise": args.noise,
        "neighbours": args.neighbours,
        "shifts_m": args.shifts,
        "machine": machine(
            "2 cores shared with other work while this ran; times are noisy",
            httpx=httpx.__version__,
        ),
        "source": source(),
        "rules": {
            "neighbour": "true pose + translation of length shift in a random direction + "
            "rotation uniform in [-shift/0.066, shift/0.066] rad, re-simulated by refsim",
            "store": "hand memory cleared, then the grasp's own reading sent with mode memory; "
            "each neighbour sent with mode memory, then again (the repeat)",
            "noise": f"declared noise above {NOISY:g} rad: Gaussian noise of that sigma added "
            "to every joint angle sent",
            "same": "same object id and placed vertex set within 1e-06 m, or under "
            "noise half the solver's distance tolerance; the truth within 4 times that",
            "mismatch": "a hit (neighbour or repeat) lacking a candidate of the exact answer on "
            "the same reading, or having one it lacks",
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
    out["summary"] = summaries(rows, args.shifts, args.noise)
    # every row with --rows (megabytes for a full run); else the mismatching hits only
    out["rows_kept"] = "all" if args.rows else "mismatching hits"
    out["rows"] = rows if args.rows else [r for r in rows if r.get("mismatch")]
    finish(out, args.out, t_all)
    print()
    print_summary(out)
    print(f"wrote {args.out}")


def summaries(rows: list[dict[str, Any]], shifts: list[float], noise: list[float]) -> Any:
    return [summarise(rows, shift=s) for s in shifts] + [
        summarise(rows, shift=s, noise=n, closing=c)
        for s in shifts
        for n in noise
        for c in STRATEGIES
    ]


def resummarise(path: Path) -> None:
    """Recompute the summary of a written run from its rows (rewrites the file)."""
    out = json.loads(path.read_text())
    out["summary"] = summaries(out["rows"], out["shifts_m"], out["noise"])
    path.write_text(json.dumps(out, indent=2) + "\n")
    print_summary(out)


if __name__ == "__main__":
    main()
