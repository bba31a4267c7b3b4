"""The service's settings: one typed class, read from ``GRASPOSE_*`` environment variables."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Every setting of ``graspose serve``; each is also ``GRASPOSE_<NAME>`` in the environment.

    Build it in the app factory (``create_app(Settings())``), never at import time.
    """

    #: Inputs are kept out of error messages: some settings are secrets.
    model_config = SettingsConfigDict(
        env_prefix="GRASPOSE_", extra="forbid", frozen=True, hide_input_in_errors=True
    )

    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8080
    #: Redis URL of the shared memory (``redis://`` or, with TLS, ``rediss://``); absent: the
    #: embedded in-process store.  With ``redis_cluster`` it names one node of a Redis Cluster.
    redis_url: str | None = None
    #: ``redis_url`` is a seed node of a Redis Cluster (redis-py's cluster client).
    redis_cluster: bool = False
    #: Redis password (a secret: give it as ``GRASPOSE_REDIS_PASSWORD``, never as a flag).
    redis_password: SecretStr | None = None
    #: TLS files for ``rediss://``: the CA that signed Redis's certificate, and this client's
    #: certificate and key when Redis asks for one (``tls-auth-clients``).
    redis_tls_ca_file: str | None = None
    redis_tls_cert_file: str | None = None
    redis_tls_key_file: str | None = None

    # memory
    memory_enabled: bool = True
    memory_max_entries: Annotated[int, Field(ge=1)] = 100_000
    memory_ttl_s: Annotated[float, Field(gt=0)] = 7 * 24 * 3600.0
    #: Answers this replica keeps in process, by exact reading and options, served without a
    #: re-solve or a store round trip (docs/memory.md); 0: none.
    memory_local_answers: Annotated[int, Field(ge=0, le=1_000_000)] = 512
    #: Object-space memories (``graspose memory build``) for ``mode: precomputed`` and
    #: ``mode: interpolate``: file paths or ``redis://host:port/db#name``; each serves the
    #: hand it was built for.
    precomputed_memories: tuple[str, ...] = ()
    registry_max: Annotated[int, Field(ge=1)] = 10_000
    #: TTL of registered hands / objects in Redis (absent: they do not expire).
    registry_ttl_s: Annotated[float, Field(gt=0)] | None = None
    #: Resources kept in process to answer registry reads while Redis is down.
    registry_cache_size: Annotated[int, Field(ge=0)] = 1024

    # redis
    redis_socket_timeout_ms: Annotated[float, Field(gt=0)] = 100.0
    redis_connect_timeout_ms: Annotated[float, Field(gt=0)] = 100.0
    breaker_failures: Annotated[int, Field(ge=1)] = 3
    breaker_cooldown_s: Annotated[float, Field(ge=0)] = 2.0
    #: Longest a replica waits for another's in-flight solve of the same key.
    lock_wait_margin_ms: Annotated[float, Field(ge=0)] = 500.0
    lock_poll_ms: Annotated[float, Field(gt=0)] = 5.0
    #: /readyz fails when the Redis store does not answer.  Off by default: without Redis
    #: every request is still answered (by the solver), and with one shared Redis a readiness
    #: tied to it would take every replica out of rotation at once.
    ready_requires_store: bool = False

    # solver
    workers: Annotated[int, Field(ge=1, le=64)] = 1
    #: Slack on top of ``options.deadline_ms`` before a worker counts as stuck.
    deadline_margin_ms: Annotated[float, Field(ge=0)] = 500.0
    #: Longest a request waits for a free solver worker (then 503).
    queue_timeout_s: Annotated[float, Field(gt=0)] = 10.0

    # calibration
    #: Most recent samples a calibration stream keeps (its memory bound); a client asks for less.
    calibration_window: Annotated[int, Field(ge=1, le=20_000)] = 2000
    #: Default number of samples between two estimates of a calibration stream.
    calibration_every: Annotated[int, Field(ge=1)] = 10
    #: Calibration streams open at once (then UNAVAILABLE).
    calibration_max_streams: Annotated[int, Field(ge=1)] = 16
    #: Most samples one calibration stream may send (then RESOURCE_EXHAUSTED).
    calibration_max_stream_samples: Annotated[int, Field(ge=1)] = 1_000_000

    # access control
    #: API keys per robot cell, ``cell=key,cell=key`` (a secret: ``GRASPOSE_API_KEYS`` only).
    #: Absent: no access control, one shared memory.  Present: every ``/v1`` call and every
    #: gRPC call needs a key (``X-API-Key`` header, ``x-api-key`` metadata), and each cell has its
    #: own memory namespace and registry.
    api_keys: SecretStr | None = None

    # grpc
    #: gRPC port beside REST (``graspose serve --grpc-port``); absent: no gRPC server.
    grpc_port: Annotated[int, Field(ge=0, le=65535)] | None = None
    #: Largest gRPC message, either way (a 20 000-sample batch is about 2 MiB).
    grpc_max_message_bytes: Annotated[int, Field(ge=1024)] = 4 << 20
    #: Server keepalive ping interval and how long a ping may go unanswered.
    grpc_keepalive_time_s: Annotated[float, Field(gt=0)] = 30.0
    grpc_keepalive_timeout_s: Annotated[float, Field(gt=0)] = 10.0
    #: Shortest interval between client pings the server tolerates (faster: GOAWAY).
    grpc_min_client_ping_s: Annotated[float, Field(gt=0)] = 10.0
    #: Concurrent RPCs (streams included) one server runs (then RESOURCE_EXHAUSTED).
    grpc_max_concurrent_rpcs: Annotated[int, Field(ge=1)] = 256
    #: On shutdown, in-flight RPCs and streams get this long to finish.
    grpc_grace_s: Annotated[float, Field(ge=0)] = 10.0
    #: TLS for gRPC: the server's certificate chain and key (PEM files); with a client CA,
    #: clients must present a certificate it signed (mutual TLS).  Absent: plaintext.
    grpc_tls_cert_file: str | None = None
    grpc_tls_key_file: str | None = None
    grpc_tls_client_ca_file: str | None = None

    # http
    max_body_bytes: Annotated[int, Field(ge=1)] = 1 << 20
    #: ``PUT /v1/objects/{id}`` bodies, which may carry a mesh file (in base64 JSON, 4/3 of
    #: the file): room for the largest mesh a part may have (4 MiB).
    max_object_body_bytes: Annotated[int, Field(ge=1)] = 6 << 20
    #: On SIGTERM, in-flight HTTP requests get this long to finish before the server stops.
    shutdown_grace_s: Annotated[float, Field(ge=0)] = 10.0
    access_log: bool = False
    log_level: str = "info"

    @field_validator("api_keys", "redis_password")
    @classmethod
    def _empty_secret_is_none(cls, v: SecretStr | None) -> SecretStr | None:
        """An empty variable (``GRASPOSE_API_KEYS=`` in a compose file) means "not set"."""
        return None if v is None or not v.get_secret_value().strip() else v

    @field_validator("api_keys")
    @classmethod
    def _api_keys(cls, v: SecretStr | None) -> SecretStr | None:
        if v is not None:
            from graspose.app.access import parse_api_keys

            parse_api_keys(v.get_secret_value())  # its messages never contain a key
        return v

    @model_validator(mode="after")
    def _tls_pairs(self) -> Settings:
        if (self.grpc_tls_cert_file is None) != (self.grpc_tls_key_file is None):
            raise ValueError("give both grpc_tls_cert_file and grpc_tls_key_file, or neither")
        if self.grpc_tls_client_ca_file is not None and self.grpc_tls_cert_file is None:
            raise ValueError(
                "grpc_tls_client_ca_file needs grpc_tls_cert_file and grpc_tls_key_file"
            )
        if (self.redis_tls_cert_file is None) != (self.redis_tls_key_file is None):
            raise ValueError("give both redis_tls_cert_file and redis_tls_key_file, or neither")
        return self


#: ``GRASPOSE_*`` variables that are not settings of the service but are read by its
#: clients (``graspose_client``), so they may be set where the service runs too.
CLIENT_VARIABLES = frozenset({"GRASPOSE_API_KEY"})
#: Settings that are gone, and what to do instead.
RETIRED_VARIABLES = {
    "GRASPOSE_MEMORY_SCALES": "the memory answers exact readings only now, so it has no "
    "bucket scales (docs/memory.md, 'The on-demand memory'); unset it",
}


def unknown_environment(environ: Mapping[str, str]) -> list[str]:
    """A warning for every ``GRASPOSE_*`` variable in ``environ`` that no setting reads.

    pydantic-settings ignores them, so a typo (``GRASPOSE_REDIS_ULR``) or a retired setting
    would silently leave the default in force.
    """
    known = {f"GRASPOSE_{name.upper()}" for name in Settings.model_fields} | CLIENT_VARIABLES
    out = []
    for name in sorted(environ):
        if not name.startswith("GRASPOSE_") or name in known:
            continue
        why = RETIRED_VARIABLES.get(name, "no setting has this name (docs/service.md)")
        out.append(f"ignoring {name}: {why}")
    return out
