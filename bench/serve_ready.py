"""Seconds from launching ``graspose serve`` to its first ``/readyz`` 200 (embedded store).

Issue 13 bounds what compiled kernels may add to readiness (5 s). Each run is a fresh
process of whichever graspose is importable (``PYTHONPATH=<worktree>/service`` for an A/B of
commits), on a free port, polled every 20 ms. Prints one JSON line and writes
``bench/results/serve_ready.json``; run ``python bench/serve_ready.py [--runs 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from report import free_port, wait_ready

import graspose

OUT = Path(__file__).resolve().parent / "results" / "serve_ready.json"


def ready_after(timeout_s: float = 60.0) -> float:
    port = free_port()
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "graspose.cli", "serve", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=os.environ.copy(),
    )
    try:
        wait_ready(f"http://127.0.0.1:{port}", proc, timeout_s, poll_s=0.02)
        return time.perf_counter() - t0
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    times = [ready_after() for _ in range(args.runs)]
    result = {
        "command": "python bench/serve_ready.py",
        "graspose": str(Path(graspose.__file__).parent),
        "ready_s": [round(t, 2) for t in times],
        "median_s": round(statistics.median(times), 2),
    }
    print(json.dumps(result))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
