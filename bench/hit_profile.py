"""Cost of a memory hit's re-solve in process, and where it goes.

Two workloads:

- ``reference``: 20 grasps of the independent reference simulator (``tests/support/refsim``,
  seed 20261219), ``joint_noise`` 1e-6, as the memory-neighbour test sends them;
- ``service``: 12 grasps of the service benchmark's two-finger hand and three parts
  (``graspose_bench.service``), ``joint_noise`` 0.002, where symmetric parts give 20-30
  candidates.

Each grasp is solved once in ``mode: memory``; its answer basis is then re-solved
(:func:`graspose.core.solver.resolve.resolve`) with a fresh reading object each time, as a
new request would.  Prints the mean per hit over three passes and the top of a cProfile
(cumulative), and writes ``bench/results/hit_profile_<workload>.json``.

Run: ``.venv/bin/python bench/hit_profile.py [--workload reference|service]``; for an A/B,
``PYTHONPATH=<worktree>/service:<worktree> python bench/hit_profile.py`` on the other commit.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import io
import json
import pstats
import random
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "bench")]

from graspose.core.errors import GraspSimulationError  # noqa: E402
from graspose.core.model import (  # noqa: E402
    GraspReading,
    Hand,
    ObjectModel,
    Pose,
    SolveOptions,
    Triple,
)
from graspose.core.simulation.grasp import simulate_grasp  # noqa: E402
from graspose.core.solver.resolve import resolve  # noqa: E402
from graspose.core.solver.search import solve  # noqa: E402
from graspose.wire_json import hand_from_dict, object_from_dict, parse_pose_request  # noqa: E402

Work = tuple[Hand, list[ObjectModel], GraspReading, SolveOptions, list[tuple[str, Triple]]]


def reference_work() -> list[Work]:
    from support import refsim  # type: ignore[import-not-found]

    out: list[Work] = []
    for case in refsim.random_grasps(np.random.default_rng(20261219), 20):
        req = parse_pose_request(case.request)
        opts = dataclasses.replace(req.options, mode="memory", joint_noise=1e-6)
        result = solve(req.hand, req.objects, req.reading, opts)
        if result.basis is not None and result.candidates:
            out.append((req.hand, list(req.objects), req.reading, opts, result.basis.triples()))
    return out


def service_work() -> list[Work]:
    from graspose_bench.service import HAND, PARTS

    hand = hand_from_dict(HAND)
    objs = [object_from_dict(p) for p in PARTS]
    rng = random.Random(3)
    opts = SolveOptions(mode="memory", joint_noise=0.002)
    out: list[Work] = []
    while len(out) < 12:
        obj = rng.choice(objs)
        pose = Pose(rng.uniform(-0.01, 0.01), rng.uniform(0.04, 0.06), rng.uniform(-3, 3))
        try:
            grasp = simulate_grasp(hand, obj, pose)
        except GraspSimulationError:
            continue
        reading = GraspReading(grasp.joint_angles, grasp.torque_flags)
        result = solve(hand, objs, reading, opts)
        if result.basis is not None and result.candidates:
            out.append((hand, objs, reading, opts, result.basis.triples()))
    return out


def run(work: list[Work]) -> None:
    for hand, objs, reading, opts, triples in work:
        resolve(hand, objs, dataclasses.replace(reading), opts, triples)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workload", choices=("reference", "service"), default="reference")
    args = ap.parse_args()
    work = reference_work() if args.workload == "reference" else service_work()
    passes = []
    for _ in range(3):
        t0 = time.perf_counter()
        run(work)
        passes.append((time.perf_counter() - t0) / len(work) * 1e3)
    profile = cProfile.Profile()
    profile.enable()
    run(work)
    profile.disable()
    text = io.StringIO()
    pstats.Stats(profile, stream=text).sort_stats("cumulative").print_stats(20)
    print(text.getvalue())
    report: dict[str, Any] = {
        "command": f"python bench/hit_profile.py --workload {args.workload}",
        "graspose": str(Path(sys.modules["graspose"].__file__ or "").parent),
        "hits": len(work),
        "per_hit_ms": [round(p, 2) for p in passes],
    }
    print(json.dumps(report))
    out = ROOT / "bench" / "results" / f"hit_profile_{args.workload}.json"
    out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
