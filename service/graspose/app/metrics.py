"""Prometheus metrics of one app, on a per-app :class:`CollectorRegistry`."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

_LATENCY_BUCKETS = (
    0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
)  # fmt: skip


class Metrics:
    """Every metric the service exports; a new instance (and registry) per app."""

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry(auto_describe=True)
        r = self.registry
        self.http_latency = Histogram(
            "graspose_http_request_duration_seconds",
            "HTTP request latency, by route template",
            ["method", "route", "status"],
            buckets=_LATENCY_BUCKETS,
            registry=r,
        )
        self.memory_lookups = Counter(
            "graspose_memory_lookups",
            "Pose-memory lookups by result (hit, miss, stale, corrupt, error)",
            ["result"],
            registry=r,
        )
        self.memory_hit_seconds = Histogram(
            "graspose_memory_hit_seconds",
            "Server time of a memory hit (lookup + exact re-solve)",
            buckets=_LATENCY_BUCKETS,
            registry=r,
        )
        self.memory_writes = Counter(
            "graspose_memory_writes", "Entries written to the pose memory", registry=r
        )
        self.solver_calls = Counter(
            "graspose_solver_calls", "Searches run by this replica's solver pool", registry=r
        )
        self.solver_seconds = Histogram(
            "graspose_solver_seconds",
            "Wall time of a solve in the worker pool (queue excluded)",
            buckets=_LATENCY_BUCKETS,
            registry=r,
        )
        self.solver_timeouts = Counter(
            "graspose_solver_timeouts", "Solves that outlived their deadline", registry=r
        )
        self.singleflight = Counter(
            "graspose_singleflight_joined",
            "Requests that waited for an identical in-flight solve instead of solving",
            ["scope"],
            registry=r,
        )
        self.redis_errors = Counter(
            "graspose_redis_errors", "Failed Redis operations", ["op"], registry=r
        )
        self.breaker_open = Gauge(
            "graspose_redis_breaker_open", "1 while the Redis circuit breaker is open", registry=r
        )
        self.node_breaker_open = Gauge(
            "graspose_redis_node_breaker_open",
            "1 while the circuit breaker of one Redis Cluster master is open",
            ["node"],
            registry=r,
        )
