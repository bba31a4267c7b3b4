"""Latency of the memory-hit path, :func:`graspose.core.solver.resolve.resolve`.

A 9-vertex object in a hand of 9 bodies (palm + 2 fingers x 4 links); each
determinate scenario is solved once and its candidates' triples re-solved five
times with the same reading (the figure the target is set on: after the first
call the request state of that (hand, reading) pair is memoised, as it is for
the several bucket scales of one memory lookup).  A second pass re-solves with
a fresh reading object each time ("cold": hand geometry, verification context
and hand points rebuilt, as for the first lookup of a request).

Prints p50 / p99 (ms) and writes ``bench/results/resolve.json``.

Run: ``.venv/bin/python bench/resolve_profile.py``
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from graspose.core.model import GraspReading, SolveOptions
from graspose.core.simulation.scenarios import random_scenario
from graspose.core.solver.resolve import resolve
from graspose.core.solver.search import solve


def main() -> None:
    rng = np.random.default_rng(0)
    times: list[float] = []
    cold: list[float] = []
    n_entries: list[int] = []
    for i in range(40):
        sc = random_scenario(rng, 2, 4, 9, convex=bool(i % 2))
        if not sc.determinate:
            continue
        r = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
        res = solve(sc.hand, [sc.obj], r, SolveOptions())
        entries = [(c.object_id, c.triple) for c in res.candidates if c.triple is not None]
        n_entries.append(len(entries))
        for _ in range(5):
            t = time.perf_counter()
            resolve(sc.hand, [sc.obj], r, SolveOptions(), entries)
            times.append(time.perf_counter() - t)
        for _ in range(5):
            fresh = GraspReading(sc.grasp.joint_angles, sc.grasp.torque_flags)
            t = time.perf_counter()
            resolve(sc.hand, [sc.obj], fresh, SolveOptions(), entries)
            cold.append(time.perf_counter() - t)
    p50 = float(np.median(times) * 1e3)
    p99 = float(np.percentile(times, 99) * 1e3)
    c50 = float(np.median(cold) * 1e3)
    c99 = float(np.percentile(cold, 99) * 1e3)
    print(f"resolve p50 {p50:.3f} ms  p99 {p99:.3f} ms  ({len(times)} calls)")
    print(f"resolve, fresh reading each call: p50 {c50:.3f} ms  p99 {c99:.3f} ms")
    out = Path(__file__).resolve().parent / "results" / "resolve.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "benchmark": "resolve",
                "hand": "palm + 2 fingers x 4 links",
                "object_vertices": 9,
                "calls": len(times),
                "entries_per_call": {"min": min(n_entries), "max": max(n_entries)},
                "p50_ms": round(p50, 4),
                "p99_ms": round(p99, 4),
                "fresh_reading": {"p50_ms": round(c50, 4), "p99_ms": round(c99, 4)},
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
