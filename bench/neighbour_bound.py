"""What a memory hit for a *neighbouring* reading would cost if it had to be provably complete.

Run ``python bench/neighbour_bound.py [--n 60] [--seed 17] [--shift 0.0003] [--out FILE]``.
Writes ``bench/results/neighbour_bound.json`` and prints a summary (issue 17).

For every reference grasp (``refsim.random_grasps``, the independent simulator of the tests)
one neighbour is made as the memory's tests make them (the part moved by ``--shift`` m and up
to ``shift / 0.066`` rad, re-simulated by refsim); pairs whose torque flags differ are
skipped (they never share a memory key).  With ``q`` the stored grasp's joint angles and
``q'`` the neighbour's, it measures, at ``joint_noise`` 1e-6:

- ``D``: the largest distance any hand body corner moves between ``q`` and ``q'``.  Any
  certificate that an interpretation the stored solve rejected stays rejected at ``q'`` must
  allow at least this much: it is the real displacement, not a bound on it.
- ``T'``: the hypothesis triples a fresh solve at ``q'`` places (those passing its pairwise
  distance test); ``W``: the triples at ``q`` passing that test widened by ``2 D`` (and the
  orientation masks by the largest joint change), the smallest set an entry would have to
  keep so that no triple of ``T'`` is missing from it; whether ``T'`` is inside ``W``
  (hypotheses matched by their features, not their indices).
- the time of the fresh solve at ``q'`` (median of three) and of its enumeration alone:
  the request state, the hypothesis tables, the pairwise test and the triples.  The rest is
  placing ``T'``, verifying the placements and ranking the answer.

A triple of ``T'`` passes the pairwise test at ``q'`` by definition, so a pairwise margin
cannot certify that it still fails there: a provably complete hit has to place and verify
every triple of ``T'``, as the fresh solve does, and rank the answer as it does.  What it can
save is the enumeration; the figures say how much that is.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "bench")]

from report import finish, invocation, machine, source  # noqa: E402

from graspose.core.geometry.kinematics import hand_geometry  # noqa: E402
from graspose.core.solver.hypotheses import (  # noqa: E402
    Hypotheses,
    build_hypotheses,
    consistent_triples,
    pair_consistency,
)
from graspose.core.solver.search import (  # noqa: E402
    anchor_bodies,
    orientation_slack,
    request_state,
    solve,
)
from graspose.wire_json import parse_pose_request  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402
from support.neighbours import body_for, neighbour_pose  # type: ignore[import-not-found]  # noqa: E402

DEFAULT_OUT = ROOT / "bench" / "results" / "neighbour_bound.json"
NOISE = 1e-6
Key = tuple[int, int, int, int, int, int]


def _keys(h: Hypotheses) -> list[Key]:
    return list(
        zip(
            h.kind.tolist(),
            h.vertex.tolist(),
            h.body.tolist(),
            h.face.tolist(),
            h.corner.tolist(),
            h.edge.tolist(),
            strict=True,
        )
    )


def _triples(req: Any, widen: float, turn: float) -> tuple[set[tuple[str, frozenset[Key]]], float]:
    """Every placed triple of ``req`` (pair slack widened by ``widen`` m, orientations by
    ``turn`` rad), by features, and the time of the enumeration (s)."""
    t0 = time.perf_counter()
    closing = req.options.closing_for(req.hand)
    state = request_state(req.hand, req.reading, NOISE, closing)
    anchors = anchor_bodies(req.hand, state.geo, req.reading)
    out: set[tuple[str, frozenset[Key]]] = set()
    for obj in req.objects:
        hyps, _ = build_hypotheses(
            state.geo,
            obj.vertex_array,
            "inner",
            anchors,
            state.tol.distance,
            orientation_slack(NOISE) + turn,
        )
        if hyps.size < 3:
            continue
        adj = pair_consistency(hyps, 2.0 * state.tol.distance + widen)
        triples, _, _ = consistent_triples(adj, hyps.theta_mask, hyps.n_anchor, 0, 1 << 60)
        keys = _keys(hyps)
        out.update((obj.id, frozenset(keys[i] for i in row)) for row in triples.tolist())
    return out, time.perf_counter() - t0


def measure(case: Any, rng: np.random.Generator, shift: float) -> dict[str, Any] | None:
    npose = neighbour_pose(rng, case.pose, shift, bool(case.resting))
    try:
        ng = refsim.simulate(case.hand, case.obj, npose)
    except refsim.RefSimError:
        return None
    if [list(map(bool, f)) for f in ng.torque_flags] != [
        list(map(bool, f)) for f in case.grasp.torque_flags
    ]:
        return None
    closing = "sequential"
    stored = parse_pose_request(
        body_for(case.request, case.grasp.joint_angles, ng.torque_flags, "exact", closing, NOISE)
    )
    query = parse_pose_request(
        body_for(case.request, ng.joint_angles, ng.torque_flags, "exact", closing, NOISE)
    )
    corners_q = hand_geometry(stored.hand, stored.reading.joint_angles).corners
    corners_p = hand_geometry(query.hand, query.reading.joint_angles).corners
    moved = float(np.linalg.norm(corners_p - corners_q, axis=-1).max())
    turn = max(
        float(np.abs(np.asarray(a) - np.asarray(b)).sum())
        for a, b in zip(stored.reading.joint_angles, query.reading.joint_angles, strict=True)
    )
    fresh_set, _ = _triples(query, 0.0, 0.0)
    wide_set, _ = _triples(stored, 2.0 * moved, turn)
    solve_s, enum_s = [], []
    for _ in range(3):
        reading = dataclasses.replace(query.reading)  # a new request each time (no memo)
        t0 = time.perf_counter()
        solve(query.hand, query.objects, reading, query.options)
        solve_s.append(time.perf_counter() - t0)
        q2 = dataclasses.replace(query, reading=dataclasses.replace(query.reading))
        enum_s.append(_triples(q2, 0.0, 0.0)[1])
    return {
        "moved_mm": moved * 1e3,
        "max_dq": max(
            abs(a - b)
            for qa, qb in zip(ng.joint_angles, case.grasp.joint_angles, strict=True)
            for a, b in zip(qa, qb, strict=True)
        ),
        "fresh_triples": len(fresh_set),
        "widened_triples": len(wide_set),
        "covered": fresh_set <= wide_set,
        "solve_ms": float(np.median(solve_s)) * 1e3,
        "enumeration_ms": float(np.median(enum_s)) * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="reference grasps (default 60)")
    ap.add_argument("--seed", type=int, default=17, help="grasp seed (default 17)")
    ap.add_argument("--shift", type=float, default=3e-4, help="neighbour shift, m (default 3e-4)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    args = ap.parse_args()
    started = time.perf_counter()
    cases = refsim.random_grasps(np.random.default_rng(args.seed), args.n)
    rng = np.random.default_rng(args.seed + 1)
    rows = [r for r in (measure(c, rng, args.shift) for c in cases) if r is not None]
    med = {k: float(np.median([r[k] for r in rows])) for k in rows[0] if k != "covered"}
    share = float(np.median([r["enumeration_ms"] / r["solve_ms"] for r in rows]))
    growth = float(np.median([r["widened_triples"] / max(1, r["fresh_triples"]) for r in rows]))
    summary = {
        "pairs": len(rows),
        "covered": sum(r["covered"] for r in rows),
        "median": med,
        "enumeration_share_median": share,
        "widened_over_fresh_median": growth,
    }
    out = {
        "command": invocation(),
        "machine": machine("2 shared cores; times are noisy, their ratio counts"),
        "source": source(),
        "args": vars(args) | {"out": str(args.out)},
        "summary": summary,
        "rows": rows,
    }
    print(json.dumps(summary, indent=1))
    finish(out, args.out, started)


if __name__ == "__main__":
    main()
