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

from support.redis_server import redis_available

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [
    pytest.mark.skipif(not redis_available(), reason="redis-server is not installed"),
    pytest.mark.serial,  # a load test with latency bounds: run alone
]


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
    # The memory serves before the outage and again after it. During it the store really was
    # down (a replica that lived through it counted failed store calls); the answers are still
    # complete. Its hit rate is not compared: a re-grasp that joins a concurrent one's
    # in-flight solve is answered from that solve, source "memory", without Redis, and how
    # often solves overlap depends on the machine's load (13-24 % of the outage's requests
    # on an idle machine, 70 % once with the other core busy).
    # Before the outage at most about 55 % can hit: a quarter of the requests are designed
    # misses and each of the 30 placements misses once in the phase's ~150 requests; measured
    # 0.45-0.54 on this machine (overlapping identical solves answer as "solver").
    assert phases["before"]["hit_rate"] > 0.3
    assert max(s["store_errors"] for s in res["server_stats"]) > 0, res["server_stats"]
    later = [o for name in ("replica_down", "after") for o in [phases[name]] if o["completed"]]
    hits = sum(p["hit_rate"] * p["completed"] for p in later)
    assert hits / sum(p["completed"] for p in later) > 0.5
    assert (
        res["first_hit_after_redis_restart_s"] == res["first_hit_after_redis_restart_s"]
    )  # not NaN
    # the killed replica's requests went to the other one
    assert phases["replica_down"]["requests"] > 0
    assert all(c in {"refused", "dropped", "connect", "503"} for c in total["retry_causes"])
