"""``python bench/grpc_hits.py`` runs: a real server, every timed call a memory hit."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import grpc_hits


def test_every_timed_call_is_a_memory_hit() -> None:
    proc, _rest, rpc = grpc_hits.start_server()
    try:
        rows = asyncio.run(grpc_hits.measure(rpc, [1, 4], 0.5))
    finally:
        proc.terminate()
        proc.wait(15)
    assert [r["concurrency"] for r in rows] == [1, 4]
    for r in rows:
        assert r["calls"] > 0 and set(r["sources"]) == {"memory"}
        assert r["calls_per_s"] > 0 and r["p50_ms"] <= r["p99_ms"]
