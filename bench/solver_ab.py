"""Cold-solve times of random grasps for whichever graspose is importable (an A/B of commits).

An A/B of two commits on one core, minutes apart, tells a slower host from a slower solver::

    git worktree add /tmp/old <commit>
    PYTHONPATH=/tmp/old/service:/tmp/old python bench/solver_ab.py
    python bench/solver_ab.py                  # this checkout

Prints one JSON line: the module's path and, per size (faces x vertices), the p50 and p90 (ms)
over ``--grasps`` grasps solved ``--rounds`` times, pinned to core 0, with
``--disambiguation sensing`` unless told otherwise (``auto``, the service's default since
2026-12-25, also simulates re-grasps for some ambiguous answers).  It runs on commits
before and after the benchmarks left the service package (``graspose.benchmarks`` then,
``graspose_bench`` now).

Instructions instead of seconds (repeatable on a loaded machine): run it under
``PYTHONHASHSEED=0 valgrind --tool=callgrind`` with ``--sizes 5x5 --rounds 1 --pool 6
--no-gc``, once with ``--grasps 6`` and once with ``--grasps 0``.  Both draw the same six
grasps, so the difference of the two totals is the six solves.  ``--no-gc`` keeps the cyclic
collector out of the solves: when it runs depends on every object the process ever made, so
it moves the counts of two commits by a few percent.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time
from typing import Any

import numpy as np

import graspose
from graspose.core.model import GraspReading, SolveOptions

try:  # since the benchmarks left the service package
    from graspose_bench.solver import _scenarios
except ImportError:  # older commits
    from graspose.benchmarks.solver import _scenarios  # type: ignore[import-not-found,no-redef]
#: Whether this commit has ``options.disambiguation`` (commits from before the advice do not).
HAS_ADVICE = "disambiguation" in SolveOptions.__dataclass_fields__

try:
    from graspose.core.solver.search import solve
except ImportError:  # before core/ had subpackages
    from graspose.core.solver import solve  # type: ignore[attr-defined,no-redef]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grasps", type=int, default=30, help="grasps solved (<= --pool)")
    parser.add_argument("--pool", type=int, default=30, help="grasps drawn per size")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--sizes", default="5x5,9x9", help="faces x vertices, comma-separated")
    parser.add_argument("--no-gc", action="store_true", help="no cyclic collection in the solves")
    parser.add_argument(
        "--disambiguation",
        default="sensing",
        help="the advice computed: sensing (the default until auto, so every commit does the "
        "same work), auto or regrasp; ignored by commits from before the advice",
    )
    args = parser.parse_args()
    same_work: dict[str, Any] = {"disambiguation": args.disambiguation} if HAS_ADVICE else {}
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    out: dict[str, Any] = {"module": graspose.__file__, **same_work}
    for size in args.sizes.split(","):
        faces, vertices = (int(x) for x in size.split("x"))
        scenarios = _scenarios(np.random.default_rng(2026), faces, vertices, max(args.pool, 1))
        first = scenarios[0]  # warm the first-call paths outside the figures
        solve(first.hand, [first.obj], GraspReading(*_reading(first)), SolveOptions(**same_work))
        times: list[float] = []
        if args.no_gc:
            gc.collect()
            gc.disable()
        for _ in range(args.rounds):
            for sc in scenarios[: args.grasps]:
                reading = GraspReading(*_reading(sc))
                t0 = time.perf_counter()
                solve(sc.hand, [sc.obj], reading, SolveOptions(**same_work))
                times.append(time.perf_counter() - t0)
        out[size] = {
            "p50_ms": round(1000 * float(np.median(times)), 2) if times else None,
            "p90_ms": round(1000 * float(np.percentile(times, 90)), 2) if times else None,
            "solves": len(times),
        }
    print(json.dumps(out))


def _reading(sc: Any) -> tuple[Any, Any]:
    return sc.grasp.joint_angles, sc.grasp.torque_flags


if __name__ == "__main__":
    main()
