"""The store the settings ask for: embedded, a single Redis, or a Redis Cluster."""

from __future__ import annotations

from graspose.app.metrics import Metrics
from graspose.app.settings import Settings
from memory_store import CircuitBreaker, EmbeddedStore, PoseMemory, RedisStore
from memory_store.object_space import RedisOptions


def redis_options(settings: Settings) -> RedisOptions:
    """The cluster flag, password and TLS files of the settings, for object-space memories."""
    password = settings.redis_password
    return RedisOptions(
        cluster=settings.redis_cluster,
        password=None if password is None else password.get_secret_value(),
        ssl_ca_certs=settings.redis_tls_ca_file,
        ssl_certfile=settings.redis_tls_cert_file,
        ssl_keyfile=settings.redis_tls_key_file,
    )


def make_store(settings: Settings, metrics: Metrics | None = None) -> PoseMemory:
    """Redis (``redis_cluster``: a Redis Cluster) when ``redis_url`` is set, else embedded."""
    if settings.redis_url is None:
        return EmbeddedStore(
            max_entries=settings.memory_max_entries,
            ttl_s=settings.memory_ttl_s,
            max_resources=settings.registry_max,
        )
    breaker = CircuitBreaker(settings.breaker_failures, settings.breaker_cooldown_s)

    def on_error(op: str) -> None:
        if metrics is not None:
            metrics.redis_errors.labels(op).inc()
            metrics.breaker_open.set(1.0 if breaker.state == "open" else 0.0)

    options = redis_options(settings)  # one reading of the connection settings for both uses
    return RedisStore(
        settings.redis_url,
        cluster=options.cluster,
        password=options.password,
        ssl_ca_certs=options.ssl_ca_certs,
        ssl_certfile=options.ssl_certfile,
        ssl_keyfile=options.ssl_keyfile,
        ttl_s=settings.memory_ttl_s,
        registry_ttl_s=settings.registry_ttl_s,
        socket_timeout_s=settings.redis_socket_timeout_ms / 1000.0,
        connect_timeout_s=settings.redis_connect_timeout_ms / 1000.0,
        breaker=breaker,
        on_error=on_error,
    )
