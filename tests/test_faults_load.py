"""A small version of ``bench/load.py``: open-loop load on two replicas and one Redis, with
Redis killed and restarted and a replica SIGKILLed and restarted during the run.

Asserts what a client sees (no request fails, thanks to failover) and that the memory comes
back once Redis is back; latency is the benchmark's business, not asserted here.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from redis_server import redis_available

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not redis_available(), reason="redis-server is not installed")


def load_bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("graspose_bench_load", ROOT / "bench" / "load.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_no_errors_through_redis_restart_and_replica_kill() -> None:
    load = load_bench()
    cfg = load.Config(
        duration_s=15.0, rate=30.0, miss_share=0.25, pool=30, redis_outage_s=2.0,
        replica_down_s=1.0,
    )  # fmt: skip
    res = load.run(cfg)
    phases, total, events = res["phases"], res["total"], res["events"]
    assert list(events) == [
        "redis_killed", "redis_restarted", "replica_killed", "replica_restarting", "replica_ready"
    ]  # fmt: skip
    assert total["requests"] == int(cfg.duration_s * cfg.rate)
    assert total["errors"] == 0, total["error_samples"]
    assert total["client_errors"] == 0, total["error_samples"]
    assert total["completed"] == total["requests"]
    # the memory serves before the outage, much less during it, and again after it. (Not
    # nothing during it: a re-grasp that joins a concurrent one's in-flight solve is answered
    # from that solve, source "memory", without Redis; at 30 req/s of 30 placements re-sent
    # with 1.2e-5 rad of noise that was 13-24 % of the outage's requests.)
    assert phases["before"]["hit_rate"] > 0.5
    assert phases["redis_down"]["hit_rate"] < 0.5 * phases["before"]["hit_rate"]
    later = [o for name in ("replica_down", "after") for o in [phases[name]] if o["completed"]]
    hits = sum(p["hit_rate"] * p["completed"] for p in later)
    assert hits / sum(p["completed"] for p in later) > 0.5
    assert (
        res["first_hit_after_redis_restart_s"] == res["first_hit_after_redis_restart_s"]
    )  # not NaN
    # the killed replica's requests went to the other one
    assert phases["replica_down"]["requests"] > 0
    assert all(c in {"refused", "dropped", "connect", "503"} for c in total["retry_causes"])
