"""How the prior odds per touch point change top-1: ``python bench/contact_odds.py [--n 100]``.

Solves reference grasps (``refsim``: VE only, with an EV contact, the VE ones with noise
sigma = 0.003) and MuJoCo grasps once with ``CONTACT_ODDS = 1`` (the likelihood alone), then
re-weighs each candidate's probability by ``odds ** touch_points`` for odds 1 to 64 and
prints top-1 (exact ties shared) per set.  Writes ``bench/results/contact_odds.json``.
``graspose.core.solver.likelihood.CONTACT_ODDS`` is set from this.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import ranking as R  # noqa: E402, N812
from report import finish, invocation, machine, mujoco_version, source  # noqa: E402

from graspose.core.solver import likelihood  # noqa: E402
from graspose.core.solver.search import request_state, solve  # noqa: E402
from graspose.wire_json import candidate_to_dict, parse_pose_request  # noqa: E402
from support import refsim  # type: ignore[import-not-found]  # noqa: E402

ODDS = (1, 2, 4, 8, 16, 64)


def collect(items: list[Any], noisy: bool) -> list[list[tuple[float, int, bool]]]:
    """Per grasp, per candidate: log probability at odds 1, touch points, is it the truth."""
    rows = []
    for body, obj, truth in items:
        req = parse_pose_request(body)
        out = solve(req.hand, req.objects, req.reading, req.options)
        closing = req.options.closing_for(req.hand)
        st = request_state(req.hand, req.reading, req.options.joint_noise, closing)
        rc = likelihood.ranking_context(req.hand, req.reading, st.tol, st.geo, st.ctx, closing)
        by_id = {o.id: o for o in req.objects}
        cands = []
        for c in out.candidates:
            n = likelihood.touch_points(rc, by_id[c.object_id].vertex_array, c)
            hit = R.stands_for(obj, truth, candidate_to_dict(c), noisy)
            cands.append((math.log(max(c.score, 1e-300)), n, hit))
        rows.append(cands)
    return rows


def top1(rows: list[list[tuple[float, int, bool]]], odds: float) -> float:
    total = 0.0
    for cands in rows:
        if not cands:
            continue
        scores = [lp + math.log(odds) * n for lp, n, _ in cands]
        best = max(scores)
        tied = [i for i, s in enumerate(scores) if abs(s - best) < 1e-9]
        total += sum(cands[i][2] for i in tied) / len(tied)
    return total / len(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "contact_odds.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    likelihood.CONTACT_ODDS = 1.0
    ve = refsim.random_grasps(np.random.default_rng(args.seed), args.n, ve_only=True)
    ev = refsim.random_grasps(np.random.default_rng(args.seed + 1), args.n, require_ev=True)
    noise = np.random.default_rng(args.seed + 3)
    sets = {
        "ve": collect([(c.request, c.obj, c.pose) for c in ve], False),
        "ev": collect([(c.request, c.obj, c.pose) for c in ev], False),
        "noisy": collect([(R.noisy_body(c, noise), c.obj, c.pose) for c in ve], True),
        "physics": collect(R.physics_items(args.n, args.seed), True),
    }
    table = {str(k): {name: top1(rows, k) for name, rows in sets.items()} for k in ODDS}
    for k, row in table.items():
        print(f"odds {k:>3}: " + "  ".join(f"{name} {v:.3f}" for name, v in row.items()))
    out = {
        "invocation": invocation(),
        "machine": machine("2 cores shared with other work", mujoco=mujoco_version()),
        "source": source(),
        "n_per_set": args.n,
        "top1_ties_shared": table,
    }
    finish(out, Path(args.out), t0)


if __name__ == "__main__":
    main()
