"""The compiled kernels on the inputs of real cold solves: time per triple and per placement.

Solves 30 random 9-face, 9-vertex grasps (the solver benchmark's draw, seed 2026) once and
records every call of the six kernels (``place``, ``blocked``, ``touched``, ``triples``,
``overlaps``, ``pairs``) with its inputs.
Then replays each kernel's calls 7 times, pinned to core 0, and prints the best pass: the
kernel's time per triple (``place``), per placement (``blocked``, ``touched``, ``overlaps``) or per
hypothesis of a search (``triples``, ``pairs``), and its
share of the solves' wall time. Writes ``bench/results/kernels.json``. Run
``python bench/kernels.py``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from graspose_bench.solver import _scenarios

from graspose.core import kernels as compiled
from graspose.core.geometry import overlap, sweep
from graspose.core.model import GraspReading, SolveOptions
from graspose.core.solver import hypotheses, placement, verify
from graspose.core.solver.search import solve

OUT = Path(__file__).resolve().parent / "results" / "kernels.json"
#: Per kernel: the argument that counts its work (triples, or placements), and its unit.
WORK = {
    "place": (1, "triple"),
    "blocked": (-1, "placement"),
    "touched": (-1, "placement"),
    "triples": (1, "hypothesis"),
    "overlaps": (-1, "placement"),
    "pairs": (12, "hypothesis"),
}
#: The modules that call the kernels (each imports ``kernels`` as a module global).
CALLERS = (hypotheses, placement, verify, sweep, overlap)
PLURAL = {"triple": "triples", "placement": "placements", "hypothesis": "hypotheses"}


class Recorder:
    """Stands in for the kernels module: records each call's arguments, then runs it."""

    def __init__(self) -> None:
        self.calls: dict[str, list[list[Any]]] = {name: [] for name in WORK}

    def __getattr__(self, name: str) -> Any:
        real = getattr(compiled.kernels, name)
        if name not in WORK:
            return real

        def call(*args: Any) -> Any:
            self.calls[name].append([np.array(a) if isinstance(a, np.ndarray) else a for a in args])
            return real(*args)

        return call


def _work(name: str, args: list[Any]) -> int:
    index, _ = WORK[name]
    a = args[index]
    return int(a.shape[0])


def main() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    scenarios = _scenarios(np.random.default_rng(2026), 9, 9, 30)
    first = scenarios[0]
    solve(first.hand, [first.obj], GraspReading(*_reading(first)), SolveOptions())  # warm
    recorder = Recorder()
    for module in CALLERS:
        setattr(module, "kernels", recorder)  # noqa: B010 (a module's global, for the run)
    t0 = time.perf_counter()
    for sc in scenarios:
        solve(sc.hand, [sc.obj], GraspReading(*_reading(sc)), SolveOptions())
    wall = time.perf_counter() - t0
    for module in CALLERS:
        setattr(module, "kernels", compiled.kernels)  # noqa: B010
    out: dict[str, Any] = {"command": "python bench/kernels.py", "solves": 30, "wall_s": wall}
    for name, calls in recorder.calls.items():
        work = sum(_work(name, c) for c in calls)
        best = float("inf")
        for _ in range(7):
            t = time.perf_counter()
            for c in calls:
                getattr(compiled.kernels, name)(*c)
            best = min(best, time.perf_counter() - t)
        unit = WORK[name][1]
        out[name] = {
            "calls": len(calls),
            PLURAL[unit]: work,
            f"us_per_{unit}": round(1e6 * best / max(work, 1), 3),
            "ms_per_solve": round(1e3 * best / 30, 3),
            "share_of_solve_wall": round(best / wall, 3),
        }
    print(json.dumps(out, indent=1))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=2) + "\n")


def _reading(sc: Any) -> tuple[Any, Any]:
    return sc.grasp.joint_angles, sc.grasp.torque_flags


if __name__ == "__main__":
    main()
