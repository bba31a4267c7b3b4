"""Median cold-solve time of 9-face / 9-vertex grasps for whichever graspose is importable.

An A/B of two commits on one core, minutes apart, tells a slower host from a slower solver::

    git worktree add /tmp/old <commit>
    PYTHONPATH=/tmp/old/service:/tmp/old python bench/solver_ab.py
    python bench/solver_ab.py                  # this checkout

Prints the module's path and the p50 (ms) over 30 grasps solved twice, pinned to core 0.
"""

from __future__ import annotations

import os
import time

import numpy as np
from graspose_bench.solver import _scenarios

import graspose
from graspose.core.model import GraspReading, SolveOptions
from graspose.core.solver.search import solve


def main() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    rng = np.random.default_rng(2026)
    scenarios = _scenarios(rng, 9, 9, 30)
    times: list[float] = []
    for _ in range(2):
        for sc in scenarios:
            reading = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
            t0 = time.perf_counter()
            solve(sc.hand, [sc.obj], reading, SolveOptions())
            times.append(time.perf_counter() - t0)
    print(graspose.__file__, "p50 ms", round(1000 * float(np.median(times)), 2))


if __name__ == "__main__":
    main()
